"""Benchmark: dataset generation throughput against the bare renderer on the same scenes.

    python -m sim.bench_generate --category mug --num 128 --seed 0

Runs `generate` once to warm the instance cache, times a second full generation (one process),
then replays exactly the same scenes (same instances loaded in the same order, same object poses,
joint states and camera poses) calling only the renderer, and reports both rates and their ratio.
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path


from sim import dataset
from sim.camera import Camera
from sim.categories import build_instance
from sim.generate import GenerationConfig, generate
from sim.world import World


def replay_bare(config: GenerationConfig, data_dir: Path, cache_dir: Path) -> float:
    """Seconds to load the same instances and render the same views with nothing else."""
    ds = dataset.load(data_dir)
    instance_ids = ds.column("instance_id")
    T_world_cam = ds.column("T_world_cam")
    T_cam_obj = ds.column("T_cam_obj")
    states = ds.column("joint_state")
    world = World(config.world)
    camera = Camera(config.camera)
    try:
        start = time.perf_counter()
        current = None
        for i in range(len(ds)):
            # Generation loads an instance once per group of views; so does the replay.
            if current is None or i % config.views_per_instance == 0 or instance_ids[i] != current:
                world.load_object(build_instance(config.category, int(instance_ids[i]), cache_dir))
                current = instance_ids[i]
            world.set_joint_states(states[i])
            world.set_object_pose(T_world_cam[i] @ T_cam_obj[i])
            camera.render(world.client, T_world_cam[i])
        return time.perf_counter() - start
    finally:
        world.close()


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--category", default="mug")
    parser.add_argument("--num", type=int, default=128)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None, help="also write the result here")
    args = parser.parse_args(argv)
    config = GenerationConfig(category=args.category, num=args.num, seed=args.seed)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cache = tmp / "objects"
        generate(config, tmp / "warmup", cache_dir=cache)
        start = time.perf_counter()
        generate(config, tmp / "timed", cache_dir=cache)
        gen_s = time.perf_counter() - start
        bare_s = replay_bare(config, tmp / "timed", cache)
    result = {
        "category": args.category,
        "num": args.num,
        "seed": args.seed,
        "generate_samples_per_s": round(args.num / gen_s, 2),
        "bare_render_samples_per_s": round(args.num / bare_s, 2),
        "ratio": round(bare_s / gen_s, 3),
    }
    print(json.dumps(result, indent=2))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    main()
