"""The fast inference path computes what the reference did: shipped-checkpoint estimates on fixed
clouds and seeds equal the golden file written before the speed work (1e-5), for a rigid, a
regression and an articulated checkpoint; and the pieces that were rewritten equal their originals."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import torch

from perception.estimator import Flow6DEstimator

ROOT = Path(__file__).resolve().parents[2]
GOLDEN = ROOT / "tests" / "perception" / "data" / "golden_estimates.npz"
TOL = 1e-5


def _golden_module():
    spec = importlib.util.spec_from_file_location("golden_estimates", ROOT / "scripts" / "golden_estimates.py")
    mod = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("name", ["mug", "mug-regression", "laptop"])
def test_estimates_equal_golden(name):
    g = _golden_module()
    golden = np.load(GOLDEN)
    est = Flow6DEstimator.from_checkpoint(ROOT / "assets" / "checkpoints" / f"{name}.pt")
    clouds, Tw = g.golden_clouds(name)
    for run, kwargs in g.golden_runs(est, clouds, Tw).items():
        pose = est.estimate(**kwargs)
        for f in g.FIELDS:
            key = f"{name}/{run}/{f}"
            v = g.field_of(pose, f)
            assert (v is None) == (key not in golden.files), key
            if v is None:
                continue
            if np.asarray(v).dtype.kind in "iu":
                np.testing.assert_array_equal(v, golden[key], err_msg=key)
            else:
                np.testing.assert_allclose(v, golden[key], atol=TOL, rtol=0, err_msg=key)


# -- a scene in one call ---------------------------------------------------------------------------

def _scene_fields(pose):
    fields = {f: getattr(pose, f) for f in ("R", "t", "extents", "joint_axis", "joint_origin", "joint_state")}
    return fields | {f: getattr(pose.diagnostics, f) for f in ("top_bins", "top_probs", "anchor_bins", "centroid", "R_work_cam")}


def _assert_same(a, b):
    other = _scene_fields(b)
    for f, v in _scene_fields(a).items():
        w = other[f]
        assert (v is None) == (w is None), f
        if v is not None:
            np.testing.assert_array_equal(v, w, err_msg=f)


def test_scene_in_one_call_keeps_order_and_equals_per_category_calls():
    from perception.scene import SceneEstimator
    from perception.synthetic import make_laptop_samples, make_samples

    scene = SceneEstimator.from_checkpoints(ROOT / "assets" / "checkpoints", ["mug", "laptop"])
    mugs = make_samples(3, seed=4, category="mug", num_points=600)
    laptops = make_laptop_samples(2, seed=4, num_points=800)
    T = mugs[0]["T_world_cam"]  # one view
    cats = ["mug", "laptop", "mug", "mug", "laptop"]
    clouds = [mugs[0]["points"], laptops[0]["points"], mugs[1]["points"], mugs[2]["points"], laptops[1]["points"]]
    poses = scene.estimate(cats, clouds, T_world_cam=T, seed=3)
    assert [p.batch_size for p in poses] == [1] * 5
    assert [p.R.shape[1] for p in poses] == [1, 2, 1, 1, 2]  # a laptop has two parts: order kept
    mug = scene.estimators["mug"].estimate([c for c, k in zip(clouds, cats) if k == "mug"], T_world_cam=T, seed=3)
    lap = scene.estimators["laptop"].estimate([c for c, k in zip(clouds, cats) if k == "laptop"], T_world_cam=T, seed=3)
    from perception.scene import row

    for i, j in ((0, 0), (2, 1), (3, 2)):
        _assert_same(poses[i], row(mug, j))
    for i, j in ((1, 0), (4, 1)):
        _assert_same(poses[i], row(lap, j))
    # One object of each category: exactly the per-object calls.
    single = scene.estimate(["laptop", "mug"], [clouds[1], clouds[2]], T_world_cam=np.stack([T, T]), seed=3)
    _assert_same(single[0], scene.estimators["laptop"].estimate(clouds[1], T_world_cam=T, seed=3))
    _assert_same(single[1], scene.estimators["mug"].estimate(clouds[2], T_world_cam=T, seed=3))
    with pytest.raises(ValueError, match="no estimator"):
        scene.estimate(["can"], [clouds[0]], T_world_cam=T)


# -- the rewritten pieces against their originals ---------------------------------------------------

def test_conditioned_heads_equal_the_heads():
    from perception.cfm import ConditionedVelocity, EulerODESolver, OTPath, VelocityHead
    from perception.dfm import ConditionedDFM, DFMHead, DiscreteEulerSampler, PolynomialSchedule

    torch.manual_seed(0)
    head = DFMHead(64, 12, 32, 3, 4, 8).eval()
    feat = torch.randn(5, 64)
    sampler = DiscreteEulerSampler(PolynomialSchedule(2.0), 0.1)
    grid = sampler.time_grid()
    cond = ConditionedDFM(head, feat, grid)
    with torch.no_grad():
        for i in (0, 3, 9):
            x = torch.randint(0, 12, (5, 6))
            torch.testing.assert_close(cond.step(x, i), head(feat, x, grid[i].expand(5)), rtol=1e-5, atol=1e-5)
        # The sampler takes the same path with either (same draws, same bins).
        x0 = torch.randint(0, 12, (5, 6))
        a = sampler.sample(lambda x, t: head(feat, x, t), x0, torch.Generator().manual_seed(1))
        b = sampler.sample(cond, x0, torch.Generator().manual_seed(1))
        assert torch.equal(a.x, b.x)
        torch.testing.assert_close(a.probs, b.probs, rtol=1e-5, atol=1e-6)

        # Keeping only the final posterior, the first step (no jump can happen at t = 0) skips
        # its network call and still draws what it would have drawn: the same bins and posterior.
        calls = []

        class Counted:
            num_bins = cond.num_bins

            def step(self, x, i):
                calls.append(i)
                return cond.step(x, i)

        for seed in range(4):
            calls.clear()
            full = sampler.sample(lambda x, t: head(feat, x, t), x0, torch.Generator().manual_seed(seed), keep=("final",))
            fast = sampler.sample(Counted(), x0, torch.Generator().manual_seed(seed), keep=("final",))
            assert calls == list(range(1, 10))
            assert torch.equal(full.x, fast.x)
            torch.testing.assert_close(full.probs, fast.probs, rtol=1e-5, atol=1e-6)
        calls.clear()
        sampler.sample(Counted(), x0, torch.Generator().manual_seed(0), keep=("first",))
        assert calls == list(range(10))

    vel = VelocityHead(64, 32, 3, 8).eval()
    path, ode = OTPath(1e-4), EulerODESolver(0.1)
    times = ode.grid()
    for predict in ("endpoint", "velocity", "endpoint-offset"):
        field = ConditionedVelocity(vel, feat, times, path, predict)

        def reference(z, t):
            out = vel(feat, z, t)
            if predict == "velocity":
                return out
            return path.velocity_from_endpoint(out + z if predict == "endpoint-offset" else out, z, t)

        with torch.no_grad():
            z0 = torch.randn(5, 6)
            za, _ = ode.integrate(reference, z0)
            zb, _ = ode.integrate(field, z0)
        torch.testing.assert_close(za, zb, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_categorical_draws_what_multinomial_draws(dtype):
    from perception.dfm import categorical

    for seed in range(40):
        g = torch.Generator().manual_seed(seed)
        p = (torch.randn(1 + seed % 9, 6, 60, generator=g) * (1 + seed % 5)).softmax(-1).to(dtype)
        if seed % 4 == 0:
            p[..., :7] = 0  # bins with no mass are never drawn
        a = torch.multinomial(p.reshape(-1, 60), 1, generator=torch.Generator().manual_seed(seed)).view(p.shape[:-1])
        b = categorical(p, torch.Generator().manual_seed(seed))
        assert torch.equal(a, b)
        assert (b >= 7).all() or seed % 4


def test_plain_forward_is_the_modules_forward_on_the_live_weights():
    from perception.encoder import mlp, plain_forward

    torch.manual_seed(0)
    net = mlp(20, 16, 7, 3).eval()
    forward = plain_forward(net)
    h = torch.randn(4, 20)
    with torch.no_grad():
        assert torch.equal(forward(h), net(h))  # the same kernels in the same order: bitwise
        net[0].weight = torch.nn.Parameter(net[0].weight + 0.5)  # a new tensor, not an update in place
        assert torch.equal(forward(h), net(h))  # the weights are read at call time
    with pytest.raises(TypeError, match="ReLU"):
        plain_forward(torch.nn.Sequential(torch.nn.Linear(2, 2), torch.nn.ReLU()))


def test_step_cache_follows_the_weights():
    from perception.dfm import ConditionedDFM, DFMHead

    head = DFMHead(16, 6, 16, 2, 4, 8).eval()
    feat, grid, x = torch.randn(2, 16), torch.linspace(0, 1, 11), torch.randint(0, 6, (2, 6))
    before = ConditionedDFM(head, feat, grid).step(x, 2)
    with torch.no_grad():
        head.embed.weight.add_(1.0)  # what an optimizer step does
    after = ConditionedDFM(head, feat, grid).step(x, 2)
    with torch.no_grad():
        torch.testing.assert_close(after, head(feat, x, grid[2].expand(2)), rtol=1e-5, atol=1e-5)
    assert not torch.allclose(before, after)



def test_folded_batchnorm_is_kept_until_a_weight_or_statistic_changes():
    from perception.encoder import PointMLP

    mlp = PointMLP(3, (8, 4), norm=True)
    mlp.train()
    mlp(torch.randn(64, 3))  # running statistics away from their initial values
    mlp.eval()
    x = torch.randn(10, 3)

    def layer_by_layer():
        y = x
        for layer in mlp.layers:
            y = layer(y)
        return y

    with torch.no_grad():
        first = mlp.folded()
        assert mlp.folded() is first
        torch.testing.assert_close(mlp(x), layer_by_layer(), rtol=1e-5, atol=1e-6)
        mlp.layers[1].running_mean.add_(0.5)  # a statistic moved in place (a training step)
        assert mlp.folded() is not first
        torch.testing.assert_close(mlp(x), layer_by_layer(), rtol=1e-5, atol=1e-6)
        mlp.layers[0].weight.mul_(2.0)
        torch.testing.assert_close(mlp(x), layer_by_layer(), rtol=1e-5, atol=1e-6)
    with torch.inference_mode():
        made_there = mlp.folded()
        assert made_there[0][0].is_inference()
        torch.testing.assert_close(mlp(x), layer_by_layer(), rtol=1e-5, atol=1e-6)
    with torch.no_grad():  # inference tensors are not handed out of inference mode
        assert not mlp.folded()[0][0].is_inference()

def test_model_built_under_inference_mode_estimates():
    with torch.inference_mode():
        est = Flow6DEstimator.from_checkpoint(ROOT / "assets" / "checkpoints" / "mug.pt")
    g = _golden_module()
    clouds, Tw = g.golden_clouds("mug")
    pose = est.estimate(clouds[1], T_world_cam=Tw[1], seed=5, hypotheses=1)
    np.testing.assert_allclose(pose.R, np.load(GOLDEN)["mug/single_h1/R"], atol=TOL, rtol=0)


# -- fewer sampler steps ---------------------------------------------------------------------------

def test_sampler_steps_are_set_without_retraining():
    g = _golden_module()
    est = Flow6DEstimator.from_checkpoint(ROOT / "assets" / "checkpoints" / "mug.pt")
    clouds, Tw = g.golden_clouds("mug")
    assert est.sampler_steps == (10, 10)
    before = est.estimate(clouds[0], T_world_cam=Tw[0], seed=3)
    est.set_preprocessing(outlier_factor=4.0)
    est.set_sampler_steps(10, 10)  # the counts it already runs: nothing changes
    same = est.estimate(clouds[0], T_world_cam=Tw[0], seed=3)
    np.testing.assert_array_equal(before.R, same.R)
    est.set_sampler_steps(dfm=3)
    assert est.sampler_steps == (3, 10) and est.config.encoder.outlier_factor == 4.0
    est.set_sampler_steps(cfm=2)
    assert est.sampler_steps == (3, 2)
    assert est.config.dfm.step_size == pytest.approx(1 / 3) and est.config.cfm.step_size == 0.5
    # One step each: the DFM posterior at t = 0 and the endpoint head's first estimate.
    est.set_sampler_steps(1, 1)
    pose = est.estimate(clouds[:2], T_world_cam=Tw[:2], seed=3, return_trace=True)
    trace = pose.diagnostics.trace
    assert trace is not None
    R = pose.R[:, 0]
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-6)
    assert trace.dfm_states.shape[1] == 2 and trace.cfm_states.shape[1] == 2  # the start and one step
    for bad in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match="sampler steps must be an integer >= 1"):
            est.set_sampler_steps(dfm=bad)
    regression = Flow6DEstimator.from_checkpoint(ROOT / "assets" / "checkpoints" / "mug-regression.pt")
    assert regression.sampler_steps is None
    with pytest.raises(ValueError, match="regression baseline"):
        regression.set_sampler_steps(3, 2)
