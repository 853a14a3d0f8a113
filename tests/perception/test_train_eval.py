import csv
import json

import numpy as np

from perception.estimator import Flow6DEstimator
from perception.evaluate import evaluate, format_table, write_json, write_predictions
from perception.train import paths_for, train
from tests.perception.conftest import tiny_train


def test_debug_train_writes_checkpoint_csv_and_resumes(samples, tmp_path):
    out = tmp_path / "run" / "mug.pt"
    cfg = tiny_train(out, debug=True, log_every=1)
    r1 = train(cfg, samples=samples)
    ckpt, state, csv_path = paths_for(out)
    assert r1.steps == 3 and ckpt.is_file() and state.is_file() and csv_path.is_file()
    cfg2 = tiny_train(out, max_steps=5, log_every=1)
    r2 = train(cfg2, samples=samples)  # resumes at step 3
    assert r2.steps == 5
    rows = list(csv.DictReader(open(csv_path)))
    assert [int(r["step"]) for r in rows] == [1, 2, 3, 4, 5]


def test_evaluate_report_format(samples, trained_ckpt, tmp_path):
    est = Flow6DEstimator.from_checkpoint(trained_ckpt)
    res = evaluate(est, samples[:10], kind="flow6d", batch_size=4, latency_samples=2)
    rep = res.report
    assert rep["category"] == "mug" and rep["num_samples"] == 10 and rep["estimator"] == "flow6d"
    assert set(rep["latency_ms"]) >= {"encoder", "dfm", "cfm", "joints", "total"}
    assert 0 <= rep["metrics"]["gt_in_topn_rot"] <= 100 and len(rep["parts"]) == 1
    assert res.R_pred.shape == (10, 1, 3, 3) and res.t_pred.shape == (10, 1, 3)
    write_json(rep, tmp_path / "r.json")
    assert json.loads((tmp_path / "r.json").read_text())["metrics"] == rep["metrics"]
    write_predictions(res, tmp_path / "p.npz")
    with np.load(tmp_path / "p.npz") as z:
        assert z["R_pred"].shape == (10, 1, 3, 3)
    assert "5deg2cm" in format_table(rep)
    s1 = evaluate(est, samples[:4], kind="stage1", batch_size=4, latency_samples=1)
    assert s1.report["estimator"] == "stage1"


def test_init_from_copies_the_weights_and_refuses_another_model(samples, trained_ckpt, tmp_path):
    import pytest
    import torch

    from perception import checkpoint as ckpt_io
    from perception.train import init_weights

    out = tmp_path / "ft" / "mug.pt"
    cfg = tiny_train(out, max_steps=1, init_from=str(trained_ckpt))
    cfg.flow6d.dfm.mse_form = "expected"  # a fine-tune with another loss
    train(cfg, samples=samples)
    tuned, src = ckpt_io.load(out), ckpt_io.load(trained_ckpt)
    assert tuned.config.dfm.mse_form == "expected" and tuned.train_stats["init_from"] == str(trained_ckpt)
    assert tuned.train_stats["init_steps"] == src.train_stats["steps"] == 2
    # One Adam step (lr 5e-4) away from the source's parameters, not a fresh initialization.
    a, b = dict(tuned.model.named_parameters()), src.model.state_dict()
    assert max((a[k] - b[k]).abs().max().item() for k in a) < 2e-3
    fresh = ckpt_io.load(out).model
    for prm in fresh.parameters():
        torch.nn.init.zeros_(prm)
    init_weights(fresh, str(trained_ckpt))
    assert all(torch.equal(fresh.state_dict()[k], b[k]) for k in b)
    other = tiny_train(tmp_path / "reg.pt", model="regression", max_steps=1, init_from=str(trained_ckpt))
    with pytest.raises(ValueError, match="cannot start"):
        train(other, samples=samples)


def test_resume_compares_only_the_trained_models_config(samples, tmp_path):
    import pytest

    out = tmp_path / "reg" / "mug-regression.pt"
    train(tiny_train(out, model="regression", max_steps=2), samples=samples)
    moved = tmp_path / "renamed" / "mug-regression.pt"  # a run's files may be renamed
    moved.parent.mkdir()
    for a, b in zip(paths_for(out), paths_for(moved)):
        a.rename(b)
    out = moved
    later = tiny_train(out, model="regression", max_steps=3)
    later.flow6d.dfm.mse_form = "mean"  # the unused Flow6D config's defaults moved on: still the same run
    later.regression.hypotheses.num = 5  # an inference-only default edited since: still the same run
    assert train(later, samples=samples).steps == 3
    from perception import checkpoint as ckpt_io

    assert ckpt_io.load(out).config.hypotheses.num == 5  # and the checkpoint takes the new default
    changed = tiny_train(out, model="regression", max_steps=4)
    changed.regression.hidden = 32  # the trained model's own config: another run
    with pytest.raises(ValueError, match="another configuration"):
        train(changed, samples=samples)
