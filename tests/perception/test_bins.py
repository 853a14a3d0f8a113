import math

import pytest
import torch

from perception.bins import PITCH, ROLL, YAW, PoseBins
from perception.geometry import euler_to_matrix, geodesic_angle, matrix_to_euler


def make(K: int = 60) -> PoseBins:
    return PoseBins.create(K, [-0.05, -0.04, -0.06], [0.05, 0.04, 0.06])


def test_index_value_round_trip():
    bins = make()
    idx = torch.randint(0, 60, (500, 6))
    assert torch.equal(bins.to_index(bins.centers(idx)), idx)
    # any value maps to a bin whose centre is within half a bin
    v = torch.rand(500, 6, dtype=torch.float64) * 2 - 1
    v[:, :3] *= math.pi
    v[:, PITCH] /= 2
    v[:, 3:] *= 0.04
    d = bins.diff(bins.centers(bins.to_index(v)), v).abs()
    w = torch.tensor(bins.width, dtype=torch.float64)
    top = v[:, PITCH] > math.pi / 2 - w[PITCH] / 2  # the last pitch bin also takes [pi/2 - w/2, pi/2]
    tol = (w / 2).expand(500, 6).clone()
    tol[top, PITCH] = w[PITCH]
    assert (d <= tol + 1e-12).all()


@pytest.mark.parametrize("K", [24, 36, 60, 100])
def test_zero_and_right_angles_at_bin_centres(K):
    bins = make(K)
    for dim in (ROLL, PITCH, YAW):
        v = torch.zeros(1, 6, dtype=torch.float64)
        c = bins.centers(bins.to_index(v))
        assert abs(c[0, dim].item()) < 1e-12, (K, dim)
    if K % 4 == 0:
        for angle in (math.pi / 2, -math.pi / 2, math.pi):
            v = torch.zeros(1, 6, dtype=torch.float64)
            v[0, YAW] = angle
            c = bins.centers(bins.to_index(v))
            assert abs(math.remainder(c[0, YAW].item() - angle, 2 * math.pi)) < 1e-12


def test_periodic_wrap_and_clip():
    bins = make()
    v = torch.zeros(2, 6, dtype=torch.float64)
    v[0, YAW], v[1, YAW] = math.pi - 1e-9, -math.pi + 1e-9  # both near 180 deg: same bin
    idx = bins.to_index(v)
    assert idx[0, YAW] == idx[1, YAW]
    v[0, 3] = 10.0  # far outside the translation range: clipped
    assert bins.to_index(v)[0, 3] == 59
    assert bins.all_centers().shape == (6, 60)


def test_serialisation_round_trip():
    bins = make()
    assert PoseBins.from_dict(bins.to_dict()) == bins


def test_from_translations_covers_the_data():
    t = torch.randn(100, 3, dtype=torch.float64) * 0.02
    bins = PoseBins.from_translations(60, t, margin=0.1)
    idx = bins.to_index(torch.cat([torch.zeros(100, 3, dtype=torch.float64), t], -1))
    assert idx[:, 3:].min() > 0 and idx[:, 3:].max() < 59


def test_gimbal_boundary_bins_are_merged():
    bins = make()
    zeros = torch.zeros(3, dtype=torch.float64)
    pitch = math.pi / 2 - 1e-4  # inside the last pitch bin, a hair from the lock
    # Two rotations 1e-4 rad apart whose Euler angles differ by a whole radian in roll and yaw.
    rpy_a = torch.tensor([1.0, pitch, 0.5], dtype=torch.float64)
    rpy_b = torch.tensor([0.0, pitch, 0.5 - 1.0], dtype=torch.float64)
    assert geodesic_angle(euler_to_matrix(rpy_a), euler_to_matrix(rpy_b)) < 2e-4
    raw_a, raw_b = bins.to_index(torch.cat([rpy_a, zeros])), bins.to_index(torch.cat([rpy_b, zeros]))
    assert raw_a[ROLL] != raw_b[ROLL]  # without merging: two targets for one look
    ia, ib = bins.encode(rpy_a, zeros), bins.encode(rpy_b, zeros)
    assert torch.equal(ia, ib)
    assert ia[ROLL] == bins.to_index(torch.zeros(6, dtype=torch.float64))[ROLL]
    # the merged target decodes close to the truth anywhere in the boundary bin
    for frac in (0.01, 0.5, 0.99):
        p = math.pi / 2 - frac * bins.width[PITCH] / 2
        for sign in (1, -1):
            rpy = torch.tensor([2.0, sign * p, -1.0], dtype=torch.float64)
            c = bins.centers(bins.encode(rpy, zeros))
            err = geodesic_angle(euler_to_matrix(c[:3]), euler_to_matrix(rpy))
            assert err < 2 * bins.width[PITCH] + bins.width[YAW], (frac, sign, err)
    # away from the lock nothing changes
    rpy = torch.tensor([0.7, 0.3, -0.3], dtype=torch.float64)
    assert torch.equal(bins.encode(rpy, zeros), bins.to_index(torch.cat([rpy, zeros])))


def test_invalid_ranges_raise():
    with pytest.raises(ValueError, match="hi > lo"):
        PoseBins.create(60, [0, 0, 0], [0, 1, 1])
    with pytest.raises(ValueError, match="num_bins"):
        PoseBins.create(1, [0, 0, 0], [1, 1, 1])
