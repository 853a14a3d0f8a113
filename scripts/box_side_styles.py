"""Boxes lying on a side, by construction style and by shape: is the quarter-turn miss an ambiguity?

    python scripts/box_side_styles.py [--checkpoint assets/checkpoints/box.pt] [--data data/box-hard-test]

Scores the hard test split's boxes whose rest pose is `side` (visib_fract >= 0.3, evaluation seed 0)
per style (plain, rounded, chamfered, lidded: `sim.categories.rigid.box`), then split by whether
the lying box's shape (its vertical extent and footprint) is also that of some upright box the
generator makes, and prints the share of toppled samples in the training data the checkpoint names.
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


def could_stand(extents: np.ndarray, up_axis: int) -> bool:
    """Whether a box of `extents` (3,) resting with object axis `up_axis` vertical has the height
    and footprint of an upright box of `sim.categories.rigid.box` (narrow side 3-7 cm, length at
    least 2 cm more and 5 to 22 cm, height 4 to 22 cm)."""
    height = float(extents[up_axis])
    narrow, long = sorted(float(e) for k, e in enumerate(extents) if k != up_axis)
    return 0.04 <= height <= 0.22 and 0.03 <= narrow <= 0.07 and max(0.05, narrow + 0.02) <= long <= 0.22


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
    ok = (res.rot_err_deg < 10) & (res.trans_err_cm < 5)
    stands = np.array([could_stand(np.asarray(s["part_extents"])[0], int(np.argmax(np.abs(
        (np.asarray(s["T_world_cam"]) @ np.asarray(s["T_cam_part"])[0])[2, :3])))) for s in side])
    for label, m in (("shaped like an upright box", stands), ("no upright box has its shape", ~stands)):
        print(f"{label:28s} n={m.sum():3d}  10deg5cm {100 * ok[m].mean():5.1f} %")
    poses = [str(s.get("rest_pose", "upright")) for d in args.train for s in load(d)]
    toppled = sum(p != "upright" for p in poses)
    print(f"training samples: {len(poses)}, toppled {toppled} ({100 * toppled / len(poses):.1f} %)")


if __name__ == "__main__":
    main()
