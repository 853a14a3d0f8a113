"""A RealSense-D435-like depth camera on PyBullet's tiny renderer, and back-projection.

The camera frame is OpenCV (x right, y down, z forward). Pixel (u, v) = (column, row) has its
centre at integer coordinates: u = fx * X / Z + cx. Depth is metric z-depth (not ray length);
0 marks an invalid pixel.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.bullet import pybullet
from sim.geometry import invert_transform, look_at

# pybullet packs (body, link) into one int32 per pixel: body + ((link + 1) << 24).
_BODY_BITS = (1 << 24) - 1


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics. Defaults: D435 colour stream at 640x480 (about 69 x 54 deg FOV)."""

    width: int = 640
    height: int = 480
    fx: float = 615.0
    fy: float = 615.0
    cx: float = 319.5
    cy: float = 239.5

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0 or self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"intrinsics need positive size and focal lengths. Got {self}.")

    @property
    def K(self) -> np.ndarray:
        """(3, 3) camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class RenderResult:
    """One rendered frame.

    Attributes:
        depth: (H, W) float32 metric z-depth, 0 where nothing was hit within `far`.
        seg_body: (H, W) int32 PyBullet body id per pixel, -1 for background.
        seg_link: (H, W) int32 link index per pixel (-1 = base link), -1 for background.
        T_world_cam: (4, 4) camera pose used for the render.
        rgb: (H, W, 3) uint8 colour image, when the render was asked for it (`rgb=True`).
    """

    depth: np.ndarray
    seg_body: np.ndarray
    seg_link: np.ndarray
    T_world_cam: np.ndarray
    rgb: np.ndarray | None = None


def projection_matrix(intr: Intrinsics, near: float, far: float) -> np.ndarray:
    """OpenGL projection (4, 4) that makes the tiny renderer reproduce `intr` exactly.

    The pixel offsets are the tiny renderer's own rasterization convention (it samples column u
    at NDC x = 2u/W - 1 and row v at NDC y = 1 - 2(v + 1)/H), found against an analytic plane in
    tests/sim/test_camera.py; with them, pixel (u, v) satisfies u = fx X/Z + cx, v = fy Y/Z + cy.
    """
    w, h = intr.width, intr.height
    return np.array(
        [
            [2 * intr.fx / w, 0.0, 1 - 2 * intr.cx / w, 0.0],
            [0.0, 2 * intr.fy / h, 2 * (intr.cy + 1) / h - 1, 0.0],
            [0.0, 0.0, -(far + near) / (far - near), -2 * far * near / (far - near)],
            [0.0, 0.0, -1.0, 0.0],
        ]
    )


def gl_view_matrix(T_world_cam: np.ndarray) -> np.ndarray:
    """GL view matrix (4, 4) for an OpenCV camera pose: GL looks down -z with y up."""
    T_world_gl = np.asarray(T_world_cam, dtype=np.float64) @ np.diag([1.0, -1.0, -1.0, 1.0])
    return invert_transform(T_world_gl)


def buffer_to_depth(buffer: np.ndarray, near: float, far: float) -> np.ndarray:
    """Non-linear GL depth buffer in [0, 1] -> metric z-depth; the far plane (1.0) becomes 0."""
    buffer = np.asarray(buffer, dtype=np.float32)
    depth = np.float32(far * near) / (np.float32(far) - np.float32(far - near) * buffer)
    return np.where(buffer >= np.float32(1.0 - 1e-7), np.float32(0.0), depth)


@dataclass(frozen=True)
class CameraConfig:
    """Camera model and the random-viewpoint ranges used for data generation.

    Viewpoints look at the object's centre (plus jitter) from a distance in
    [d, d + max_distance - min_distance] metres with d = max(min_distance, fit_scale * r), r the
    radius of the object's bounding sphere (so large objects such as cabinets stay in view), an
    elevation above the table plane in [min_elevation_deg, max_elevation_deg], an azimuth in
    [min_azimuth_deg, max_azimuth_deg] (world frame, about z), and a roll about the optical axis up to `max_roll_deg`.
    """

    intrinsics: Intrinsics = Intrinsics()
    near: float = 0.1
    far: float = 3.0
    min_distance: float = 0.45
    max_distance: float = 0.9
    min_elevation_deg: float = 20.0
    max_elevation_deg: float = 65.0
    min_azimuth_deg: float = -180.0
    max_azimuth_deg: float = 180.0
    target_jitter: float = 0.03
    max_roll_deg: float = 5.0
    # 2.2 r keeps a sphere of radius r inside the 54 deg vertical field of view of the D435.
    fit_scale: float = 2.2

    def __post_init__(self) -> None:
        if not 0 < self.near < self.far:
            raise ValueError(f"need 0 < near < far. Got near={self.near}, far={self.far}.")
        if not 0 < self.min_distance <= self.max_distance:
            raise ValueError(f"need 0 < min_distance <= max_distance. Got {self.min_distance}, {self.max_distance}.")
        if not 0 <= self.min_elevation_deg <= self.max_elevation_deg < 90:
            raise ValueError(
                f"need 0 <= min_elevation_deg <= max_elevation_deg < 90. "
                f"Got {self.min_elevation_deg}, {self.max_elevation_deg}."
            )


def sample_viewpoint(
    config: CameraConfig, target: np.ndarray, rng: np.random.Generator, object_radius: float = 0.0
) -> np.ndarray:
    """Random T_world_cam looking at `target` (3,) as `CameraConfig` describes."""
    near = max(config.min_distance, config.fit_scale * object_radius)
    distance = rng.uniform(near, near + config.max_distance - config.min_distance)
    elevation = np.radians(rng.uniform(config.min_elevation_deg, config.max_elevation_deg))
    azimuth = np.radians(rng.uniform(config.min_azimuth_deg, config.max_azimuth_deg))
    aim = np.asarray(target, dtype=np.float64) + rng.uniform(-1, 1, 3) * config.target_jitter
    eye = aim + distance * np.array(
        [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)]
    )
    T_world_cam = look_at(eye, aim)
    roll = np.radians(rng.uniform(-config.max_roll_deg, config.max_roll_deg))
    c, s = np.cos(roll), np.sin(roll)
    R_roll = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    T_world_cam[:3, :3] = T_world_cam[:3, :3] @ R_roll
    return T_world_cam


class Camera:
    """Renders depth and per-link segmentation through a given BulletClient."""

    def __init__(self, config: CameraConfig = CameraConfig()):
        self.config = config
        self.intrinsics = config.intrinsics
        # Column-major flattening, as PyBullet expects.
        self._proj = projection_matrix(config.intrinsics, config.near, config.far).T.reshape(-1).tolist()

    def render(self, client, T_world_cam: np.ndarray, window: tuple[slice, slice] | None = None,
               rgb: bool = False) -> RenderResult:
        """Render (H, W) depth and segmentation from `T_world_cam` (4, 4) with the tiny renderer.

        `window` (row and column slices) renders only that part of the frame: the tiny renderer's
        cost grows with the pixels it fills, and a sample needs only its object's surroundings.
        The window is rendered through the sub-window's own intrinsics, so its pixels are the
        full frame's; outside it the result is empty (depth 0, ids -1, black). `rgb` keeps the
        colour image the renderer makes anyway (the BOP export writes it).
        """
        intr = self.intrinsics
        if window is None:
            return self._render(client, T_world_cam, intr, self._proj, rgb)
        rows, cols = window
        sub = Intrinsics(width=cols.stop - cols.start, height=rows.stop - rows.start, fx=intr.fx, fy=intr.fy,
                         cx=intr.cx - cols.start, cy=intr.cy - rows.start)
        proj = projection_matrix(sub, self.config.near, self.config.far).T.reshape(-1).tolist()
        part = self._render(client, T_world_cam, sub, proj, rgb)
        depth = np.zeros((intr.height, intr.width), dtype=np.float32)
        seg_body = np.full((intr.height, intr.width), -1, dtype=np.int32)
        seg_link = seg_body.copy()
        depth[window], seg_body[window], seg_link[window] = part.depth, part.seg_body, part.seg_link
        colour = None
        if part.rgb is not None:
            colour = np.zeros((intr.height, intr.width, 3), dtype=np.uint8)
            colour[window] = part.rgb
        return RenderResult(depth, seg_body, seg_link, part.T_world_cam, colour)

    def _render(self, client, T_world_cam: np.ndarray, intr: Intrinsics, proj: list[float],
                rgb: bool = False) -> RenderResult:
        view = gl_view_matrix(T_world_cam).T.reshape(-1).tolist()
        _, _, rgba, buffer, seg = client.getCameraImage(
            intr.width,
            intr.height,
            viewMatrix=view,
            projectionMatrix=proj,
            renderer=pybullet.ER_TINY_RENDERER,
            flags=pybullet.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX,
        )
        buffer = np.asarray(buffer, dtype=np.float32).reshape(intr.height, intr.width)
        seg = np.asarray(seg, dtype=np.int32).reshape(intr.height, intr.width)
        background = seg < 0
        seg_body = np.where(background, -1, seg & _BODY_BITS).astype(np.int32)
        seg_link = np.where(background, -1, (seg >> 24) - 1).astype(np.int32)
        depth = buffer_to_depth(buffer, self.config.near, self.config.far)
        colour = np.asarray(rgba, dtype=np.uint8).reshape(intr.height, intr.width, 4)[..., :3].copy() if rgb else None
        return RenderResult(depth, seg_body, seg_link, np.asarray(T_world_cam, dtype=np.float64), colour)

    def window_around(self, T_world_cam: np.ndarray, lo: np.ndarray, hi: np.ndarray, margin: int
                      ) -> tuple[slice, slice] | None:
        """Pixel window covering the world box [lo, hi] (3,) seen from `T_world_cam`, grown by
        `margin` pixels and clipped to the frame; None when the box is not wholly in front of
        the camera (then only a full frame is safe) or entirely out of the frame."""
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        T_cam_world = invert_transform(np.asarray(T_world_cam, dtype=np.float64))
        cam = corners @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
        if np.any(cam[:, 2] <= self.config.near):
            return None
        K = self.intrinsics.K
        u = K[0, 0] * cam[:, 0] / cam[:, 2] + K[0, 2]
        v = K[1, 1] * cam[:, 1] / cam[:, 2] + K[1, 2]
        w, h = self.intrinsics.width, self.intrinsics.height
        c0, c1 = max(int(np.floor(u.min())) - margin, 0), min(int(np.ceil(u.max())) + margin + 1, w)
        r0, r1 = max(int(np.floor(v.min())) - margin, 0), min(int(np.ceil(v.max())) + margin + 1, h)
        if c0 >= c1 or r0 >= r1:
            return None
        return slice(r0, r1), slice(c0, c1)


def backproject(depth: np.ndarray, K: np.ndarray, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Lift valid depth pixels to camera-frame points.

    Args:
        depth: (H, W) metric z-depth; pixels <= 0 are invalid.
        K: (3, 3) camera matrix.
        mask: optional (H, W) bool; only these pixels are lifted.

    Returns:
        points: (M, 3) float64 camera-frame points.
        pixels: (M, 2) int64 (row, column) of each point.
    """
    depth = np.asarray(depth)
    valid = depth > 0
    if mask is not None:
        valid &= mask
    rows, cols = np.nonzero(valid)
    z = depth[rows, cols].astype(np.float64)
    x = (cols - K[0, 2]) * z / K[0, 0]
    y = (rows - K[1, 2]) * z / K[1, 1]
    return np.stack([x, y, z], axis=-1), np.stack([rows, cols], axis=-1)
