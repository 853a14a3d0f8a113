"""The means over rounds of `scripts/sampler_steps_speed.sh`'s runs, one column group per step pair.

    python scripts/sampler_steps_speed_table.py runs/steps-speed 3

Per checkpoint and step pair: batch-1 DFM, CFM and total wall ms, and objects/s at B = 32 (wall).
"""
from __future__ import annotations

import re
import statistics
import sys
from pathlib import Path

from estimator_ab_table import parse  # scripts/ is the script's own folder, first on sys.path


def main(folder: Path, H: int) -> None:
    runs: dict[str, list] = {}
    for path in sorted(folder.glob(f"*-H{H}-r*.txt")):
        m = re.fullmatch(rf"(\d+)_(\d+)-H{H}-r\d+\.txt", path.name)
        if m:
            runs.setdefault(f"{m.group(1)},{m.group(2)}", []).append(parse(path))
    if not runs:
        sys.exit(f"{folder} holds no scripts/sampler_steps_speed.sh output for H = {H}.")
    pairs = sorted(runs, key=lambda p: tuple(-int(v) for v in p.split(",")))
    print(f"H = {H}: batch 1 DFM / CFM / total ms, objects/s at B = 32; mean of "
          + ", ".join(f"{len(runs[p])} rounds at {p}" for p in pairs))
    print(f"{'checkpoint':20s}" + "".join(f"{p:>30s}" for p in pairs))
    for ckpt in runs[pairs[0]][0][0]:
        cells = []
        for p in pairs:
            rows = [r for r in runs[p] if ckpt in r[0] and ckpt in r[1]]
            if not rows:
                cells.append(f"{'-':>30s}")
                continue
            dfm, cfm, total = (statistics.mean(r[0][ckpt][k] for r in rows) for k in ("dfm", "cfm", "total"))
            b32 = statistics.mean(r[1][ckpt][4] for r in rows)
            cells.append(f"{dfm:5.1f} / {cfm:5.1f} / {total:5.1f} {b32:6.0f}".rjust(30))
        print(f"{ckpt:20s}" + "".join(cells))


if __name__ == "__main__":
    main(Path(sys.argv[1]), int(sys.argv[2]))
