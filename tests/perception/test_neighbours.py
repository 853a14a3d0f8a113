"""The compiled neighbourhood kernels against independent references: fpsample's exact FPS,
float64 brute-force distances, and the documented tie conventions."""
import fpsample
import numpy as np
import pytest

from perception.neighbours import farthest_point_sample, knn, kth_nearest_distance


def _clouds(seed: int, n: int = 12):
    """Random clouds, some with repeated points (exact FPS ties), some on a 5 mm grid (distance ties)."""
    rng = np.random.default_rng(seed)
    for i in range(n):
        p = rng.normal(size=(600, 3)) * rng.uniform(0.02, 0.2)
        if i % 3 == 0:
            p[rng.integers(0, 600, 200)] = p[rng.integers(0, 600, 200)]
        if i % 4 == 1:
            p = np.round(p * 200) / 200
        yield p.astype(np.float32)


def test_fps_equals_fpsample_including_ties():
    for p in _clouds(0):
        for n in (1, 7, 128):
            expected = fpsample.fps_sampling(p, n, start_idx=0).astype(np.int64)
            assert np.array_equal(farthest_point_sample(p, n), expected)


def test_fps_on_clouds_shorter_than_and_equal_to_the_lanes():
    from perception.neighbours import LANES

    rng = np.random.default_rng(8)
    for N in (3, LANES - 1, LANES, LANES + 1, 2 * LANES):
        p = rng.normal(size=(N, 3)).astype(np.float32)
        p[N // 2] = p[0]  # a repeated point: a tie at distance 0
        assert np.array_equal(farthest_point_sample(p, N), fpsample.fps_sampling(p, N, start_idx=0).astype(np.int64))


def test_fps_picks_the_farthest_point_each_time():
    p = next(_clouds(1)).astype(np.float64)
    idx = farthest_point_sample(p, 20)
    assert idx[0] == 0 and len(set(idx.tolist())) == 20
    for s in range(1, 20):
        nearest = np.min(((p[:, None] - p[idx[:s]][None]) ** 2).sum(-1), axis=1)
        assert nearest[idx[s]] == pytest.approx(nearest.max(), rel=1e-5)


def test_knn_matches_brute_force_nearest_first():
    rng = np.random.default_rng(2)
    ref = rng.normal(size=(500, 3)).astype(np.float32)
    query = rng.normal(size=(40, 3)).astype(np.float32)
    got = knn(query, ref, 16)
    d = ((query[:, None].astype(np.float64) - ref[None]) ** 2).sum(-1)
    assert np.array_equal(got, np.argsort(d, axis=1, kind="stable")[:, :16])


def test_knn_sets_hold_the_k_smallest_distances_under_ties():
    for p in _clouds(3):
        q = p[::7]
        got = knn(q, p, 16)
        d = ((q[:, None].astype(np.float64) - p[None]) ** 2).sum(-1)
        kth = np.sort(d, axis=1)[:, 15]
        chosen = np.take_along_axis(d, got, 1)
        assert np.all(chosen <= kth[:, None] * (1 + 1e-5) + 1e-12)
        assert np.all(np.diff(chosen, axis=1) >= -1e-9 * (1 + chosen[:, 1:]))  # nearest first
        assert all(len(set(row.tolist())) == 16 for row in got)


def test_knn_equal_distances_keep_the_lower_index_first():
    ref = np.array([[1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0], [3, 0, 0]], dtype=np.float32)
    assert knn(np.zeros((1, 3), np.float32), ref, 3).tolist() == [[0, 1, 2]]


def test_kth_nearest_distance():
    rng = np.random.default_rng(4)
    p = rng.normal(size=(300, 3)).astype(np.float32)
    ref = p[:64]
    d = np.sqrt(((p[:, None].astype(np.float64) - ref[None]) ** 2).sum(-1))
    for k in (1, 2, 5):
        np.testing.assert_allclose(kth_nearest_distance(p, ref, k), np.sort(d, axis=1)[:, k - 1], rtol=1e-5, atol=1e-6)
    assert np.all(kth_nearest_distance(ref, ref, 1) == 0)  # a reference point is its own nearest


def test_kth_distance_lanes_equal_the_sorted_insertion_bit_for_bit():
    """`_kth_smallest` (every query a lane) against `_smallest`'s k-th column, on clouds with
    repeated points and distance ties, queries inside and outside the references."""
    from perception.neighbours import _kth_smallest, _smallest

    for p in _clouds(7, 8):
        p = np.ascontiguousarray(p)
        ref = np.ascontiguousarray(p[:256])
        for query in (p, np.ascontiguousarray(p[:13] * 2 + 0.1)):
            for k in (1, 2, 3, 5):
                assert np.array_equal(_kth_smallest(query, ref, k), _smallest(query, ref, k)[1][:, k - 1])


@pytest.mark.parametrize("call, message", [
    (lambda: farthest_point_sample(np.zeros((10, 2)), 3), "shape"),
    (lambda: farthest_point_sample(np.zeros((10, 3)), 11), "cannot sample 11 of 10"),
    (lambda: knn(np.zeros((2, 3)), np.zeros((5, 3)), 6), "cannot take 6 nearest of 5"),
    (lambda: kth_nearest_distance(np.zeros((2, 3)), np.zeros((5, 3)), 0), "cannot take 0 nearest"),
])
def test_bad_input_is_one_line(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def _surface(rng, n):
    """Points on a cylinder's side with millimetre noise, as a depth view of a can gives."""
    theta, h = rng.uniform(0, 2 * np.pi, n), rng.uniform(-0.05, 0.05, n)
    return (np.c_[0.04 * np.cos(theta), 0.04 * np.sin(theta), h] + rng.normal(scale=1e-3, size=(n, 3))).astype(np.float32)


def test_grid_search_returns_the_brute_force_result_index_for_index():
    from perception.neighbours import _grid_smallest, _smallest

    rng = np.random.default_rng(5)
    clouds = [_surface(rng, 1024), _surface(rng, 2048), *_clouds(6, 6),
              np.tile(np.float32([[0.1, 0.2, 0.3]]), (300, 1)),  # one point repeated: a grid of one cell
              np.c_[rng.uniform(0, 0.1, 400), np.zeros(400), np.zeros(400)].astype(np.float32)]  # flat along two axes
    for p in clouds:
        p = np.ascontiguousarray(p, dtype=np.float32)
        assert len(p) >= 256  # the sizes the grid is used for start at GRID_MIN_REFERENCES
        outside = (p[:20] * 3 + 0.5).astype(np.float32)  # queries beyond the grid's box
        for query, k in ((p[::8], 16), (p, 2), (outside, 5)):
            query = np.ascontiguousarray(query)
            expected, got = _smallest(query, p, k), _grid_smallest(query, p, k)
            assert np.array_equal(expected[0], got[0]) and np.array_equal(expected[1], got[1])


def test_two_level_grouping_is_the_four_calls_it_replaces():
    from perception.neighbours import two_level_grouping

    rng = np.random.default_rng(9)
    for p in (_surface(rng, 1024), _surface(rng, 2048), *_clouds(10, 4)):  # grid and brute-force kNN
        idx1 = farthest_point_sample(p, 128)
        c1 = p[idx1]
        idx2 = farthest_point_sample(c1, 32)
        expected = (idx1, knn(c1, p, 16), idx2, knn(c1[idx2], c1, 16))
        got = two_level_grouping(p.astype(np.float64), 128, 16, 32, 16)  # converted like the wrappers
        assert all(a.dtype == np.int64 and np.array_equal(a, b) for a, b in zip(got, expected))


@pytest.mark.parametrize("sizes", [(700, 16, 32, 16), (128, 16, 200, 16), (128, 700, 32, 16), (128, 16, 32, 200)])
def test_two_level_grouping_rejects_impossible_sizes_in_one_line(sizes):
    from perception.neighbours import two_level_grouping

    with pytest.raises(ValueError, match="cannot group 600 points"):
        two_level_grouping(next(_clouds(11)), *sizes)
