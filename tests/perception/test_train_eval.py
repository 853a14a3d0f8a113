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
