"""Camera model: depth against an analytic plane, back-projection, noise model."""
import numpy as np
import pybullet
import pytest
from pybullet_utils import bullet_client

from sim.camera import Camera, CameraConfig, Intrinsics, backproject, buffer_to_depth, sample_viewpoint
from sim.geometry import invert_transform, look_at, transform_points
from sim.noise import DepthNoiseConfig, apply_depth_noise, depth_edges


@pytest.fixture(scope="module")
def plane_client():
    client = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
    half = [5.0, 5.0, 0.05]
    col = client.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
    vis = client.createVisualShape(pybullet.GEOM_BOX, halfExtents=half)
    client.createMultiBody(0.0, col, vis, basePosition=[0, 0, -0.05])  # top face is z = 0
    yield client
    client.disconnect()


def analytic_plane_depth(T_world_cam, K, shape):
    """z-depth of the plane z = 0 seen by the camera, per pixel."""
    h, w = shape
    v, u = np.mgrid[0:h, 0:w]
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, dtype=float)], -1)
    R, t = T_world_cam[:3, :3], T_world_cam[:3, 3]
    # world point = t + R @ (z * ray); its world z is 0  =>  z = -t_z / (R @ ray)_z
    return -t[2] / (rays @ R[2])


@pytest.mark.parametrize("eye", [(0.0, 0.0, 0.8), (0.6, 0.2, 0.5), (-0.3, 0.5, 0.4)])
def test_depth_matches_analytic_plane(plane_client, eye):
    camera = Camera(CameraConfig(intrinsics=Intrinsics(width=160, height=120, fx=150, fy=150, cx=79.5, cy=59.5)))
    T_world_cam = look_at(np.array(eye), np.array([0.05, -0.02, 0.0]), up=np.array([0.0, 1.0, 0.3]))
    result = camera.render(plane_client, T_world_cam)
    expected = analytic_plane_depth(T_world_cam, camera.intrinsics.K, result.depth.shape)
    valid = (expected > 0) & (expected < camera.config.far * 0.9)
    assert valid.mean() > 0.5
    err = np.abs(result.depth[valid] - expected[valid])
    assert np.median(err) < 5e-4 and np.percentile(err, 99) < 5e-3  # half a pixel off gives ~3 mm


def test_backprojected_plane_points_lie_on_plane(plane_client):
    camera = Camera(CameraConfig(intrinsics=Intrinsics(width=160, height=120, fx=150, fy=150, cx=79.5, cy=59.5)))
    T_world_cam = look_at(np.array([0.5, 0.3, 0.6]), np.zeros(3))
    result = camera.render(plane_client, T_world_cam)
    points, pixels = backproject(result.depth, camera.intrinsics.K)
    world = transform_points(T_world_cam, points)
    assert len(points) > 1000 and pixels.shape == (len(points), 2)
    assert np.percentile(np.abs(world[:, 2]), 99) < 5e-3


def test_buffer_to_depth_endpoints():
    near, far = 0.1, 3.0
    d = buffer_to_depth(np.array([0.0, 1.0]), near, far)
    assert d[0] == pytest.approx(near) and d[1] == 0.0  # far plane means "no return"


def test_backproject_inverts_projection():
    K = Intrinsics().K
    rng = np.random.default_rng(0)
    depth = np.zeros((480, 640), np.float32)
    rows, cols = rng.integers(0, 480, 50), rng.integers(0, 640, 50)
    depth[rows, cols] = rng.uniform(0.3, 2.0, 50)
    points, pixels = backproject(depth, K)
    uvw = points @ K.T
    np.testing.assert_allclose(uvw[:, :2] / uvw[:, 2:], pixels[:, ::-1], atol=1e-9)


def test_viewpoints_respect_ranges():
    config = CameraConfig()
    rng = np.random.default_rng(1)
    target = np.array([0.1, 0.0, 0.05])
    for _ in range(50):
        T = sample_viewpoint(config, target, rng)
        offset = T[:3, 3] - target
        dist = np.linalg.norm(offset)
        assert config.min_distance - 0.06 < dist < config.max_distance + 0.06
        # the target stays near the optical axis
        p = transform_points(invert_transform(T), target[None])[0]
        assert p[2] > 0 and np.hypot(p[0], p[1]) / p[2] < 0.15
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)


def test_noise_off_is_identity_and_on_is_seeded():
    depth = np.full((48, 64), 0.8, np.float32)
    depth[10:20, 10:30] = 0.5
    depth[:, :5] = 0.0
    assert apply_depth_noise(depth, DepthNoiseConfig(enabled=False), np.random.default_rng(0)) is depth
    a = apply_depth_noise(depth, DepthNoiseConfig(), np.random.default_rng(3))
    b = apply_depth_noise(depth, DepthNoiseConfig(), np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)
    assert np.all(a[:, :5] == 0)  # invalid stays invalid
    valid = a > 0
    rel = np.abs(a[valid] - depth[valid]) / depth[valid]
    assert 0 < np.median(rel) < 0.02


def test_edge_dropout_hits_edges_only():
    depth = np.full((40, 40), 1.0, np.float32)
    depth[10:30, 10:30] = 0.6
    edges = depth_edges(depth, 0.02)
    assert edges[10, 15] and edges[9, 15] and not edges[20, 20] and not edges[2, 2]
    cfg = DepthNoiseConfig(correlated_scale=0, axial_coeff=0, edge_dropout=1.0, pixel_dropout=0.0)
    noisy = apply_depth_noise(depth, cfg, np.random.default_rng(0))
    assert np.all(noisy[edges] == 0) and np.all(noisy[~edges] == depth[~edges])
