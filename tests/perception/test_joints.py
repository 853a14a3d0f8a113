"""Articulated categories: tree composition (against pybullet), joint targets, metrics, head, estimator."""
import numpy as np
import pytest
import torch

from perception.estimator import Flow6DEstimator
from perception.joints import (JointHead, JointOutput, KinematicTree, compose, joint_loss, joint_targets, place,
                               rodrigues)
from perception.metrics import axis_errors_deg, line_distances, rotation_errors_deg
from perception.model import Flow6D
from perception.processor import prepare_dataset, to_torch
from perception.train import build_model
from sim.categories import ARTICULATED, build_instance, get_category
from sim.geometry import axis_angle_to_matrix, euler_to_matrix, invert_transform, make_transform
from tests.perception.conftest import tiny_laptop_train


@pytest.fixture(scope="module")
def instances(tmp_path_factory):
    cache = tmp_path_factory.mktemp("objects")
    return {c: build_instance(c, 1_000_007, cache) for c in ARTICULATED}


def _world_sample(world, instance, rng):
    """Random joint states and a random (tilted) base pose in a pybullet world; returns the dataset-format
    ground truth in a random 'camera' frame: T_cam_part from pybullet's link poses, joint lines and states."""
    limits = instance.joint_limits
    world.set_joint_states(rng.uniform(limits[:, 0], limits[:, 1]))
    world.set_object_pose(make_transform(euler_to_matrix(rng.uniform(-np.pi, np.pi, 3)), rng.uniform(-0.3, 0.3, 3)))
    T_cam_world = make_transform(euler_to_matrix(rng.uniform(-np.pi, np.pi, 3)), rng.uniform(-1, 1, 3))
    axes, origins, states = world.joint_params()
    return {"T_cam_part": T_cam_world @ world.part_poses(), "joint_axis": axes @ T_cam_world[:3, :3].T,
            "joint_origin": origins @ T_cam_world[:3, :3].T + T_cam_world[:3, 3], "joint_state": states}


@pytest.mark.parametrize("category", ARTICULATED)
def test_composition_matches_pybullet_link_poses(instances, category):
    from sim.world import World

    inst = instances[category]
    tree = KinematicTree.from_category(category)
    rng = np.random.default_rng(1)
    rest = torch.from_numpy(inst.part_centers - inst.part_centers[0])[None]  # rest box centres, root frame
    with World() as world:
        world.load_object(inst)
        for _ in range(4):
            s = _world_sample(world, inst, rng)
            T_cam_root = s["T_cam_part"][0]
            T_root_cam = invert_transform(T_cam_root)
            # GT root pose + GT joint lines (mapped into the root frame) + the instance's rest centres.
            u = torch.from_numpy(s["joint_axis"] @ T_root_cam[:3, :3].T)[None]
            q = torch.from_numpy(s["joint_origin"] @ T_root_cam[:3, :3].T + T_root_cam[:3, 3])[None]
            T_root_part = compose(tree, u, q, torch.from_numpy(s["joint_state"])[None], rest)[0].numpy()
            np.testing.assert_allclose(T_cam_root @ T_root_part, s["T_cam_part"], atol=2e-5)
            # and the training targets recover the instance's rest geometry from the sample alone
            tg = joint_targets(tree, s)
            np.testing.assert_allclose(tg["rest_center_root"], rest[0].numpy(), atol=2e-5)
            np.testing.assert_allclose(tg["joint_axis_root"], inst.joint_axes, atol=1e-5)
            d = tg["joint_origin_root"] - (inst.joint_origins - inst.part_centers[0])
            np.testing.assert_allclose(np.cross(d, inst.joint_axes), 0.0, atol=2e-5)  # same line
            np.testing.assert_allclose(tg["joint_state"], s["joint_state"])


def test_tree_of_every_category():
    for c in ARTICULATED:
        spec, tree = get_category(c), KinematicTree.from_category(c)
        assert tree.num_joints == spec.num_joints and tree.num_parts == spec.num_parts
        assert sorted(tree.order) == list(range(spec.num_joints))
    drawer = KinematicTree.from_category("drawer")
    assert drawer.types == ("prismatic",) * 3 and drawer.children == (1, 2, 3) and drawer.state_units == ("m",) * 3


def test_rodrigues_matches_sim_geometry():
    rng = np.random.default_rng(0)
    u = rng.normal(size=(5, 3))
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    a = rng.uniform(-3, 3, 5)
    np.testing.assert_allclose(rodrigues(torch.from_numpy(u), torch.from_numpy(a)).numpy(), axis_angle_to_matrix(u, a), atol=1e-12)


def test_child_pose_error_is_zero_for_exact_joints(instances):
    """Exact joint parameters + exact root pose -> every part exactly where pybullet puts it, through
    the same `place` the estimator uses (any frame: here a random camera frame)."""
    from sim.world import World

    for category in ("laptop", "eyeglasses", "drawer"):
        inst, tree = instances[category], KinematicTree.from_category(category)
        head = JointHead(8, tree, tiny_laptop_train("x", max_steps=1).flow6d.joints, 10.0)
        with World() as world:
            world.load_object(inst)
            s = _world_sample(world, inst, np.random.default_rng(2))
        tg = {k: torch.from_numpy(np.asarray(v))[None] for k, v in joint_targets(tree, s).items()}
        out = JointOutput(tg["joint_axis_root"], tg["joint_origin_root"], tg["joint_state"], tg["rest_center_root"])
        T0 = torch.from_numpy(s["T_cam_part"][0])[None]
        R, t, axis, origin = place(head, out, T0[:, :3, :3], T0[:, :3, 3])
        rot = rotation_errors_deg(R[0].numpy(), s["T_cam_part"][:, :3, :3], 1)
        np.testing.assert_allclose(rot, 0.0, atol=1e-3)
        np.testing.assert_allclose(t[0].numpy(), s["T_cam_part"][:, :3, 3], atol=1e-7)
        np.testing.assert_allclose(axis_errors_deg(axis[0].numpy(), s["joint_axis"]), 0.0, atol=1e-3)
        np.testing.assert_allclose(line_distances(origin[0].numpy(), axis[0].numpy(), s["joint_origin"], s["joint_axis"]), 0.0, atol=1e-7)


def test_joint_metrics_hand_made():
    x, y, z = np.eye(3)
    # axis: same, perpendicular, flipped (the sign is the category's convention: 180, not 0)
    np.testing.assert_allclose(axis_errors_deg(np.stack([x, y, -x]), np.stack([x, x, x])), [0, 90, 180], atol=1e-9)
    np.testing.assert_allclose(axis_errors_deg(np.array([1.0, 1.0, 0.0]), x), 45.0)
    # parallel lines 5 cm apart (the point along the line does not matter), and anti-parallel
    np.testing.assert_allclose(line_distances(np.array([0.3, 0.05, 0.0]), x, np.zeros(3), x), 0.05)
    np.testing.assert_allclose(line_distances(np.array([0.0, 0.03, 0.04]), -x, np.array([7.0, 0, 0]), x), 0.05)
    # skew lines: the x axis and a line along y through (0, 0, 0.1); intersecting lines
    np.testing.assert_allclose(line_distances(np.array([0.0, 5.0, 0.1]), y, np.array([2.0, 0, 0]), x), 0.1)
    np.testing.assert_allclose(line_distances(np.array([1.0, 1.0, 0.0]), y, np.zeros(3), x), 0.0, atol=1e-12)
    # a tiny tilt of a parallel pair still reads about the offset, not 0 or infinity
    tilt = np.array([1.0, 1e-9, 0.0])
    np.testing.assert_allclose(line_distances(np.array([0.0, 0.0, 0.02]), tilt, np.zeros(3), x), 0.02, atol=1e-9)


def test_a_few_steps_reduce_the_joint_loss(laptop_samples, tmp_path):
    for model_type in ("flow6d", "regression"):
        cfg = tiny_laptop_train(tmp_path / "m.pt", model=model_type, max_steps=1)
        cfg.flow6d.cfm.anchor_source = "noise"
        data = prepare_dataset(laptop_samples[:16], cfg.model_config.frame, cfg.model_config.encoder)
        model = build_model(cfg, data)
        batch = to_torch(data)
        head = model.joint_head
        # the untrained head predicts the training means (priors)
        np.testing.assert_allclose(head.axis_prior.numpy(), [[0, -1, 0]], atol=1e-6)
        opt = torch.optim.Adam(model.parameters(), lr=2e-3)

        def joint_loss_at():
            # train mode (batch statistics): after 20 steps BatchNorm's running means have not settled
            torch.manual_seed(5)
            with torch.no_grad():
                return model.compute_loss(batch)[1]["j_loss"]

        before = joint_loss_at()
        model.train()
        for _ in range(20):
            torch.manual_seed(5)
            loss, info = model.compute_loss(batch)
            opt.zero_grad()
            loss.backward()
            opt.step()
        after = joint_loss_at()
        assert after < 0.8 * before, (model_type, before, after)
        assert {"j_axis", "j_origin", "j_state", "j_rest", "j_pose"} <= set(info)


def test_joint_loss_is_zero_at_the_truth(laptop_samples):
    cfg = tiny_laptop_train("x", max_steps=1)
    data = prepare_dataset(laptop_samples[:4], cfg.flow6d.frame, cfg.flow6d.encoder)
    batch = to_torch(data)
    head = JointHead(8, KinematicTree.from_category("laptop"), cfg.flow6d.joints, 10.0)
    out = JointOutput(batch["joint_axis_root"], batch["joint_origin_root"], batch["joint_state"], batch["rest_center_root"])
    loss, info = joint_loss(head, out, batch, cfg.flow6d.joints)
    assert loss.item() < 1e-4 and info["j_pose"] < 1e-4


@pytest.mark.parametrize("hypotheses", [1, 3])
def test_estimator_returns_parts_and_joints(laptop_ckpt, laptop_samples, hypotheses):
    est = Flow6DEstimator.from_checkpoint(laptop_ckpt, category="laptop")
    pts = np.stack([s["points"] for s in laptop_samples[:3]])
    Tw = np.stack([s["T_world_cam"] for s in laptop_samples[:3]])
    # pooled (3): the lid and the hinge must move with the pooled root, or the check below fails
    out = est.estimate(pts, T_world_cam=Tw, hypotheses=hypotheses)
    assert out.R.shape == (3, 2, 3, 3) and out.t.shape == (3, 2, 3) and out.extents.shape == (3, 2, 3)
    assert out.joint_type == ("revolute",) and out.joint_axis.shape == (3, 1, 3) and out.joint_state.shape == (3, 1)
    np.testing.assert_allclose(np.linalg.norm(out.joint_axis, axis=-1), 1.0, atol=1e-6)
    R = out.R.reshape(-1, 3, 3)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-6)
    assert out.timings_ms["joints"] > 0
    # the hinge passes through the estimated lid's motion: revolving the lid frame about the
    # predicted line by -state gives the lid's rest orientation, i.e. the root's
    back = axis_angle_to_matrix(out.joint_axis[:, 0], -out.joint_state[:, 0]) @ out.R[:, 1]
    np.testing.assert_allclose(back, out.R[:, 0], atol=1e-5)


def test_evaluate_reports_parts_and_joints(laptop_ckpt, laptop_samples, tmp_path):
    from perception.evaluate import evaluate, format_table, write_predictions

    est = Flow6DEstimator.from_checkpoint(laptop_ckpt)
    res = evaluate(est, laptop_samples[:6], batch_size=4, latency_samples=2)
    rep = res.report
    assert [p["name"] for p in rep["parts"]] == ["base", "lid"]
    assert set(rep["parts"][1]) >= {"rot_err_deg_mean", "rot_err_deg_median", "rot_over_15deg", "trans_err_m_mean",
                                    "trans_err_norm_mean"}
    for part in rep["parts"]:
        assert 0.0 <= part["rot_over_15deg"] <= 1.0 and part["rot_err_deg_median"] >= 0.0
    assert rep["parts"][0]["rot_err_deg_mean"] == rep["metrics"]["rot_err_deg_mean"]  # the root part is the headline
    (j,) = rep["joints"]
    assert j["name"] == "lid_hinge" and j["state_unit"] == "rad"
    assert set(j) >= {"axis_err_deg_mean", "origin_err_m_mean", "state_err_mean", "state_unit"}
    assert rep["latency_ms"]["joints"] > 0 and "joint lid_hinge" in format_table(rep)
    write_predictions(res, tmp_path / "p.npz")
    with np.load(tmp_path / "p.npz") as z:
        assert z["R_pred"].shape == (6, 2, 3, 3) and z["joint_axis_pred"].shape == (6, 1, 3) and z["joint_state_pred"].shape == (6, 1)


def test_regression_baseline_predicts_child_parts(laptop_samples, tmp_path):
    from perception.evaluate import evaluate
    from perception.train import train

    out = tmp_path / "laptop-reg.pt"
    train(tiny_laptop_train(out, model="regression", max_steps=2), samples=laptop_samples)
    est = Flow6DEstimator.from_checkpoint(out)
    rep = evaluate(est, laptop_samples[:4], kind="regression", batch_size=4, latency_samples=1).report
    assert len(rep["parts"]) == 2 and len(rep["joints"]) == 1


def test_bad_input_is_refused_clearly(laptop_ckpt, laptop_samples, samples):
    with pytest.raises(ValueError, match="category 'laptop', not 'drawer'"):
        Flow6DEstimator.from_checkpoint(laptop_ckpt, category="drawer")
    est = Flow6DEstimator.from_checkpoint(laptop_ckpt)
    with pytest.raises(ValueError, match="at least 32"):
        est.estimate(laptop_samples[0]["points"][:20], T_world_cam=laptop_samples[0]["T_world_cam"])
    # a prepared batch with another point count than the model's budget
    cfg = est.config
    batch = to_torch(prepare_dataset(laptop_samples[:2], cfg.frame, cfg.encoder))
    batch["points"] = batch["points"][:, :128]
    with pytest.raises(ValueError, match="takes 256 points per cloud"):
        est.model.predict(batch)
    # a dataset of a rigid category evaluated with the laptop model
    from perception.evaluate import evaluate
    with pytest.raises(ValueError, match="1 parts but the laptop model predicts 2"):
        evaluate(est, samples[:2], batch_size=2, latency_samples=0)
    # a config whose joints disagree with the category's tree
    bad = tiny_laptop_train("x", max_steps=1).flow6d
    bad.num_joints = 3
    from perception.bins import PoseBins
    with pytest.raises(ValueError, match="'laptop' has 2 parts and 1 joints"):
        Flow6D(bad, PoseBins.create(60, [-1] * 3, [1] * 3))
    # rigid samples cannot train an articulated model
    from perception.train import train
    with pytest.raises(ValueError, match="samples are of category 'mug' but the model is configured for 'laptop'"):
        train(tiny_laptop_train("/tmp/never.pt", max_steps=1), samples=samples[:4])
