import numpy as np
import pytest

from perception.config import EncoderConfig
from perception.geometry import FLIP
from perception.processor import (check_points, compute_grouping, prepare_cloud, prepare_dataset,
                                  group_rows, prepare_points, prepare_targets, symmetry_order)
from sim.geometry import euler_to_matrix
from tests.perception.conftest import tiny_encoder


def test_grouping_shapes_and_ranges():
    cfg = EncoderConfig()
    p = np.random.default_rng(0).normal(size=(1024, 3)).astype(np.float32)
    g = compute_grouping(p, cfg)
    assert g.idx1.shape == (128,) and g.nbr1.shape == (128, 16)
    assert g.idx2.shape == (32,) and g.nbr2.shape == (32, 16)
    assert g.nbr1.max() < 1024 and g.nbr2.max() < 128 and len(set(g.idx1.tolist())) == 128
    # each centroid is its own nearest neighbour
    assert all(g.idx1[i] in g.nbr1[i] for i in range(128))


def test_grouping_is_invariant_to_rigid_motion():
    cfg = tiny_encoder()
    p = np.random.default_rng(1).normal(size=(256, 3)).astype(np.float64)
    R = euler_to_matrix(np.array([0.3, -1.0, 2.0]))
    q = p @ R.T + np.array([0.1, -0.2, 0.3])
    a, b = compute_grouping(p.astype(np.float32), cfg), compute_grouping(q.astype(np.float32), cfg)
    assert np.array_equal(a.idx1, b.idx1) and np.array_equal(a.idx2, b.idx2)
    assert all(set(x) == set(y) for x, y in zip(a.nbr1, b.nbr1))


def _rows(n: int, cfg: EncoderConfig) -> list[dict]:
    rng = np.random.default_rng(5)
    return [prepare_points(rng.normal(size=(1500, 3)) * 0.05, None, "camera", cfg, rng) for _ in range(n)]


def test_prepare_cloud_is_prepare_points_then_grouping():
    cfg = EncoderConfig()
    points = np.random.default_rng(6).normal(size=(1500, 3)) * 0.05
    whole = prepare_cloud(points, None, "camera", cfg, np.random.default_rng(7))
    rows = group_rows([prepare_points(points, None, "camera", cfg, np.random.default_rng(7))], cfg)
    assert whole.keys() == rows[0].keys()
    assert all(np.array_equal(whole[k], rows[0][k]) for k in whole)


def test_grouping_on_threads_equals_one_thread():
    cfg = EncoderConfig()
    one = group_rows(_rows(5, cfg), cfg, threads=1)
    two = group_rows(iter(_rows(5, cfg)), cfg, threads=2)
    for a, b in zip(one, two):
        assert all(np.array_equal(a[k], b[k]) for k in ("idx1", "nbr1", "idx2", "nbr2"))


def test_grouping_threads_work_in_a_forked_child():
    """The child inherits the parent's pool object but not its threads; it must build its own."""
    import multiprocessing as mp

    cfg = EncoderConfig()
    group_rows(_rows(3, cfg), cfg, threads=2)  # the parent's pool exists
    ctx = mp.get_context("fork")
    with ctx.Pool(1) as pool:
        result = pool.apply_async(_group_in_child)
        assert result.get(timeout=60) == 3


def _group_in_child() -> int:
    cfg = EncoderConfig()
    rows = group_rows(_rows(3, cfg), cfg, threads=2)
    return sum("nbr1" in r for r in rows)


@pytest.mark.parametrize("points, message", [
    (np.zeros((0, 3)), "empty"),
    (np.zeros((10, 3)), "at least 32"),
    (np.full((100, 3), np.nan), "NaN"),
    (np.zeros((100, 2)), "shape"),
])
def test_bad_clouds(points, message):
    with pytest.raises(ValueError, match=message):
        check_points(points)


def test_prepare_cloud_and_targets(samples):
    s = samples[0]
    rng = np.random.default_rng(0)
    for frame in ("camera", "gravity"):
        c = prepare_cloud(s["points"], s["T_world_cam"], frame, tiny_encoder(), rng)
        assert c["points"].shape == (256, 3) and abs(c["points"].mean(0)).max() < 1e-6
        t = prepare_targets(s, c, frame)
        # the target pose maps back to the camera-frame ground truth (up to symmetric spin)
        R_cam = c["R_work_cam"].T @ t["R"][0]
        t_cam = c["R_work_cam"].T @ t["t"][0] + c["centroid"]
        np.testing.assert_allclose(t_cam, s["T_cam_part"][0, :3, 3], atol=1e-9)
        np.testing.assert_allclose(R_cam[:, 2], s["T_cam_part"][0, :3, 2], atol=1e-9)
        if frame == "gravity":  # upright object: tilt-free in the gravity frame
            assert abs(t["R"][0][2, 2] - 1) < 1e-9


def test_symmetry_flags():
    assert symmetry_order("can", True) == FLIP and symmetry_order("bottle", False) == 0
    assert symmetry_order("mug", False) == 0 and symmetry_order("mug", True) == 1
    assert symmetry_order("box", False) == 2 + FLIP and symmetry_order("laptop") == 1


def test_prepare_dataset_stacks(samples):
    d = prepare_dataset(samples[:4], "gravity", tiny_encoder())
    assert d["points"].shape == (4, 256, 3) and d["R"].shape == (4, 1, 3, 3) and d["symmetry"].shape == (4,)


def test_support_margin_drops_table_points_only_when_asked():
    from perception.processor import above_support

    T_world_cam = np.eye(4)
    T_world_cam[:3, :3] = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])  # looking straight down
    T_world_cam[2, 3] = 1.0  # 1 m above the table
    rng = np.random.default_rng(0)
    obj = np.c_[rng.uniform(-0.05, 0.05, (200, 2)), rng.uniform(0.85, 0.99, 200)]  # z_world 0.01..0.15
    table = np.c_[rng.uniform(-0.1, 0.1, (40, 2)), np.full(40, 0.999)]  # 1 mm above the table
    kept = above_support(np.r_[obj, table], T_world_cam, 0.006)
    assert len(kept) == 200 and np.array_equal(kept, obj)
    assert len(above_support(table, T_world_cam, 0.006)) == 40  # nothing would remain: keep all
    cfg = EncoderConfig(num_points=128, sa1_centroids=32, sa2_centroids=8, sa1_neighbors=8, sa2_neighbors=4,
                        support_margin=0.006)
    cloud = prepare_cloud(np.r_[obj, table], T_world_cam, "gravity", cfg, np.random.default_rng(1))
    np.testing.assert_allclose(cloud["centroid"][2], obj[:, 2].mean(), atol=0.01)


def _sphere_with_strays(n_surface=1004, n_strays=20, seed=0):
    """A 5 cm sphere's surface sampled densely, plus strays 4 to 10 cm off it, shuffled together."""
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n_surface, 3))
    surface = 0.05 * v / np.linalg.norm(v, axis=1, keepdims=True)
    d = rng.normal(size=(n_strays, 3))
    strays = (0.09 + 0.06 * rng.uniform(size=(n_strays, 1))) * d / np.linalg.norm(d, axis=1, keepdims=True)
    points = np.r_[surface, strays] + np.array([0.0, 0.0, 0.8])
    is_stray = np.r_[np.zeros(n_surface, bool), np.ones(n_strays, bool)]
    order = rng.permutation(len(points))
    return points[order], is_stray[order]


def test_drop_isolated_replaces_strays_by_surface_points():
    from perception.processor import drop_isolated

    points, is_stray = _sphere_with_strays()
    out = drop_isolated(points, 4.0, np.random.default_rng(0))
    assert out.shape == points.shape
    radius = np.linalg.norm(out - np.array([0.0, 0.0, 0.8]), axis=1)
    np.testing.assert_allclose(radius, 0.05, atol=1e-9)  # every stray is gone, only surface points remain
    surface = {tuple(p) for p in points[~is_stray]}
    assert all(tuple(p) in surface for p in out)
    assert len({tuple(p) for p in out}) >= 0.98 * len(surface)  # the surface itself is kept


def test_drop_isolated_leaves_a_clean_cloud_and_a_tiny_one_alone():
    from perception.processor import MIN_POINTS, drop_isolated

    points, is_stray = _sphere_with_strays(n_strays=0)
    assert np.array_equal(drop_isolated(points, 4.0, np.random.default_rng(0)), points)
    few = np.r_[points[: MIN_POINTS - 1], [[1.0, 1.0, 1.0]]]  # dropping the stray would leave too few
    assert np.array_equal(drop_isolated(few, 4.0, np.random.default_rng(0)), few)


def test_outlier_factor_moves_the_centroid_back_onto_the_object():
    points, _ = _sphere_with_strays(n_surface=1000, n_strays=0, seed=3)
    rng = np.random.default_rng(4)  # 24 strays scattered on one side, 15 to 45 cm off the centre
    strays = np.c_[rng.uniform(0.15, 0.45, 24), rng.uniform(-0.15, 0.15, (24, 2))] + np.array([0.0, 0.0, 0.8])
    points = np.r_[points, strays]
    cfg = dict(num_points=512, sa1_centroids=32, sa2_centroids=8, sa1_neighbors=8, sa2_neighbors=4)
    off = prepare_cloud(points, None, "camera", EncoderConfig(**cfg), np.random.default_rng(1))
    on = prepare_cloud(points, None, "camera", EncoderConfig(**cfg, outlier_factor=4.0), np.random.default_rng(1))
    assert abs(off["centroid"][0]) > 0.004
    assert abs(on["centroid"][0]) < 0.002


@pytest.mark.parametrize("factor", [-1.0, 0.5, 1.0])
def test_outlier_factor_must_be_off_or_above_one(factor):
    with pytest.raises(ValueError, match="outlier_factor"):
        EncoderConfig(outlier_factor=factor)


def test_cloud_extent_uses_numpys_percentiles():
    from perception.processor import cloud_extent

    rng = np.random.default_rng(8)
    for n in (32, 33, 100, 1024, 4999):
        p = rng.normal(size=(n, 3)) * rng.uniform(0.01, 1.0, size=3)
        lo, hi = np.percentile(p, [1.0, 99.0], axis=0)
        assert cloud_extent(p) == pytest.approx(float(np.linalg.norm(hi - lo)), rel=1e-12)


def test_degenerate_cloud_checks_at_their_thresholds():
    rng = np.random.default_rng(9)
    line = np.outer(rng.uniform(-0.1, 0.1, 200), [0.3, 0.5, 0.8]) + [0.2, 0.1, 1.0]
    with pytest.raises(ValueError, match="one line"):
        check_points(line)
    with pytest.raises(ValueError, match="same point"):
        check_points(np.tile([0.2, 0.1, 1.0], (100, 1)))
    # A plane (one face of a box) and a line with millimetre noise across it are fine.
    plane = np.c_[rng.uniform(-0.05, 0.05, (200, 2)), np.zeros(200)] + [0.0, 0.0, 0.8]
    assert check_points(plane) is plane
    noisy = line + rng.normal(scale=1e-3, size=line.shape)
    assert check_points(noisy) is noisy
