"""README tables from the shipped checkpoints and their evaluation JSONs (no hand copying).

    python -m tools.pose_report [--names can can-regression mug ...] [--runs runs] [--tag .h1]
    python -m tools.pose_report --compare .h1 .h3 .h5      # 5deg2cm and mean errors side by side
    python -m tools.pose_report --tails --tag .test2k      # 99th-percentile and max errors
    python -m tools.pose_report --hard runs/hard           # hard world (scripts/evaluate_hard.sh)

For each name, reads `assets/checkpoints/NAME.pt` (training steps and time from its stats) and
`RUNS/NAME{TAG}.eval.json` (written by `scripts/train_shipped.sh` or `scripts/evaluate_shipped.sh`,
i.e. `flow6d evaluate` on a test set), and prints one markdown table for the rigid checkpoints and one for the
articulated ones (per-part rotation / normalized translation errors, per-joint state errors).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from assets import CHECKPOINT_DIR

RIGID_HEAD = ("| checkpoint | estimator | H | train steps (batch 128) | train minutes | rot median (deg) | trans mean (cm) "
              "| 5deg2cm | 5deg5cm | 10deg2cm | 10deg5cm | size err (cm) | latency batch 1 (ms) |")
ARTIC_HEAD = ("| checkpoint | estimator | H | train steps | train minutes | per-part rot mean (deg) "
              "| per-part trans mean (normalized) | joint state error | latency batch 1 (ms) |")


def train_stats(name: str) -> dict[str, Any]:
    import torch

    ckpt = torch.load(CHECKPOINT_DIR / f"{name}.pt", map_location="cpu", weights_only=True)
    return dict(ckpt.get("train_stats", {}))


def _fmt(x: float | None, digits: int = 1) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def _budget(stats: dict[str, Any]) -> str:
    """"steps | minutes" cells; a fine-tuned checkpoint shows its source's share first ("686 + 563")."""
    steps, minutes = stats.get("steps"), (stats.get("elapsed_s") or 0) / 60
    if stats.get("init_steps") is None:
        return f"{steps} | {minutes:.0f}"
    return f"{stats['init_steps']} + {steps} | {(stats.get('init_elapsed_s') or 0) / 60:.0f} + {minutes:.0f}"


def rows(names: list[str], runs: Path, latency: Path | None = None, tag: str = "") -> tuple[list[str], list[str]]:
    """(rigid rows, articulated rows) for the names that have both a checkpoint and an eval JSON.

    H is the number of pooled hypotheses the evaluation used (reports older than that option: 1).
    Latency comes from `latency/NAME.eval.json` where that exists (`scripts/measure_latency.sh`,
    run on an idle machine), else from the accuracy evaluation's own report."""
    rigid, artic = [], []
    for name in names:
        path = runs / f"{name}{tag}.eval.json"
        if not (CHECKPOINT_DIR / f"{name}.pt").is_file() or not path.is_file():
            continue
        rep, stats = json.loads(path.read_text()), train_stats(name)
        lat_path = latency / f"{name}.eval.json" if latency is not None else None
        lat_rep = json.loads(lat_path.read_text()) if lat_path is not None and lat_path.is_file() else rep
        m, lat = rep["metrics"], lat_rep.get("latency_ms", {}).get("total")
        head = f"| {name}.pt | {rep['estimator']} | {rep.get('hypotheses') or 1} | {_budget(stats)} |"
        if len(rep.get("parts", [])) > 1:
            parts_rot = ", ".join(_fmt(p["rot_err_deg_mean"]) for p in rep["parts"])
            parts_tr = ", ".join(_fmt(p["trans_err_norm_mean"], 3) for p in rep["parts"])
            joints = ", ".join(f"{_fmt(j['state_err_mean'], 3)} {j['state_unit']}" for j in rep["joints"])
            artic.append(f"{head} {parts_rot} | {parts_tr} | {joints} | {_fmt(lat)} |")
        else:
            accs = " | ".join(_fmt(m[k]) for k in ("acc_5deg2cm", "acc_5deg5cm", "acc_10deg2cm", "acc_10deg5cm"))
            rigid.append(f"{head} {_fmt(m['rot_err_deg_median'])} | {_fmt(m['trans_err_cm_mean'], 2)} | {accs} "
                         f"| {_fmt(m['size_err_cm_mean'], 2)} | {_fmt(lat)} |")
    return rigid, artic


def rigid_means(names: list[str], runs: Path, tag: str = "") -> dict[str, dict[str, float]]:
    """Per estimator, the mean over rigid categories of 10deg5cm and 5deg2cm (percent), and the count."""
    acc: dict[str, list[tuple[float, float]]] = {}
    for name in names:
        path = runs / f"{name}{tag}.eval.json"
        if not (CHECKPOINT_DIR / f"{name}.pt").is_file() or not path.is_file():
            continue
        rep = json.loads(path.read_text())
        if len(rep.get("parts", [])) <= 1:
            acc.setdefault(rep["estimator"], []).append((rep["metrics"]["acc_10deg5cm"], rep["metrics"]["acc_5deg2cm"]))
    return {est: {"acc_10deg5cm": sum(a for a, _ in v) / len(v), "acc_5deg2cm": sum(b for _, b in v) / len(v),
                  "categories": len(v)} for est, v in acc.items()}


def compare_rows(names: list[str], runs: Path, tags: list[str]) -> list[str]:
    """One row per checkpoint: 5deg2cm, mean rotation / translation error under each tag's evaluation.

    For the pooled-hypotheses table: tags such as .h1 .h3 .h5 (`scripts/evaluate_shipped.sh -H`);
    rigid categories only, and only names with a report for every tag.
    """
    out = []
    for name in names:
        paths = [runs / f"{name}{tag}.eval.json" for tag in tags]
        if not all(p.is_file() for p in paths):
            continue
        reps = [json.loads(p.read_text()) for p in paths]
        if len(reps[0].get("parts", [])) > 1:
            continue
        cols = [" / ".join(_fmt(r["metrics"][k], d) for r in reps)
                for k, d in (("acc_5deg2cm", 1), ("rot_err_deg_mean", 2), ("trans_err_cm_mean", 2))]
        out.append(f"| {name}.pt | {reps[0]['estimator']} | " + " | ".join(cols) + " |")
    return out


def tail_rows(names: list[str], runs: Path, tag: str = "") -> list[str]:
    """One row per rigid checkpoint: samples, 5deg2cm, and the error tails (99th percentile, max).

    Shows how far the worst estimates sit from the 5 deg / 2 cm thresholds, i.e. whether a test set
    can still rank two estimators at that accuracy or both are at its ceiling with room to spare.
    """
    out = []
    for name in names:
        path = runs / f"{name}{tag}.eval.json"
        if not path.is_file():
            continue
        rep = json.loads(path.read_text())
        m = rep["metrics"]
        if len(rep.get("parts", [])) > 1 or "rot_err_deg_max" not in m:
            continue
        tails = " | ".join(f"{_fmt(m[a], d)} / {_fmt(m[b], d)}" for a, b, d in (
            ("rot_err_deg_p99", "rot_err_deg_max", 2), ("trans_err_cm_p99", "trans_err_cm_max", 2)))
        out.append(f"| {name}.pt | {rep['estimator']} | {rep.get('hypotheses') or 1} | {rep['num_samples']} "
                   f"| {_fmt(m['acc_5deg2cm'])} | {tails} |")
    return out


HARD_HEAD = ("| category | estimator | hard n | hard 5deg2cm | hard 10deg5cm | toppled n | toppled 5deg2cm "
             "| toppled 10deg5cm | 5deg2cm by visib >=0.9 / 0.6-0.9 / 0.3-0.6 | edge 5deg2cm / 10deg5cm "
             "| stray 5deg2cm / 10deg5cm | single 5deg2cm |")
PARTS_HEAD = ("| category | estimator | test set | root 5deg2cm / 10deg5cm | rot err mean per part (deg) "
              "| joint state err mean |")


def hard_rows(runs: Path) -> tuple[list[str], dict[str, dict[str, list[float]]]]:
    """One row per (category, estimator) from `scripts/evaluate_hard.sh`'s JSONs in `runs`, and per
    estimator the lists of each column's values over the rigid categories (for the means)."""
    out, columns = [], {}
    for path in sorted(runs.glob("*.hard.eval.json")):
        name = path.name[: -len(".hard.eval.json")]
        rep = json.loads(path.read_text())
        est, m = rep["estimator"], rep["metrics"]
        top = rep.get("by_rest_pose", {}).get("toppled", {})
        vis = rep.get("by_visibility", {})
        cells = {"hard 5deg2cm": m["acc_5deg2cm"], "hard 10deg5cm": m["acc_10deg5cm"],
                 "toppled 5deg2cm": top.get("acc_5deg2cm"), "toppled 10deg5cm": top.get("acc_10deg5cm")}
        pert = {}
        single = runs / f"{name}.single.eval.json"
        sm = json.loads(single.read_text())["metrics"] if single.is_file() else None
        if sm is not None:
            cells["single 5deg2cm"] = sm["acc_5deg2cm"]
        for kind in ("edge", "stray"):
            p = runs / f"{name}.{kind}.eval.json"
            pm = json.loads(p.read_text())["metrics"] if p.is_file() and not name.endswith("-stage1") else None
            pert[kind] = "-" if pm is None else f"{_fmt(pm['acc_5deg2cm'])} / {_fmt(pm['acc_10deg5cm'])}"
            if pm is not None:
                cells[f"{kind} 5deg2cm"], cells[f"{kind} 10deg5cm"] = pm["acc_5deg2cm"], pm["acc_10deg5cm"]
        if len(rep.get("parts", [])) <= 1:
            for k, v in cells.items():
                if v is not None:
                    columns.setdefault(est, {}).setdefault(k, []).append(v)
        buckets = " / ".join(_fmt(vis.get(b, {}).get("acc_5deg2cm")) for b in (">=0.9", "0.6-0.9", "0.3-0.6"))
        out.append(f"| {rep['category']} | {est} | {rep['num_samples']} | {_fmt(m['acc_5deg2cm'])} "
                   f"| {_fmt(m['acc_10deg5cm'])} | {top.get('num_samples', 0)} | {_fmt(top.get('acc_5deg2cm'))} "
                   f"| {_fmt(top.get('acc_10deg5cm'))} | {buckets} | {pert['edge']} | {pert['stray']} "
                   f"| {_fmt(None if sm is None else sm['acc_5deg2cm'])} |")
    return out, columns


def part_rows(runs: Path) -> list[str]:
    """Per articulated checkpoint and test set (hard, edge, stray, single): the root part's accuracy,
    every part's mean rotation error and every joint's mean state error."""
    out = []
    for path in sorted(runs.glob("*.hard.eval.json")):
        name = path.name[: -len(".hard.eval.json")]
        for kind in ("hard", "single", "edge", "stray"):
            p = runs / f"{name}.{kind}.eval.json"
            if not p.is_file():
                continue
            rep = json.loads(p.read_text())
            if len(rep.get("parts", [])) <= 1:
                break
            m = rep["metrics"]
            parts = ", ".join(f"{q['name']} {q['rot_err_deg_mean']:.1f}" for q in rep["parts"])
            joints = ", ".join(f"{j['name']} {j['state_err_mean']:.3f} {j['state_unit']}" for j in rep.get("joints", []))
            out.append(f"| {rep['category']} | {rep['estimator']} | {kind} | {_fmt(m['acc_5deg2cm'])} / "
                       f"{_fmt(m['acc_10deg5cm'])} | {parts} | {joints or '-'} |")
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--names", nargs="+", default=None, help="checkpoint stems (default: every shipped checkpoint)")
    ap.add_argument("--runs", type=Path, default=Path("runs"), help="folder of NAME.eval.json files")
    ap.add_argument("--latency", type=Path, default=None, help="folder of latency-only NAME.eval.json files (scripts/measure_latency.sh)")
    ap.add_argument("--tag", default="", help="read NAME{TAG}.eval.json, e.g. .h1 (see scripts/evaluate_shipped.sh)")
    ap.add_argument("--compare", nargs="+", default=None, metavar="TAG",
                    help="instead: one rigid table comparing these tags side by side, e.g. .h1 .h3 .h5")
    ap.add_argument("--hard", type=Path, default=None, metavar="DIR",
                    help="instead: the hard-world tables of scripts/evaluate_hard.sh's JSONs in DIR")
    ap.add_argument("--tails", action="store_true",
                    help="instead: the rigid error tails (99th percentile, max) of the --tag reports")
    args = ap.parse_args(argv)
    names = args.names or sorted(p.stem for p in CHECKPOINT_DIR.glob("*.pt"))
    if args.hard is not None:
        body, columns = hard_rows(args.hard)
        print("\n".join([HARD_HEAD, "|" + "---|" * (HARD_HEAD.count("|") - 1), *body]), end="\n\n")
        parts = part_rows(args.hard)
        if parts:
            print("\n".join([PARTS_HEAD, "|" + "---|" * (PARTS_HEAD.count("|") - 1), *parts]), end="\n\n")
        for est, cols in columns.items():
            means = ", ".join(f"{k} {sum(v) / len(v):.1f} % (n={len(v)})" for k, v in cols.items())
            print(f"{est}: rigid means: {means}")
        return
    if args.tails:
        head = ("| checkpoint | estimator | H | test samples | 5deg2cm | rot err p99 / max (deg) "
                "| trans err p99 / max (cm) |")
        print("\n".join([head, "|---|---|---|---|---|---|---|", *tail_rows(names, args.runs, args.tag)]))
        return
    if args.compare:
        label = " / ".join(t.lstrip(".") or "default" for t in args.compare)
        head = f"| checkpoint | estimator | 5deg2cm ({label}) | rot mean, deg ({label}) | trans mean, cm ({label}) |"
        print("\n".join([head, "|---|---|---|---|---|", *compare_rows(names, args.runs, args.compare)]))
        return
    rigid, artic = rows(names, args.runs, args.latency, args.tag)
    sep = lambda head: "|" + "---|" * (head.count("|") - 1)  # noqa: E731
    for head, body in ((RIGID_HEAD, rigid), (ARTIC_HEAD, artic)):
        if body:
            print("\n".join([head, sep(head), *body]), end="\n\n")
    for est, m in rigid_means(names, args.runs, args.tag).items():
        print(f"{est}: mean over {m['categories']} rigid categories: 10deg5cm {m['acc_10deg5cm']:.1f} %, "
              f"5deg2cm {m['acc_5deg2cm']:.1f} %")


if __name__ == "__main__":
    main()
