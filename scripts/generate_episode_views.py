"""Training data seen as the open-task episodes see their object: the cabinet facing the robot,
the camera above the robot's left shoulder (`grasping.scene.SceneConfig`'s azimuth, elevation and
yaw jitter, widened by `--widen-deg`), at the episodes' distance.

The samples go through the same sampler, observation pipeline and sharded writer as
`flow6d generate --scene single` (resumable, deterministic in the seed); only the ranges of the
object's yaw and of the viewpoint change. Half the samples start near closed, as in
`scripts/generate_training_data.sh`.

    PYTHONPATH=. python scripts/generate_episode_views.py --category dishwasher --num 2000 --seed 21 \
        --out data/dishwasher-episode-train --workers 2
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from grasping.scene import SceneConfig
from sim.camera import CameraConfig
from sim.categories import get_category
from sim.generate import generate
from sim.sampling import GenerationConfig
from sim.world import WorldConfig


def episode_view_config(category: str, num: int, seed: int, split: str, widen_deg: float,
                        distance: tuple[float, float], episode: SceneConfig) -> GenerationConfig:
    """The generation config whose object yaw and viewpoints cover those of `episode`'s open tasks."""
    yaw_jitter = episode.open_yaw_jitter + np.radians(widen_deg)
    az, el = episode.camera_azimuth_deg, episode.camera_elevation_deg
    spread = episode.camera_jitter_deg + widen_deg
    camera = CameraConfig(min_azimuth_deg=az - spread, max_azimuth_deg=az + spread,
                          min_elevation_deg=max(el - spread, 0.0), max_elevation_deg=min(el + spread, 89.0),
                          min_distance=distance[0], max_distance=distance[1], fit_scale=0.0)
    world = WorldConfig(yaw_range=(np.pi - yaw_jitter, np.pi + yaw_jitter))
    return GenerationConfig(category=category, split=split, num=num, seed=seed, camera=camera, world=world,
                            closed_fraction=0.5)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--category", required=True, help="an open-task category, e.g. dishwasher")
    parser.add_argument("--num", type=int, required=True)
    parser.add_argument("--seed", type=int, default=21)
    parser.add_argument("--split", choices=("train", "test"), default="train")
    parser.add_argument("--out", required=True)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--widen-deg", type=float, default=10.0,
                        help="added to the episodes' camera and yaw jitter (default: 10)")
    parser.add_argument("--distance", type=float, nargs=2, default=(0.85, 0.95), metavar=("MIN", "MAX"),
                        help="camera distance in metres (default: 0.85 0.95, around the episodes' 0.9 "
                             "for cabinets, whose size-scaled distance is clipped there)")
    parser.add_argument("--cache-dir", default="data/objects")
    args = parser.parse_args()
    try:
        spec = get_category(args.category)
    except ValueError as exc:
        sys.exit(f"error: {exc}")
    if spec.task != "open":
        sys.exit(f"error: --category must be an open-task category; {args.category} is picked.")
    if args.num < 1 or args.widen_deg < 0 or not 0 < args.distance[0] <= args.distance[1]:
        sys.exit("error: need --num >= 1, --widen-deg >= 0 and 0 < --distance MIN <= MAX.")
    config = episode_view_config(args.category, args.num, args.seed, args.split, args.widen_deg,
                                 tuple(args.distance), SceneConfig())
    start = time.perf_counter()
    try:
        manifest = generate(config, args.out, workers=args.workers, cache_dir=args.cache_dir)
    except ValueError as exc:
        sys.exit(f"error: {exc}")
    print(f"{manifest['num_samples']} samples in {args.out} "
          f"({time.perf_counter() - start:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
