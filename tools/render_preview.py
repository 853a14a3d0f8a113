"""A still image of an episode recording, drawn with matplotlib from the data read back from the .rrd.

For places without a display (no viewer screenshot): the 3D world at one control step (table,
robot links, object mesh, observed points by part, ground-truth and estimated boxes, candidate and
chosen grasps, planned TCP path), the first depth image and segmentation, and the gripper width and
object height over simulated time with the phase ends marked.

    python -m tools.render_preview FILE.rrd --out docs/episode.png [--step N]
"""
from __future__ import annotations

import argparse
import sys
import textwrap
from pathlib import Path

import numpy as np

from recording import colors, paths
from recording.readback import RecordingSummary, read_component, read_recording
from sim.geometry import quat_to_matrix, transform_points

# rerun's ChannelDatatype codes for the image buffers we log.
_DTYPES = {6: np.uint8, 7: np.int8, 8: np.uint16, 9: np.int16, 10: np.uint32, 11: np.int32, 34: np.float32,
           35: np.float64}
_NS = 1e-9
# Phases drawn as vertical lines in the time plot; per-segment actuation lines would be clutter.
_MARKED_PHASES = ("pregrasp", "approach", "close", "lift", "hold")


class _Reader:
    """Component values with the control step of the row they were logged at."""

    def __init__(self, rrd: Path):
        self.rrd = rrd
        self.summary: RecordingSummary = read_recording(rrd)

    def has(self, entity: str) -> bool:
        return entity in self.summary

    def series(self, entity: str, component: str, timeline: str = paths.CONTROL_STEP) -> tuple[list[int], list]:
        # read_component and the summary both order rows by row id, so the two lists line up.
        rows = [r for r in self.summary[entity].rows if component in r.instances]
        return [r.times.get(timeline, 0) for r in rows], read_component(self.rrd, entity, component)

    def at(self, entity: str, component: str, step: int):
        """The value logged last at or before `step` (the first one when all come later)."""
        steps, values = self.series(entity, component)
        i = int(np.searchsorted(np.asarray(steps), step, side="right")) - 1
        return values[max(i, 0)]

    def static(self, entity: str, component: str):
        return read_component(self.rrd, entity, component, static=True)[0]


def _pose(reader: _Reader, entity: str, step: int) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = np.asarray(reader.at(entity, "Transform3D:translation", step)).reshape(3)
    T[:3, :3] = np.asarray(reader.at(entity, "Transform3D:mat3x3", step)).reshape(3, 3).T  # column-major
    return T


def _image(reader: _Reader, entity: str, kind: str, index: int = 0) -> np.ndarray:
    _, buffers = reader.series(entity, f"{kind}:buffer")
    _, formats = reader.series(entity, f"{kind}:format")
    fmt = formats[index][0]
    data = np.asarray(buffers[index][0], dtype=np.uint8).view(_DTYPES[int(fmt["channel_datatype"])])
    return data.reshape(int(fmt["height"]), int(fmt["width"]))


def _box_edges(center: np.ndarray, half: np.ndarray, quat: np.ndarray) -> list[np.ndarray]:
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = quat_to_matrix(np.asarray(quat, dtype=np.float64)), center
    corners = transform_points(T, signs * half)
    return [corners[[a, b]] for a in range(8) for b in range(a + 1, 8) if np.sum(signs[a] != signs[b]) == 1]


def _phase_ends(reader: _Reader) -> list[tuple[int, str]]:
    if not reader.has(paths.EPISODE_PHASE):
        return []
    steps, texts = reader.series(paths.EPISODE_PHASE, "TextLog:text")
    return [(s, str(t[0]).split(":")[0]) for s, t in zip(steps, texts)]


def _default_step(reader: _Reader) -> int:
    """The end of the grasp (fingers closed on the object), else the last logged pose."""
    for step, name in _phase_ends(reader):
        if name == "close":
            return step
    links = [e for e in reader.summary.entities if e.startswith(paths.ROBOT + "/")]
    return max(reader.summary[links[0]].times(paths.CONTROL_STEP)) if links else 0


def render(rrd: str | Path, out: str | Path, step: int | None = None, dpi: int = 90) -> Path:
    """Draw recording `rrd` to the PNG `out`; returns `out`.

    Args:
        step: control step the robot and object are drawn at; default the end of the "close" phase.
        dpi: resolution (the figure is 16 x 7.5 inches).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    reader = _Reader(Path(rrd))
    step = _default_step(reader) if step is None else int(step)

    fig = plt.figure(figsize=(16, 7.5))
    grid = fig.add_gridspec(2, 3, width_ratios=[1.25, 1.05, 0.8], height_ratios=[1.2, 1], wspace=0.08, hspace=0.22)
    world = fig.add_subplot(grid[:, 0], projection="3d")
    close = fig.add_subplot(grid[0, 1], projection="3d")
    scene = _World(reader, step)
    scene.draw(world, clip=False)
    scene.frame(world, scene.extent_all, elev=22, azim=-60)
    world.legend(loc="upper left", fontsize=8, framealpha=0.8)
    outcome = ""
    if reader.has(paths.EPISODE_OUTCOME):
        outcome = str(reader.series(paths.EPISODE_OUTCOME, "TextLog:text")[1][-1][0])
    outcome = "\n".join(textwrap.wrap(outcome, 80)[:2])
    world.set_title(f"world at control step {step} ({step * scene.dt:.2f} s)\n{outcome}", fontsize=10)
    scene.draw(close, clip=True)
    scene.frame(close, scene.extent_object, elev=35, azim=-35)
    close.set_title("close-up: points by part, boxes (green truth, orange estimate), grasps", fontsize=9)

    _draw_images(fig, reader, grid[:, 2])
    _draw_timeline(fig.add_subplot(grid[1, 1]), reader)

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return out


def _rgb(color) -> np.ndarray:
    return np.asarray(color, dtype=np.float64) / 255.0


class _World:
    """The 3D content at one control step, drawable into several axes."""

    def __init__(self, reader: _Reader, step: int):
        self.reader = reader
        self.step = step
        r = reader
        self.dt = 1.0 / 240.0
        links = [e for e in r.summary.entities if e.startswith(paths.ROBOT + "/")]
        if links:
            steps = r.summary[links[0]].times(paths.CONTROL_STEP)
            ns = r.summary[links[0]].times(paths.SIM_TIME)
            if len(steps) > 1 and steps[-1] > 0:
                self.dt = ns[-1] * _NS / steps[-1]
        self.points = self.point_ids = None
        if r.has(paths.POINTS):
            self.points = np.asarray(r.series(paths.POINTS, "Points3D:positions")[1][0])
            self.point_ids = np.asarray(r.series(paths.POINTS, "Points3D:class_ids")[1][0]).astype(int)
        self.boxes = {}
        for entity in (paths.GT_BOXES, paths.EST_BOXES):
            if r.has(entity):
                centers = np.asarray(r.series(entity, "Boxes3D:centers")[1][0])
                halves = np.asarray(r.series(entity, "Boxes3D:half_sizes")[1][0])
                quats = np.asarray(r.series(entity, "Boxes3D:quaternions")[1][0])
                self.boxes[entity] = [e for c, h, q in zip(centers, halves, quats) for e in _box_edges(c, h, q)]
        self.meshes = []
        for entity in sorted(e for e in r.summary.entities if e.startswith(paths.OBJECT_PARTS + "/")):
            try:
                verts = np.asarray(r.static(entity, "Mesh3D:vertex_positions"), dtype=np.float64)
                faces = np.asarray(r.static(entity, "Mesh3D:triangle_indices")).astype(int)
                vc = np.asarray(r.static(entity, "Mesh3D:vertex_colors")).astype(np.uint32)
            except KeyError:
                continue
            shade = np.stack([(vc >> 24) & 255, (vc >> 16) & 255, (vc >> 8) & 255], -1).mean(0) / 255.0
            self.meshes.append((transform_points(_pose(r, entity, step), verts)[faces], shade))
        chain = sorted((e for e in links if e.rsplit("/", 1)[-1].startswith("panda_link")), key=lambda e: int(e[-1]))
        chain += [e for e in links if e.endswith("panda_hand")]
        self.chain = np.stack([_pose(r, e, step)[:3, 3] for e in chain]) if chain else np.zeros((0, 3))
        self.fingers = [_pose(r, e, step)[:3, 3] for e in links if "finger" in e]
        # The first strips of each (a failed plan leaves only clears at the chosen grasp and path).
        self.strips = {e: ([np.asarray(s) for s in r.series(e, "LineStrips3D:strips")[1][0]]
                           if r.has(e) and "LineStrips3D:strips" in r.summary[e].components else [])
                       for e in (paths.GRASP_CANDIDATES, paths.GRASP_CHOSEN, paths.GRASP_REJECTED, paths.PLAN_PATH)}
        # Joint axes of the first frame as segments from the origin along the logged arrow.
        self.joints = {}
        for entity in (paths.GT_JOINTS, paths.EST_JOINTS):
            if r.has(entity):
                o = np.asarray(r.series(entity, "Arrows3D:origins")[1][0]).reshape(-1, 3)
                v = np.asarray(r.series(entity, "Arrows3D:vectors")[1][0]).reshape(-1, 3)
                self.joints[entity] = [np.stack([a, a + b]) for a, b in zip(o, v)]
        self.table = None
        if r.has(paths.TABLE):
            c = np.asarray(r.static(paths.TABLE, "Boxes3D:centers")).reshape(3)
            h = np.asarray(r.static(paths.TABLE, "Boxes3D:half_sizes")).reshape(3)
            self.table = (c, h)
        obj = [m.reshape(-1, 3) for m, _ in self.meshes]
        if self.points is not None:
            obj.append(self.points)
        obj += [np.concatenate(e) for e in self.boxes.values() if e]
        obj += self.strips[paths.GRASP_CHOSEN] + [j for js in self.joints.values() for j in js]
        self.extent_object = np.concatenate(obj) if obj else np.zeros((1, 3))
        self.extent_all = np.concatenate([self.extent_object, self.chain] + self.strips[paths.PLAN_PATH])

    def draw(self, ax, clip: bool) -> None:
        from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

        kw = {"axlim_clip": clip}
        if self.points is not None:
            sub = slice(None, None, max(1, len(self.points) // (6000 if clip else 3000)))
            ax.scatter(*self.points[sub].T, s=1.5 if clip else 0.6, depthshade=False,
                       c=[_rgb(colors.part_color(k - 1)) for k in self.point_ids[sub]], **kw)
        if not clip:  # in the close-up the mesh would hide the points (matplotlib sorts whole artists)
            for faces, shade in self.meshes:
                ax.add_collection3d(Poly3DCollection(faces, facecolor=shade, edgecolor="none", alpha=0.3, **kw))
        for entity, color, label in ((paths.GT_JOINTS, colors.GT_JOINT, "ground-truth joint axis"),
                                     (paths.EST_JOINTS, colors.EST_JOINT, "estimated joint axis")):
            if self.joints.get(entity):
                ax.add_collection3d(Line3DCollection(self.joints[entity], colors=[_rgb(color)], linewidths=2.5,
                                                     label=label, **kw))
                tips = np.stack([seg[1] for seg in self.joints[entity]])
                ax.scatter(*tips.T, marker="^", s=25, color=_rgb(color), depthshade=False, **kw)
        for entity, color, label, width in ((paths.GT_BOXES, colors.GT, "ground-truth box", 2.5),
                                            (paths.EST_BOXES, colors.EST, "estimated box", 1.2)):
            if self.boxes.get(entity):
                ax.add_collection3d(Line3DCollection(self.boxes[entity], colors=[_rgb(color)], linewidths=width,
                                                     label=label, **kw))
        if self.strips[paths.GRASP_CANDIDATES]:
            ax.add_collection3d(Line3DCollection(self.strips[paths.GRASP_CANDIDATES], colors=[(0.55, 0.55, 0.55)],
                                                 linewidths=0.7, label="candidate grasps", **kw))
        if self.strips[paths.GRASP_REJECTED]:
            ax.add_collection3d(Line3DCollection(self.strips[paths.GRASP_REJECTED], colors=[_rgb(colors.GRASP_REJECTED)],
                                                 linewidths=1.2, label="rejected grasps", **kw))
        if self.strips[paths.GRASP_CHOSEN]:
            ax.add_collection3d(Line3DCollection(self.strips[paths.GRASP_CHOSEN], colors=[_rgb(colors.GRASP_CHOSEN)],
                                                 linewidths=3, label="chosen grasp", **kw))
        if self.strips[paths.PLAN_PATH]:
            ax.plot(*self.strips[paths.PLAN_PATH][0].T, "--", color="tab:blue", lw=1.8, marker=".",
                    label="planned TCP path", **kw)
        if len(self.chain):
            ax.plot(*self.chain.T, "-o", color="0.25", lw=5, ms=6, label="Panda links", **kw)
            for f in self.fingers:
                ax.plot(*np.stack([self.chain[-1], f]).T, "-", color="0.25", lw=3, **kw)

    def frame(self, ax, points: np.ndarray, elev: float, azim: float) -> None:
        lo, hi = points.min(axis=0), points.max(axis=0)
        center, half = (lo + hi) / 2, max((hi - lo).max() / 2 * 1.1, 0.02)
        z0 = max(center[2] - half, -0.01)
        if self.table is not None:  # the visible part of the table top
            c, h = self.table
            x0, x1 = max(c[0] - h[0], center[0] - half), min(c[0] + h[0], center[0] + half)
            y0, y1 = max(c[1] - h[1], center[1] - half), min(c[1] + h[1], center[1] + half)
            top = c[2] + h[2]
            from mpl_toolkits.mplot3d.art3d import Poly3DCollection

            ax.add_collection3d(Poly3DCollection([[(x0, y0, top), (x1, y0, top), (x1, y1, top), (x0, y1, top)]],
                                                 facecolor=(0.59, 0.47, 0.35, 0.2), edgecolor=(0.45, 0.35, 0.25)))
        ax.set_xlim(center[0] - half, center[0] + half)
        ax.set_ylim(center[1] - half, center[1] + half)
        ax.set_zlim(z0, z0 + 2 * half)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=elev, azim=azim)
        ax.set_xlabel("x (m)", fontsize=8)
        ax.set_ylabel("y (m)", fontsize=8)
        ax.set_zlabel("z (m)", fontsize=8)
        ax.tick_params(labelsize=7)


def _draw_images(fig, reader: _Reader, cell) -> None:
    """Depth and segmentation of the first observation, one above the other."""
    sub = cell.subgridspec(2, 1, hspace=0.15)
    if reader.has(paths.CAMERA_DEPTH):
        depth = _image(reader, paths.CAMERA_DEPTH, "DepthImage").astype(np.float64)
        meter = float(np.asarray(reader.series(paths.CAMERA_DEPTH, "DepthImage:meter")[1][0]).reshape(-1)[0])
        depth = np.where(depth > 0, depth / meter, np.nan)
        a = fig.add_subplot(sub[0])
        im = a.imshow(depth, cmap="turbo")
        fig.colorbar(im, ax=a, fraction=0.035, pad=0.02).set_label("depth (m)", fontsize=8)
        a.set_title("depth, first observation", fontsize=9)
        a.axis("off")
    if reader.has(paths.CAMERA_SEGMENTATION):
        seg = _image(reader, paths.CAMERA_SEGMENTATION, "SegmentationImage").astype(int)
        palette = np.vstack([np.zeros(3)] + [_rgb(c) for c in colors.PART_PALETTE])
        a = fig.add_subplot(sub[1])
        a.imshow(palette[np.where(seg > 0, (seg - 1) % len(colors.PART_PALETTE) + 1, 0)])
        a.set_title("part segmentation", fontsize=9)
        a.axis("off")


def _draw_timeline(a, reader: _Reader) -> None:
    """Gripper width and object height over simulated time, the phase ends marked."""
    for entity, label, color in ((paths.EPISODE_GRIPPER_WIDTH, "gripper width (cm)", "tab:orange"),
                                 (paths.EPISODE_OBJECT_HEIGHT, "object bottom above table (cm)", "tab:green")):
        if reader.has(entity):
            t, v = reader.series(entity, "Scalars:scalars", paths.SIM_TIME)
            a.plot(np.asarray(t) * _NS, np.concatenate(v), label=label, color=color)
    if reader.has(paths.EPISODE_JOINT_STATE):  # open tasks: how far each joint has moved
        twin = a.twinx()
        t, v = reader.series(paths.EPISODE_JOINT_STATE, "Scalars:scalars", paths.SIM_TIME)
        states = np.stack(v)
        for j in range(states.shape[1]):
            twin.plot(np.asarray(t) * _NS, states[:, j], lw=1, ls="--", color=f"C{j + 4}", label=f"joint {j}")
        twin.set_ylabel("joint state (rad or m)", fontsize=8)
        twin.tick_params(labelsize=7)
        twin.legend(fontsize=7, loc="center right")
    if reader.has(paths.EPISODE_PHASE):
        t, texts = reader.series(paths.EPISODE_PHASE, "TextLog:text", paths.SIM_TIME)
        top = a.get_ylim()[1]
        for ti, text in zip(t, texts):
            name = str(text[0]).split(":")[0]
            if name in _MARKED_PHASES:
                a.axvline(ti * _NS, color="0.6", lw=0.8)
                a.text(ti * _NS, top, name, rotation=90, fontsize=7, va="top", ha="right", color="0.35")
    a.set_xlabel("simulated time (s)", fontsize=8)
    a.set_title("episode state (phase ends marked)", fontsize=9)
    a.tick_params(labelsize=7)
    a.legend(fontsize=7, loc="center left")
    a.grid(alpha=0.3)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.render_preview", description=__doc__.splitlines()[0])
    parser.add_argument("rrd", type=Path, help="an episode recording (flow6d episode --record FILE.rrd)")
    parser.add_argument("--out", type=Path, required=True, help="PNG to write")
    parser.add_argument("--step", type=int, default=None, help="control step to draw (default: the grasp)")
    parser.add_argument("--dpi", type=int, default=90)
    args = parser.parse_args(argv)
    try:
        path = render(args.rrd, args.out, args.step, args.dpi)
    except (FileNotFoundError, ValueError, KeyError) as exc:
        print(f"render_preview: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
