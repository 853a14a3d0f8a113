"""The means over rounds of `scripts/estimator_ab.sh`'s runs, old beside new, per checkpoint.

    python scripts/estimator_ab_table.py runs/estimator-ab

Columns per side: batch-1 preprocessing, DFM, pooling and total wall ms, objects/s at B = 32 (wall, and
in brackets per CPU second) and the B = 32 FLOP ratio (the bench's last column: achieved FLOP rate
over the matmul rate measured just before each call), for H = 3 and H = 1.
"""
from __future__ import annotations

import re
import statistics
import sys
from pathlib import Path

LATENCY = ("preprocess", "encoder", "dfm", "cfm", "joints", "pool", "total", "cpu")
THROUGHPUT = re.compile(r"(\S+)\s+(\d+) \(\s*(\d+)\)\s+(\d+) \(\s*(\d+)\)\s+(\d+) \(\s*(\d+)\)")
RATIO = re.compile(r"([\d.]+)%")


def parse(path: Path) -> tuple[dict[str, dict[str, float]], dict[str, tuple[float, ...]]]:
    """One benchmark output -> (batch-1 stages per checkpoint, objects/s per checkpoint:
    B=1, its per-CPU-second rate, B=8, ..., B=32, ..., then the B=32 FLOP ratio in %)."""
    latency, throughput = {}, {}
    for line in path.read_text().splitlines():
        fields = line.split()
        if len(fields) == 10 and (fields[-1] == "synthetic" or fields[-1].startswith("/")):
            latency[fields[0]] = dict(zip(LATENCY, map(float, fields[1:9])))
        m = THROUGHPUT.match(line)
        if m:
            ratio = RATIO.findall(line)
            throughput[m.group(1)] = tuple(int(m.group(i)) for i in range(2, 8)) + (float(ratio[-1]) if ratio else float("nan"),)
    return latency, throughput


def main(folder: Path) -> None:
    if not (folder / "sides.txt").is_file():
        sys.exit(f"{folder} holds no scripts/estimator_ab.sh output (no sides.txt).")
    print((folder / "sides.txt").read_text().strip())
    for H in (3, 1):
        runs = {side: [parse(p) for p in sorted(folder.glob(f"{side}-H{H}-r*.txt"))] for side in ("old", "new")}
        if not runs["old"] or not runs["new"]:
            continue
        print(f"\nH = {H}: batch 1 preprocess / dfm / pool / total ms, objects/s at B = 32 (per CPU s), B = 32 FLOP ratio;"
              f" mean of {len(runs['new'])} rounds")
        print(f"{'checkpoint':20s} {'old':>50s} {'new':>50s}")
        for ckpt in runs["old"][0][0]:
            cells = []
            for side in ("old", "new"):
                rows = runs[side]
                pre = statistics.mean(r[0][ckpt]["preprocess"] for r in rows)
                dfm = statistics.mean(r[0][ckpt]["dfm"] for r in rows)
                pool = statistics.mean(r[0][ckpt]["pool"] for r in rows)
                total = statistics.mean(r[0][ckpt]["total"] for r in rows)
                b32 = statistics.mean(r[1][ckpt][4] for r in rows)
                b32_cpu = statistics.mean(r[1][ckpt][5] for r in rows)
                ratio = statistics.mean(r[1][ckpt][6] for r in rows)
                cells.append(f"{pre:5.1f} / {dfm:5.2f} / {pool:4.2f} / {total:5.1f}  {b32:5.0f} ({b32_cpu:4.0f}) {ratio:5.1f}%")
            print(f"{ckpt:20s} {cells[0]:>50s} {cells[1]:>50s}")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
