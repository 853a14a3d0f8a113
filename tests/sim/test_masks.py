"""The instance-mask error model."""
import dataclasses

import numpy as np
import pytest

from sim.masks import MaskErrorConfig, corrupt_mask

OFF = dict(bleed_probability=0.0, max_blobs=0)


def _disc(radius=50, shape=(240, 320), centre=(120, 160)):
    rr, cc = np.mgrid[0:shape[0], 0:shape[1]]
    return (rr - centre[0]) ** 2 + (cc - centre[1]) ** 2 <= radius ** 2


def test_disabled_model_returns_the_exact_mask():
    mask = _disc()
    out = corrupt_mask(mask, MaskErrorConfig(), np.random.default_rng(0))
    assert np.array_equal(out, mask) and out is not mask


def test_dilation_and_erosion_move_the_boundary_by_the_drawn_radius():
    mask = _disc(radius=50)  # sqrt(area) = 88.6 px: scale 0.886
    grow = MaskErrorConfig(enabled=True, boundary_px_min=3.0, boundary_px_max=3.0, **OFF)
    out = corrupt_mask(mask, grow, np.random.default_rng(0))
    assert (out & mask).sum() == mask.sum()  # nothing lost
    rows, cols = np.nonzero(out)
    radius = np.sqrt((rows - 120) ** 2 + (cols - 160) ** 2).max()
    assert 50 + 2 <= radius <= 50 + 3.5  # 3 px * 0.886 = 2.66: 2 or 3 px
    shrink = dataclasses.replace(grow, boundary_px_min=-3.0, boundary_px_max=-3.0)
    out = corrupt_mask(mask, shrink, np.random.default_rng(0))
    assert (out & ~mask).sum() == 0 and mask.sum() - out.sum() > 2 * np.pi * 50  # a ring of at least 2 px lost


def test_bleeding_spills_on_one_side_only():
    mask = _disc(radius=40)
    cfg = MaskErrorConfig(enabled=True, boundary_px_min=0.0, boundary_px_max=0.0, bleed_probability=1.0,
                          bleed_px_min=6.0, bleed_px_max=6.0, max_blobs=0)
    out = corrupt_mask(mask, cfg, np.random.default_rng(5))
    gained = out & ~mask
    rows, cols = np.nonzero(gained)
    assert gained.sum() > 0
    # The gained pixels lie in one half-plane through the mask's centre: their mean is off-centre.
    offset = np.hypot(rows.mean() - 120, cols.mean() - 160)
    assert offset > 20


def test_errors_scale_with_the_object():
    cfg = MaskErrorConfig(enabled=True, boundary_px_min=2.0, boundary_px_max=2.0, **OFF)
    small, large = _disc(radius=12), _disc(radius=100)
    gain = lambda m: (corrupt_mask(m, cfg, np.random.default_rng(0)) & ~m).sum() / m.sum()
    # Pixel shifts scale with the object, so the relative gain stays within a factor of about two.
    assert 0.5 < gain(small) / gain(large) < 2.5


def test_empty_mask_stays_empty_and_blobs_stay_near_the_object():
    cfg = MaskErrorConfig(enabled=True, max_blobs=3, bleed_probability=0.0)
    assert not corrupt_mask(np.zeros((50, 60), bool), cfg, np.random.default_rng(0)).any()
    mask = np.zeros((480, 640), bool)
    mask[200:260, 300:360] = True
    rng = np.random.default_rng(1)
    for _ in range(20):
        rows, cols = np.nonzero(corrupt_mask(mask, cfg, rng))
        assert rows.min() >= 200 - cfg.max_reach_px and cols.max() <= 360 + cfg.max_reach_px


def test_bad_ranges_are_refused():
    with pytest.raises(ValueError, match="min <= max"):
        MaskErrorConfig(boundary_px_min=3, boundary_px_max=1)
    with pytest.raises(ValueError, match="bleed_probability"):
        MaskErrorConfig(bleed_probability=1.5)
