import math

import numpy as np
import pytest
import torch

from perception import geometry as g
from sim import geometry as sg


def random_rotations(n: int, seed: int = 0) -> torch.Tensor:
    q = torch.randn(n, 4, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    return torch.from_numpy(sg.quat_to_matrix(q.numpy()))


def test_euler_matches_sim_convention():
    rpy = torch.tensor([[0.3, -0.7, 2.1], [-2.5, 1.2, -0.4]], dtype=torch.float64)
    np.testing.assert_allclose(g.euler_to_matrix(rpy).numpy(), sg.euler_to_matrix(rpy.numpy()), atol=1e-15)


def test_euler_round_trip_float64():
    R = random_rotations(1000)
    back = g.euler_to_matrix(g.matrix_to_euler(R))
    assert (back - R).abs().max() < 1e-13
    rpy = g.matrix_to_euler(R)
    assert rpy[:, 1].abs().max() <= math.pi / 2 + 1e-15


@pytest.mark.parametrize("pitch", [math.pi / 2, -math.pi / 2, math.pi / 2 - 1e-7, -math.pi / 2 + 1e-9, math.pi / 2 - 1e-3])
def test_euler_round_trip_near_gimbal_lock(pitch):
    rpy = torch.tensor([[0.4, pitch, -1.1], [-2.0, pitch, 3.0]], dtype=torch.float64)
    R = g.euler_to_matrix(rpy)
    back = g.euler_to_matrix(g.matrix_to_euler(R))
    assert (back - R).abs().max() < 1e-12


def test_euler_at_lock_sets_roll_zero():
    R = g.euler_to_matrix(torch.tensor([0.4, math.pi / 2, -1.1], dtype=torch.float64))
    rpy = g.matrix_to_euler(R)
    assert rpy[0] == 0.0
    assert abs(rpy[2] - (-1.1 - 0.4)) < 1e-12


def test_rot6d_round_trip_and_validity():
    R = random_rotations(50)
    assert (g.rot6d_to_matrix(g.matrix_to_rot6d(R)) - R).abs().max() < 1e-13
    M = g.rot6d_to_matrix(torch.randn(50, 6, dtype=torch.float64))
    eye = torch.eye(3, dtype=torch.float64).expand(50, 3, 3)
    assert (M.transpose(-1, -2) @ M - eye).abs().max() < 1e-12
    assert (torch.linalg.det(M) - 1).abs().max() < 1e-12


def test_geodesic_angle_matches_sim_and_small_angles():
    A, B = random_rotations(20, 1), random_rotations(20, 2)
    np.testing.assert_allclose(np.degrees(g.geodesic_angle(A, B).numpy()), sg.rotation_angle_deg(A.numpy(), B.numpy()), atol=1e-9)
    small = g.euler_to_matrix(torch.tensor([1e-8, 0, 0], dtype=torch.float64))
    assert abs(g.geodesic_angle(torch.eye(3, dtype=torch.float64), small).item() - 1e-8) < 1e-15


def test_symmetric_error_hand_made():
    eye = torch.eye(3, dtype=torch.float64)
    spun = g.rotz(torch.tensor(2.0, dtype=torch.float64))  # any spin about the up axis
    tilted = g.euler_to_matrix(torch.tensor([math.radians(10), 0, 0], dtype=torch.float64))
    assert g.rotation_error(spun, eye, True).item() < 1e-12
    assert abs(g.rotation_error(spun, eye, False).item() - 2.0) < 1e-12
    assert abs(math.degrees(g.rotation_error(tilted @ spun, eye, True).item()) - 10) < 1e-9
    flipped = g.euler_to_matrix(torch.tensor([math.pi, 0, 0], dtype=torch.float64))
    assert abs(g.rotation_error(flipped, eye, True).item() - math.pi) < 1e-12
    batch = g.rotation_error(torch.stack([spun, spun]), torch.stack([eye, eye]), torch.tensor([True, False]))
    assert batch[0] < 1e-12 and abs(batch[1] - 2.0) < 1e-12


def test_canonical_symmetric_rotation_is_a_function_of_the_z_axis():
    R = random_rotations(30, 3)
    ref = torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)
    spin = g.rotz(torch.rand(30, dtype=torch.float64) * 6.28)
    a, b = g.canonical_symmetric_rotation(R, ref), g.canonical_symmetric_rotation(R @ spin, ref)
    assert (a - b).abs().max() < 1e-10
    assert (a[:, :, 2] - R[:, :, 2]).abs().max() < 1e-12  # same up axis
    # x axis leans toward the reference: its projection on ref is maximal over spins
    assert ((a[:, :, 0] * ref).sum(-1) >= ((R @ spin)[:, :, 0] * ref).sum(-1) - 1e-12).all()


def test_two_fold_symmetric_error_and_canonical_member():
    eye = torch.eye(3, dtype=torch.float64)
    half_turn = g.rotz(torch.tensor(math.pi, dtype=torch.float64))
    quarter = g.rotz(torch.tensor(math.pi / 2, dtype=torch.float64))
    small = g.rotz(torch.tensor(math.radians(3.0), dtype=torch.float64))
    # a box looks the same after a half turn, not after a quarter turn
    assert g.rotation_error(half_turn @ small, eye, 2).item() == pytest.approx(math.radians(3.0), abs=1e-9)
    assert g.rotation_error(quarter, eye, 2).item() == pytest.approx(math.pi / 2, abs=1e-9)
    assert g.rotation_error(half_turn, eye, 1).item() == pytest.approx(math.pi, abs=1e-9)
    batch = g.rotation_error(torch.stack([half_turn, half_turn, small]), torch.stack([eye, eye, eye]),
                             torch.tensor([2, 1, 0]))
    assert batch[0] < 1e-9 and abs(batch[1] - math.pi) < 1e-9 and batch[2] < 1e-9
    # the canonical member is one of {R, R Rz(pi)} and does not depend on which was given
    R = random_rotations(20, 5)
    ref = torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)
    a = g.canonical_symmetric_rotation(R, ref, 2)
    b = g.canonical_symmetric_rotation(R @ half_turn, ref, 2)
    assert (a - b).abs().max() < 1e-10
    assert torch.minimum(g.geodesic_angle(a, R), g.geodesic_angle(a, R @ half_turn)).max() < 1e-9
    assert (g.canonical_symmetric_rotation(R, ref, 1) - R).abs().max() == 0


def _rx(angle):
    c, s = math.cos(angle), math.sin(angle)
    return torch.tensor([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]], dtype=torch.float64)


def test_flip_symmetry_forgives_upside_down_and_nothing_else():
    from perception.geometry import FLIP, canonical_symmetric_rotation, rotation_error, symmetry_code

    R = _rx(0.3)
    upside_down = R @ _rx(math.pi)
    assert symmetry_code(0, True) == FLIP and symmetry_code(2, False) == 2
    # A can (continuous about z, plus flip): upside down costs nothing; without the flip, 180 deg.
    assert float(rotation_error(upside_down, R, symmetry_code(0, True))) < 1e-9
    assert abs(float(rotation_error(upside_down, R, 0)) - math.pi) < 1e-9
    # A box (2-fold plus flip): a half turn about y is the flip composed with the 2-fold spin.
    about_y = R @ torch.tensor([[-1.0, 0, 0], [0, 1.0, 0], [0, 0, -1.0]], dtype=torch.float64)
    assert float(rotation_error(about_y, R, symmetry_code(2, True))) < 1e-9
    assert abs(float(rotation_error(about_y, R, 2)) - math.pi) < 1e-9
    # Other rotations keep their error: a 40 deg tilt stays 40 deg.
    tilted = R @ _rx(math.radians(40))
    assert abs(math.degrees(float(rotation_error(tilted, R, symmetry_code(0, True)))) - 40) < 1e-6
    # Canonicalization picks the member whose z leans toward `up`, in float64.
    up = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    ref = torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)
    a = canonical_symmetric_rotation(upside_down, ref, symmetry_code(0, True), up)
    b = canonical_symmetric_rotation(R, ref, symmetry_code(0, True), up)
    assert torch.allclose(a, b, atol=1e-12) and float(a[2, 2]) > 0
    # Without `up` the flip is left alone (the nearest-member use passes its own up).
    c = canonical_symmetric_rotation(upside_down, ref, symmetry_code(0, True))
    assert float(c[2, 2]) < 0


@pytest.mark.parametrize("pitch", [None, math.pi / 2, -math.pi / 2, math.pi / 2 - 1e-7, -math.pi / 2 + 1e-12])
def test_numpy_and_torch_euler_agree_in_float64(pitch):
    """sim.geometry (numpy) and perception.geometry (torch) are one convention and one formula."""
    rng = np.random.default_rng(5)
    rpy = rng.uniform(-math.pi, math.pi, (200, 3))
    if pitch is not None:
        rpy[:, 1] = pitch
    R_np = sg.euler_to_matrix(rpy)
    R_t = g.euler_to_matrix(torch.from_numpy(rpy))
    np.testing.assert_allclose(R_t.numpy(), R_np, atol=1e-15)
    np.testing.assert_allclose(g.matrix_to_euler(R_t).numpy(), sg.matrix_to_euler(R_np), atol=1e-12)
    # Within GIMBAL_EPS of the lock roll is folded into yaw: the round trip is exact to about that.
    np.testing.assert_allclose(sg.euler_to_matrix(sg.matrix_to_euler(R_np)), R_np, atol=2 * sg.GIMBAL_EPS)
