"""Boxes lying on a side, by construction style: is the quarter-turn miss the plain cuboid's ambiguity?

    python scripts/box_side_styles.py [--checkpoint assets/checkpoints/box.pt] [--data data/box-hard-test]

Scores the hard test split's boxes whose rest pose is `side` (visib_fract >= 0.3, evaluation seed 0)
per style (plain, rounded, chamfered, lidded: `sim.categories.rigid.box`), and prints the share of
toppled samples in the training data the checkpoint names.
"""
from __future__ import annotations

import argparse

import numpy as np
import torch

from perception.estimator import Flow6DEstimator
from perception.evaluate import VisibleSubset, evaluate
from sim.dataset import load
from sim.seeding import make_rng

STYLES = ("plain", "rounded", "chamfered", "lidded")


def box_style(instance_id: int) -> str:
    """The style `sim.categories.rigid.box` builds for `instance_id` (its first draw)."""
    return STYLES[int(make_rng("box", int(instance_id)).integers(len(STYLES)))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", default="assets/checkpoints/box.pt")
    ap.add_argument("--data", default="data/box-hard-test")
    ap.add_argument("--train", nargs="*", default=["data/box-train", "data/box-hard-train"])
    args = ap.parse_args()
    torch.set_num_threads(1)
    data = VisibleSubset(load(args.data), 0.3)
    side = [data[i] for i in range(len(data)) if str(data[i]["rest_pose"]) == "side"]
    res = evaluate(Flow6DEstimator.from_checkpoint(args.checkpoint), side, kind="flow6d", latency_samples=1, seed=0)
    styles = np.array([box_style(s["instance_id"]) for s in side])
    for style in STYLES:
        m = styles == style
        ok = (res.rot_err_deg[m] < 10) & (res.trans_err_cm[m] < 5)
        print(f"{style:9s} n={m.sum():3d}  10deg5cm {100 * ok.mean():5.1f} %  rot err median {np.median(res.rot_err_deg[m]):5.1f} deg")
    poses = [str(s.get("rest_pose", "upright")) for d in args.train for s in load(d)]
    toppled = sum(p != "upright" for p in poses)
    print(f"training samples: {len(poses)}, toppled {toppled} ({100 * toppled / len(poses):.1f} %)")


if __name__ == "__main__":
    main()
