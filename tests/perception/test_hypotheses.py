import math

import numpy as np
import pytest
import torch

from perception.estimator import Flow6DEstimator
from perception.geometry import geodesic_angle, rotz, up_axis_angle
from perception.hypotheses import chordal_mean, hypothesis_distances, pool_hypotheses
from tests.perception.test_geometry import random_rotations

ROT_TOL, TRANS_TOL = math.radians(10), 0.02


def small_rotations(n: int, deg: float, seed: int) -> torch.Tensor:
    """(n, 3, 3) rotations by `deg` about random axes."""
    g = torch.Generator().manual_seed(seed)
    axis = torch.nn.functional.normalize(torch.randn(n, 3, generator=g, dtype=torch.float64), dim=-1)
    K = torch.zeros(n, 3, 3, dtype=torch.float64)
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -axis[:, 2], axis[:, 1], -axis[:, 0]
    K = K - K.transpose(1, 2)
    return torch.linalg.matrix_exp(math.radians(deg) * K)


def test_one_hypothesis_is_returned_unchanged():
    R, t = random_rotations(4).view(4, 1, 3, 3), torch.randn(4, 1, 3, dtype=torch.float64)
    out = pool_hypotheses(R, t, 1, ROT_TOL, TRANS_TOL)
    assert torch.equal(out.R, R[:, 0]) and torch.equal(out.t, t[:, 0])
    assert out.medoid.tolist() == [0] * 4 and out.inliers.all()


def test_identical_hypotheses_pool_to_themselves_float64():
    R = random_rotations(3).unsqueeze(1).expand(3, 5, 3, 3)
    t = torch.randn(3, 1, 3, dtype=torch.float64).expand(3, 5, 3)
    out = pool_hypotheses(R, t, 1, ROT_TOL, TRANS_TOL)
    torch.testing.assert_close(out.R, R[:, 0], atol=1e-12, rtol=0)
    torch.testing.assert_close(out.t, t[:, 0], atol=1e-12, rtol=0)


def test_a_flipped_and_a_displaced_hypothesis_are_outvoted():
    R0 = random_rotations(1, seed=3)[0]
    t0 = torch.tensor([0.1, -0.05, 0.6], dtype=torch.float64)
    # four hypotheses 2 deg around R0 (in +-pairs, so their mean is R0 to first order) and 3 mm
    # around t0, one yaw flip, one 6 cm off
    d = small_rotations(2, 2.0, seed=1)
    near = torch.stack([R0 @ d[0], R0 @ d[0].T, R0 @ d[1], R0 @ d[1].T])
    R = torch.cat([near, (R0 @ rotz(torch.tensor(math.pi, dtype=torch.float64))).unsqueeze(0), near[:1]]).unsqueeze(0)
    dt = torch.tensor([[0.003, 0, 0], [-0.003, 0, 0], [0, 0.003, 0], [0, -0.003, 0], [0, 0, 0], [0.06, 0, 0]], dtype=torch.float64)
    out = pool_hypotheses(R, (t0 + dt).unsqueeze(0), 1, ROT_TOL, TRANS_TOL)
    assert out.inliers[0].tolist() == [True, True, True, True, False, False]
    assert out.medoid.item() < 4
    assert math.degrees(geodesic_angle(out.R[0], R0).item()) < 0.05
    torch.testing.assert_close(out.t[0], t0, atol=1e-12, rtol=0)


def test_spin_about_a_symmetry_axis_is_not_averaged():
    # a can: hypotheses share the up axis (up to 1 deg of tilt) but spin freely about it
    R0 = random_rotations(1, seed=5)[0]
    spins = torch.tensor([0.0, 2.0, -2.5, 1.2], dtype=torch.float64)
    tilt = small_rotations(4, 1.0, seed=2)
    R = torch.stack([tilt[h] @ R0 @ rotz(spins[h]) for h in range(4)]).unsqueeze(0)
    t = torch.zeros(1, 4, 3, dtype=torch.float64)
    out = pool_hypotheses(R, t, 0, ROT_TOL, TRANS_TOL)
    assert out.inliers.all()
    # a plain chordal mean of these would shrink toward a wrong rotation; the aligned one keeps
    # the up axis and takes the medoid's spin
    assert math.degrees(up_axis_angle(out.R[0], R0).item()) < 1.0
    spread = up_axis_angle(out.R[0].expand(4, 3, 3), R[0])
    assert spread.max() < math.radians(2.0)
    assert math.degrees(geodesic_angle(out.R[0], R[0, out.medoid.item()]).item()) < 2.0


def test_two_fold_members_count_as_the_same_pose():
    R0 = random_rotations(1, seed=7)[0]
    flip = R0 @ rotz(torch.tensor(math.pi, dtype=torch.float64))
    R = torch.stack([R0, flip, R0, flip]).unsqueeze(0)
    t = torch.zeros(1, 4, 3, dtype=torch.float64)
    D = hypothesis_distances(R, t, 2, ROT_TOL, TRANS_TOL)
    assert D.abs().max() < 1e-6
    out = pool_hypotheses(R, t, 2, ROT_TOL, TRANS_TOL)
    assert out.inliers.all()
    assert geodesic_angle(out.R[0], R[0, out.medoid.item()]).item() < 1e-6


def test_chordal_mean_of_symmetric_pairs_is_the_centre_and_proper():
    R0 = random_rotations(2, seed=11)
    d = small_rotations(2, 5.0, seed=4)
    R = torch.stack([R0 @ d[0], R0 @ d[0].transpose(-1, -2)], dim=1)
    M = chordal_mean(R, torch.ones(2, 2, dtype=torch.float64))
    torch.testing.assert_close(M, R0, atol=1e-12, rtol=0)
    torch.testing.assert_close(torch.det(M), torch.ones(2, dtype=torch.float64))


def test_bad_shapes_and_tolerances_are_refused():
    with pytest.raises(ValueError, match="expected R"):
        pool_hypotheses(torch.eye(3).expand(2, 3, 3), torch.zeros(2, 3), 1, ROT_TOL, TRANS_TOL)
    with pytest.raises(ValueError, match="tolerances"):
        pool_hypotheses(torch.eye(3).expand(1, 2, 3, 3), torch.zeros(1, 2, 3), 1, 0.0, TRANS_TOL)


def test_estimator_pools_resampled_runs(trained_ckpt, samples):
    est = Flow6DEstimator.from_checkpoint(trained_ckpt)
    pts = np.stack([s["points"] for s in samples[:2]])
    Tw = np.stack([s["T_world_cam"] for s in samples[:2]])
    one = est.estimate(pts, T_world_cam=Tw, hypotheses=1, seed=4)
    many = est.estimate(pts, T_world_cam=Tw, hypotheses=4, seed=4, return_trace=True)
    assert one.hypotheses == 1 and many.hypotheses == 4
    assert many.R.shape == one.R.shape and many.t.shape == one.t.shape and many.extents.shape == one.extents.shape
    assert many.diagnostics.top_bins.shape == one.diagnostics.top_bins.shape and many.diagnostics.centroid.shape == (2, 3)
    assert many.diagnostics.trace.dfm_probs.shape[0] == 2
    R = many.R.reshape(-1, 3, 3)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
    assert "pool" in many.timings_ms
    # deterministic for a seed
    again = est.estimate(pts, T_world_cam=Tw, hypotheses=4, seed=4)
    np.testing.assert_array_equal(again.R, many.R)
    with pytest.raises(ValueError, match="hypotheses must be >= 1"):
        est.estimate(pts, T_world_cam=Tw, hypotheses=0)
