"""How far a BOP export's visible depth lies from its posed models (mm), read back without sim.bop.

    python scripts/bop_reprojection.py OUT [--split train]

Each visible pixel (mask_visib, depth > 0) is lifted with the image's cam_K and depth_scale, moved
into the model frame by the gt pose and measured against the model's surface (trimesh). Prints
the pixel count, median, 99th percentile and maximum distance, and the visib_fract range.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import trimesh
from PIL import Image


def distances(out: Path, split: str) -> tuple[np.ndarray, list[float]]:
    found, visib_fracts = [], []
    meshes: dict[int, trimesh.Trimesh] = {}
    for scene in sorted(p for p in (out / split).iterdir() if p.name.isdigit()):
        cams = json.loads((scene / "scene_camera.json").read_text())
        gts = json.loads((scene / "scene_gt.json").read_text())
        infos = json.loads((scene / "scene_gt_info.json").read_text())
        for im, entries in gts.items():
            K = np.asarray(cams[im]["cam_K"]).reshape(3, 3)
            depth = np.asarray(Image.open(scene / "depth" / f"{int(im):06d}.png")).astype(np.float64)
            depth *= cams[im]["depth_scale"]
            for k, gt in enumerate(entries):
                visib_fracts.append(infos[im][k]["visib_fract"])
                mask = np.asarray(Image.open(scene / "mask_visib" / f"{int(im):06d}_{k:06d}.png")) > 0
                rows, cols = np.nonzero(mask & (depth > 0))
                if len(rows) == 0:
                    continue
                z = depth[rows, cols]
                points = np.stack([(cols - K[0, 2]) * z / K[0, 0], (rows - K[1, 2]) * z / K[1, 1], z], axis=-1)
                R, t = np.asarray(gt["cam_R_m2c"]).reshape(3, 3), np.asarray(gt["cam_t_m2c"])
                obj_id = int(gt["obj_id"])
                if obj_id not in meshes:
                    meshes[obj_id] = trimesh.load(out / "models" / f"obj_{obj_id:06d}.ply", process=False)
                found.append(trimesh.proximity.closest_point(meshes[obj_id], (points - t) @ R)[1])
    return np.concatenate(found), visib_fracts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("--split", default="train")
    args = parser.parse_args()
    d, vf = distances(args.out, args.split)
    print(f"{len(d)} visible pixels of {len(vf)} gt entries: distance to the posed model median {np.median(d):.3f} mm, "
          f"p99 {np.percentile(d, 99):.3f} mm, max {d.max():.3f} mm; visib_fract {min(vf):.2f} to {max(vf):.2f}")


if __name__ == "__main__":
    main()
