"""Benchmark: dataset generation throughput against the bare renderer on the same scenes.

    python -m tools.generate_bench --category mug --num 128 --seed 0
    python -m tools.generate_bench --category mug --num 128 --seed 0 --scene hard   # no bare replay

Runs `generate` once to warm the instance cache, then, `--repeats` times in alternation, times a
full generation (one process) and a replay of exactly the same scenes (same instances loaded in
the same order, same object poses, joint states and camera poses) that calls only the renderer.
Both CPU time of this process and wall time are reported as the best (minimum) over the
repeats, the usual estimate of the undisturbed cost when other jobs share the machine;
`ratio` = bare time / generation time, from CPU time. Hard scenes (several objects, settling,
windowed renders and a second render for the visible fraction) report generation alone.
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np


from sim import dataset
from sim.camera import Camera
from sim.categories import build_instance
from sim.generate import GenerationConfig, generate, hard_config
from sim.world import World


def replay_bare(config: GenerationConfig, data_dir: Path, cache_dir: Path) -> tuple[float, float]:
    """(CPU, wall) seconds to load the same instances and render the same views, nothing else."""
    ds = dataset.load(data_dir)
    instance_ids = ds.column("instance_id")
    T_world_cam = ds.column("T_world_cam")
    T_cam_obj = ds.column("T_cam_obj")
    states = ds.column("joint_state")
    world = World(config.world)
    camera = Camera(config.camera)
    try:
        cpu, wall = time.process_time(), time.perf_counter()
        current = None
        for i in range(len(ds)):
            # Generation loads an instance once per group of views; so does the replay.
            if current is None or i % config.views_per_instance == 0 or instance_ids[i] != current:
                world.load_object(build_instance(config.category, int(instance_ids[i]), cache_dir))
                current = instance_ids[i]
            world.set_joint_states(states[i])
            world.set_object_pose(T_world_cam[i] @ T_cam_obj[i])
            camera.render(world.client, T_world_cam[i])
        return time.process_time() - cpu, time.perf_counter() - wall
    finally:
        world.close()


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--category", default="mug")
    parser.add_argument("--num", type=int, default=128)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--scene", choices=("single", "hard"), default="single")
    parser.add_argument("--json", type=Path, default=None, help="also write the result here")
    args = parser.parse_args(argv)
    make = hard_config if args.scene == "hard" else GenerationConfig
    config = make(category=args.category, num=args.num, seed=args.seed)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cache = tmp / "objects"
        generate(config, tmp / "warmup", cache_dir=cache)
        gen, bare = [], []
        for r in range(args.repeats):
            cpu, wall = time.process_time(), time.perf_counter()
            generate(config, tmp / f"timed-{r}", cache_dir=cache)
            gen.append((time.process_time() - cpu, time.perf_counter() - wall))
            if args.scene == "single":
                bare.append(replay_bare(config, tmp / f"timed-{r}", cache))
    gen_cpu, gen_wall = (float(np.min(x)) for x in zip(*gen))
    result = {
        "category": args.category,
        "scene": args.scene,
        "num": args.num,
        "seed": args.seed,
        "repeats": args.repeats,
        "generate_samples_per_cpu_s": round(args.num / gen_cpu, 2),
        "generate_samples_per_wall_s": round(args.num / gen_wall, 2),
    }
    if bare:
        bare_cpu, bare_wall = (float(np.min(x)) for x in zip(*bare))
        result.update({
            "bare_render_samples_per_cpu_s": round(args.num / bare_cpu, 2),
            "bare_render_samples_per_wall_s": round(args.num / bare_wall, 2),
            "ratio": round(bare_cpu / gen_cpu, 3),
            "ratio_wall": round(bare_wall / gen_wall, 3),
        })
    print(json.dumps(result, indent=2))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    main()
