import numpy as np
import pytest
import torch

from perception import checkpoint as ckpt_io
from perception.estimator import Flow6DEstimator
from perception.model import Flow6D
from perception.processor import prepare_dataset, to_torch
from perception.regression import RegressionModel
from perception.train import build_model
from tests.perception.conftest import tiny_flow6d, tiny_train


def _batch(samples, cfg, n=16):
    return to_torch(prepare_dataset(samples[:n], cfg.frame, cfg.encoder))


@pytest.mark.parametrize("model_type, loss", [("flow6d", "gkl"), ("flow6d", "ce"), ("flow6d", "gkl+ce"), ("regression", None)])
def test_a_few_steps_reduce_the_loss(samples, tmp_path, model_type, loss):
    cfg = tiny_train(tmp_path / "m.pt", model=model_type, max_steps=1)
    if loss:
        cfg.flow6d.dfm.loss = loss
        cfg.flow6d.cfm.anchor_source = "noise"  # fixed anchors: the loss is a deterministic target
    batch_np = prepare_dataset(samples[:16], cfg.model_config.frame, cfg.model_config.encoder)
    model = build_model(cfg, batch_np)
    batch = to_torch(batch_np)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)

    def loss_at():
        torch.manual_seed(123)  # same t, noise and anchors each time
        model.eval()
        with torch.no_grad():
            return model.compute_loss(batch)[0].item()

    before = loss_at()
    model.train()
    for _ in range(15):
        torch.manual_seed(123)
        l, info = model.compute_loss(batch)
        opt.zero_grad()
        l.backward()
        opt.step()
    assert loss_at() < before
    assert np.isfinite(info["loss"])


def test_predict_shapes(samples):
    cfg = tiny_flow6d()
    data = prepare_dataset(samples[:4], cfg.frame, cfg.encoder)
    from perception.config import TrainConfig
    model = build_model(TrainConfig(out="x", flow6d=cfg, minutes=1), data).eval()
    pred = model.predict(to_torch(data), generator=torch.Generator().manual_seed(0), return_trace=True)
    assert pred.R.shape == (4, 1, 3, 3) and pred.t.shape == (4, 1, 3) and pred.extents.shape == (4, 1, 3)
    assert pred.top_idx.shape == (4, 6, 5) and pred.top_p.shape == (4, 6, 5)
    assert (pred.top_p[..., :-1] >= pred.top_p[..., 1:]).all()
    assert pred.cfm_trace.shape == (11, 4, 6) and pred.dfm_trace.probs.shape == (10, 4, 6, 60)
    s1 = model.predict(to_torch(data), stage1_only=True, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(s1.R[:, 0], s1.R_anchor)


def test_save_load_round_trip_identical_outputs(samples, trained_ckpt, tmp_path):
    est = Flow6DEstimator.from_checkpoint(trained_ckpt)
    a = est.estimate(samples[0]["points"], T_world_cam=samples[0]["T_world_cam"], seed=3)
    loaded = ckpt_io.load(trained_ckpt)
    ckpt_io.save(tmp_path / "again.pt", loaded.model, loaded.train_stats)
    b = Flow6DEstimator.from_checkpoint(tmp_path / "again.pt").estimate(samples[0]["points"], T_world_cam=samples[0]["T_world_cam"], seed=3)
    np.testing.assert_array_equal(a.R, b.R)
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.diagnostics.top_probs, b.diagnostics.top_probs)
    assert loaded.category == "mug" and loaded.bins is not None and loaded.train_stats["steps"] == 2


def test_checkpoint_is_plain_data(trained_ckpt):
    raw = torch.load(trained_ckpt, weights_only=True)
    assert raw["format_version"] == ckpt_io.FORMAT_VERSION and raw["model_type"] == "flow6d"
    import json
    json.dumps(raw["config"]), json.dumps(raw["bins"])


def test_checkpoint_of_another_category_or_version(trained_ckpt, tmp_path):
    with pytest.raises(ValueError, match="category 'mug', not 'can'"):
        Flow6DEstimator.from_checkpoint(trained_ckpt, category="can")
    raw = torch.load(trained_ckpt, weights_only=True)
    raw["format_version"] = 99
    torch.save(raw, tmp_path / "v99.pt")
    with pytest.raises(ValueError, match="format version 99"):
        ckpt_io.load(tmp_path / "v99.pt")
    torch.save({"weights": torch.zeros(3)}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not a Flow6D checkpoint"):
        ckpt_io.load(tmp_path / "other.pt")
    with pytest.raises(FileNotFoundError):
        ckpt_io.load(tmp_path / "missing.pt")


@pytest.mark.parametrize("points, message", [
    (np.zeros((0, 3), np.float32), "empty"),
    (np.zeros((20, 3), np.float32), "at least 32"),
    (np.full((500, 3), np.nan, np.float32), "NaN"),
    (np.zeros((2, 3, 500)), "shape"),
])
def test_estimator_rejects_bad_input(trained_ckpt, samples, points, message):
    est = Flow6DEstimator.from_checkpoint(trained_ckpt)
    with pytest.raises(ValueError, match=message):
        est.estimate(points, T_world_cam=samples[0]["T_world_cam"])


def test_estimator_needs_extrinsics_for_gravity_frame(trained_ckpt, samples):
    est = Flow6DEstimator.from_checkpoint(trained_ckpt)
    with pytest.raises(ValueError, match="T_world_cam"):
        est.estimate(samples[0]["points"])
    with pytest.raises(ValueError, match="CUDA"):
        if not torch.cuda.is_available():
            Flow6DEstimator.from_checkpoint(trained_ckpt, device="cuda")
        else:
            raise ValueError("CUDA available: nothing to check")


def test_estimator_batched_matches_camera_frame_conventions(trained_ckpt, samples):
    est = Flow6DEstimator.from_checkpoint(trained_ckpt)
    pts = np.stack([s["points"] for s in samples[:3]])
    Tw = np.stack([s["T_world_cam"] for s in samples[:3]])
    out = est.estimate(pts, T_world_cam=Tw, return_trace=True)
    assert out.R.shape == (3, 1, 3, 3) and out.T_cam_part.shape == (3, 1, 4, 4)
    R = out.R.reshape(-1, 3, 3)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
    assert set(out.timings_ms) >= {"encoder", "dfm", "cfm", "joints", "total"}
    assert out.diagnostics.trace.dfm_probs.shape == (3, 10, 6, 60) and out.diagnostics.trace.cfm_states.shape == (3, 11, 6)
    assert out.joint_axis.shape == (3, 0, 3)
    # a list of clouds of different sizes works too
    out2 = est.estimate([samples[0]["points"][:200], samples[1]["points"]], T_world_cam=Tw[:2])
    assert out2.R.shape == (2, 1, 3, 3)


def test_regression_checkpoint_round_trip(samples, tmp_path):
    from perception.train import train
    out = tmp_path / "reg.pt"
    train(tiny_train(out, model="regression", max_steps=2), samples=samples)
    loaded = ckpt_io.load(out)
    assert isinstance(loaded.model, RegressionModel) and loaded.model_type == "regression"
    est = Flow6DEstimator(loaded.model)
    p = est.estimate(samples[0]["points"], T_world_cam=samples[0]["T_world_cam"])
    assert p.diagnostics.top_bins is None and p.R.shape == (1, 1, 3, 3)


def test_configs_that_disagree_with_the_category_tree_are_refused():
    from perception.bins import PoseBins
    with pytest.raises(ValueError, match="'mug' has 1 parts and 0 joints"):
        Flow6D(tiny_flow6d(num_parts=2, num_joints=1), PoseBins.create(60, [-1] * 3, [1] * 3))


def test_checkpoint_written_before_sa1_norm_loads_with_batchnorm(trained_ckpt, tmp_path):
    # A version-1 checkpoint from before `encoder.sa1_norm` existed was trained with BatchNorm in
    # SA1; loading must rebuild that architecture, not today's default.
    current = ckpt_io.load(trained_ckpt)
    raw = torch.load(trained_ckpt, weights_only=True)
    legacy_config = type(current.config).from_dict({**raw["config"], "encoder": {**raw["config"]["encoder"], "sa1_norm": True}})
    raw["state_dict"] = {k: v.detach() for k, v in Flow6D(legacy_config, current.bins).state_dict().items()}
    del raw["config"]["encoder"]["sa1_norm"]
    torch.save(raw, tmp_path / "legacy.pt")
    loaded = ckpt_io.load(tmp_path / "legacy.pt")
    has_bn = lambda m: any(isinstance(x, torch.nn.BatchNorm1d) for x in m.encoder.sa1.modules())  # noqa: E731
    assert loaded.config.encoder.sa1_norm is True and has_bn(loaded.model)
    assert not has_bn(current.model)


def test_set_hypotheses_rewrites_only_the_inference_count(trained_ckpt, samples, tmp_path):
    import shutil

    path = tmp_path / "edited.pt"
    shutil.copy(trained_ckpt, path)
    ckpt_io.set_hypotheses(path, 2)
    before, after = ckpt_io.load(trained_ckpt), ckpt_io.load(path)
    assert after.config.hypotheses.num == 2 and before.config.hypotheses.num != 2
    for (k, a), b in zip(before.model.state_dict().items(), after.model.state_dict().values()):
        assert torch.equal(a, b), k
    s = samples[0]
    a = Flow6DEstimator(before.model).estimate(s["points"], T_world_cam=s["T_world_cam"], seed=1, hypotheses=2)
    b = Flow6DEstimator(after.model).estimate(s["points"], T_world_cam=s["T_world_cam"], seed=1)
    np.testing.assert_array_equal(a.R, b.R)
    with pytest.raises(ValueError, match="hypotheses.num must be >= 1"):
        ckpt_io.set_hypotheses(path, 0)
    with pytest.raises(FileNotFoundError):
        ckpt_io.set_hypotheses(tmp_path / "missing.pt", 3)


def test_set_tracking_prior_dims_rewrites_only_that_setting(trained_ckpt, samples, tmp_path):
    import shutil

    path = tmp_path / "edited.pt"
    shutil.copy(trained_ckpt, path)
    assert Flow6DEstimator(ckpt_io.load(path).model).tracking_prior_dims == "rotation"  # the default
    ckpt_io.set_tracking_prior_dims(path, "pose")
    before, after = ckpt_io.load(trained_ckpt), ckpt_io.load(path)
    assert Flow6DEstimator(after.model).tracking_prior_dims == "pose"
    assert after.config.hypotheses == before.config.hypotheses
    for (k, a), b in zip(before.model.state_dict().items(), after.model.state_dict().values()):
        assert torch.equal(a, b), k
    with pytest.raises(ValueError, match="tracking_prior_dims must be one of"):
        ckpt_io.set_tracking_prior_dims(path, "yaw")
    assert ckpt_io.load(path).config.tracking_prior_dims == "pose"  # a refused edit leaves the file as it was


def test_a_regression_checkpoint_takes_no_tracking_setting(samples, tmp_path):
    from perception.train import train
    from tests.perception.conftest import tiny_train

    out = tmp_path / "reg.pt"
    train(tiny_train(out, model="regression", max_steps=1), samples=samples)
    with pytest.raises(ValueError, match="regression checkpoint; only a Flow6D one tracks"):
        ckpt_io.set_tracking_prior_dims(out, "pose")


@pytest.mark.parametrize("predict", ["endpoint", "endpoint-offset"])
def test_endpoint_outputs_and_what_a_silent_network_does(samples, predict):
    from perception.bins import PoseBins

    cfg = tiny_flow6d()
    cfg.cfm.predict = predict
    data = prepare_dataset(samples[:8], cfg.frame, cfg.encoder)
    model = Flow6D(cfg, PoseBins.from_translations(cfg.num_bins, torch.from_numpy(np.asarray(data["t"])[:, 0])))
    last = model.velocity.net[-1]
    torch.nn.init.zeros_(last.weight)
    torch.nn.init.zeros_(last.bias)
    g = torch.randn(4, model.encoder.out_dim)
    z = torch.randn(4, 6)
    t = torch.full((4,), 0.3)
    v = model._velocity(g, z, t)
    a = 1 - cfg.cfm.sigma_min
    # a network that outputs 0 aims at the origin (endpoint) or stays where it is (offset)
    expected = (-a * z) / (1 - a * 0.3) if predict == "endpoint" else (1 - a) * z / (1 - a * 0.3)
    torch.testing.assert_close(v, expected)
    loss, info = model.compute_loss(to_torch(data))
    assert torch.isfinite(loss) and info["cfm"] >= 0


def test_set_preprocessing_changes_cleaning_only(trained_ckpt, samples):
    est = Flow6DEstimator.from_checkpoint(trained_ckpt)
    s = samples[0]
    before = est.estimate(s["points"], T_world_cam=s["T_world_cam"], seed=1)
    weights = {k: v.clone() for k, v in est.model.state_dict().items()}
    est.set_preprocessing(outlier_factor=4.0, support_margin=0.006)
    assert est.config.encoder.outlier_factor == 4.0 and est.config.encoder.support_margin == 0.006
    assert est.model.config.encoder.outlier_factor == 0.0  # the loaded model's own config is untouched
    assert all(torch.equal(v, est.model.state_dict()[k]) for k, v in weights.items())
    est.set_preprocessing(outlier_factor=0.0, support_margin=0.0)
    again = est.estimate(s["points"], T_world_cam=s["T_world_cam"], seed=1)
    np.testing.assert_array_equal(before.R, again.R)
    with pytest.raises(ValueError, match="preprocessing fields are"):
        est.set_preprocessing(num_points=12)
    with pytest.raises(ValueError, match="outlier_factor must be"):
        est.set_preprocessing(outlier_factor=0.5)


def test_evaluate_preprocess_flag_parses_numbers_only():
    from flow6d_cli.evaluate import parse_preprocessing

    assert parse_preprocessing(["outlier_factor=4", "support_margin=0.006"]) == {"outlier_factor": 4.0,
                                                                                 "support_margin": 0.006}
    for bad in ("outlier_factor", "outlier_factor=four"):
        with pytest.raises(ValueError, match="--preprocess needs FIELD=NUMBER"):
            parse_preprocessing([bad])


def test_checkpoint_set_preprocessing_writes_a_copy_with_only_the_cleaning_changed(trained_ckpt, tmp_path):
    out = tmp_path / "copy.pt"
    ckpt_io.set_preprocessing(trained_ckpt, out, outlier_factor=4.0)
    before, after = ckpt_io.load(trained_ckpt), ckpt_io.load(out)
    assert after.config.encoder.outlier_factor == 4.0 and before.config.encoder.outlier_factor == 0.0
    assert after.train_stats["preprocessing_set"] == {"outlier_factor": 4.0}
    assert all(torch.equal(v, after.model.state_dict()[k]) for k, v in before.model.state_dict().items())
    with pytest.raises(ValueError, match="preprocessing fields are"):
        ckpt_io.set_preprocessing(trained_ckpt, tmp_path / "bad.pt", num_points=4)
    with pytest.raises(ValueError, match="outlier_factor must be"):
        ckpt_io.set_preprocessing(trained_ckpt, tmp_path / "bad.pt", outlier_factor=0.5)
    assert not (tmp_path / "bad.pt").exists()
