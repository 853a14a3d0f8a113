"""How much pose error a category's grasp rule tolerates: the benchmark's scenes with a noisy oracle.

    PYTHONPATH=. python scripts/grasp_tolerance.py --category scissors --episodes 50 --rot 0 1.5 --trans 0 0.003

Runs episode `i` of `flow6d benchmark --seed SEED` (the same scenes) with `OracleEstimator`,
whose every estimate is the truth moved by one rigid error of the whole object: a rotation of
N(0, ROT) deg about a random axis and a translation of N(0, TRANS) m per axis. The error is drawn
from an rng seeded by (the level, the episode seed), so a level's run is reproducible and every
level sees the same scenes. Prints, per level, successes and the failures' reasons and seeds.
"""
from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path

import torch

from grasping.benchmark import episode_seed
from grasping.episode import EPISODE_THREADS, run_episode
from grasping.estimators import OracleEstimator
from sim.seeding import make_rng


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--category", required=True)
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--seed", type=int, default=0, help="the benchmark seed whose scenes to run (default: 0)")
    p.add_argument("--rot", type=float, nargs="+", default=[0.0, 1.5], help="rotation noise std levels (deg)")
    p.add_argument("--trans", type=float, nargs="+", default=[0.0, 0.003],
                   help="translation noise std levels (m), paired with --rot (one value: used for every level)")
    p.add_argument("--json", type=Path, help="write every episode's outcome here")
    args = p.parse_args()
    if len(args.trans) not in (1, len(args.rot)):
        p.error(f"--trans takes one value or one per --rot level ({len(args.rot)}). Got {len(args.trans)}.")
    trans = args.trans if len(args.trans) == len(args.rot) else args.trans * len(args.rot)
    torch.set_num_threads(EPISODE_THREADS)
    rows = []
    for rot, tr in zip(args.rot, trans):
        outcomes = []
        for i in range(args.episodes):
            seed = episode_seed(args.seed, args.category, i)
            est = OracleEstimator(rot, tr, make_rng("grasp_tolerance", f"{rot:g}", f"{tr:g}", seed))
            result = run_episode(args.category, seed, est)
            outcomes.append({"index": i, "rot": rot, "trans": tr, **result.to_dict()})
        fails = [o for o in outcomes if not o["success"]]
        reasons = Counter(o["reason"] for o in fails)
        print(f"rot {rot:g} deg, trans {tr * 1000:g} mm: {len(outcomes) - len(fails)}/{len(outcomes)}"
              f"  {dict(reasons)}  failed: {[(o['index'], o['seed']) for o in fails]}", flush=True)
        rows += outcomes
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
