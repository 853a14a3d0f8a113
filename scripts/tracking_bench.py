"""Tracking against cold starts over consecutive views of static objects.

    python scripts/tracking_bench.py --categories mug,can,box,laptop --objects 20 --views 8 --json runs/tracking.json

Each object is a sample of `data/<category>-test`. Its views are what a camera that moves a
little between phases sees of a static object: the recorded cloud moved into a camera turned by
up to `--turn-deg` about a random axis and shifted by `--shift-m` (Gaussian, per axis), with fresh
depth noise along every ray (`--depth-noise-m`) and a fresh resampling seed per view; the world
pose of the object stays the same. (Recorded clouds, not re-rendered ones: the visible surface
does not change between views, only the sensor's sampling of it.)

For every object both run over the same views: cold starts (`Flow6DEstimator.estimate`, the
checkpoint's pooling) and a `perception.tracking.ObjectTracker` (a cold start on the first view,
tracked after), in `--mode` anchor (the default; `--prior-dims`, `--tracked-hypotheses`,
`--dfm-steps`, `--cfm-steps`) or late (`--start-step` of `--flow-steps`), as `TrackingConfig`
has them. Reported per category: the mean rotation and translation errors and 5deg2cm over
all views, the jitter (mean change of the world-frame estimate from one view to the next:
rotation under the category's symmetry, translation), the median wall ms per view (tracked: the
views after the first), and the fraction of later views that were tracked (not refused).
`--batch B [B ...]` adds, per category and B, the wall ms per object of tracking B objects in one call
(`perception.tracking.track`: each object's second view from its first view's cold start)
against cold-starting the same B views in one call, median of `--repeats`.
`moved refused`: after its views, each object is moved by `--moved-m` (a random horizontal
direction) and viewed once more from the last camera; the fraction of those views where the
tracker refused its now stale prior and cold-started.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from perception.config import PRIOR_DIM_NAMES
from perception.estimator import Flow6DEstimator
from perception.geometry import rotation_error
from perception.tracking import ObjectTracker, TrackingConfig, every_nth, inside_fraction, refine, track
from sim.geometry import axis_angle_to_matrix, invert_transform, make_transform, transform_points
from sim.seeding import make_rng


# A refinement's stages after each cloud's preparation (the anchor mode's DFM and pooling included).
MODEL_STAGES = ("encoder", "dfm", "cfm", "joints", "pool")


def static_views(points: np.ndarray, T_world_cam: np.ndarray, k: int, rng: np.random.Generator, turn_deg: float,
                 shift_m: float, depth_noise_m: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """k (cloud (N, 3), T_world_cam (4, 4)) views of one static object from a camera moved a little."""
    p = np.asarray(points, dtype=np.float64)
    views = []
    for _ in range(k):
        dT = make_transform(axis_angle_to_matrix(rng.normal(size=3), np.radians(rng.uniform(0.0, turn_deg))),
                            rng.normal(size=3) * shift_m)
        q = transform_points(invert_transform(dT), p)
        q = q + q / np.linalg.norm(q, axis=1, keepdims=True) * rng.normal(size=(len(q), 1)) * depth_noise_m
        views.append((q, T_world_cam @ dT))
    return views


def _angle_deg(R_a: np.ndarray, R_b: np.ndarray, symmetry: int) -> np.ndarray:
    return np.degrees(rotation_error(torch.from_numpy(np.ascontiguousarray(R_a)), torch.from_numpy(np.ascontiguousarray(R_b)),
                                     symmetry).numpy())


def sequence_metrics(T_world_est: np.ndarray, T_world_gt: np.ndarray, symmetry: int) -> dict[str, float]:
    """(V, 4, 4) estimates of one static object -> errors against the truth and view-to-view jitter."""
    rot = _angle_deg(T_world_est[:, :3, :3], np.broadcast_to(T_world_gt[:3, :3], T_world_est[:, :3, :3].shape), symmetry)
    trans = np.linalg.norm(T_world_est[:, :3, 3] - T_world_gt[:3, 3], axis=1)
    return {"rot_err_deg": float(rot.mean()), "trans_err_cm": float(trans.mean() * 100),
            "acc_5deg2cm": float(np.mean((rot < 5) & (trans < 0.02)) * 100),
            "jitter_rot_deg": float(_angle_deg(T_world_est[1:, :3, :3], T_world_est[:-1, :3, :3], symmetry).mean()),
            "jitter_trans_cm": float(np.linalg.norm(np.diff(T_world_est[:, :3, 3], axis=0), axis=1).mean() * 100)}


def bench_category(est: Flow6DEstimator, data, objects: int, views: int, args: argparse.Namespace) -> dict:
    stride = max(1, len(data) // objects)
    cold_rows, track_rows, cold_ms, track_ms, tracked, moved = [], [], [], [], [], []
    refusals = dict.fromkeys(REFUSALS, 0)
    cold_inside, short_cm = [], []
    for n in range(objects):
        s = data[(n * stride) % len(data)]
        T_world_gt = np.asarray(s["T_world_cam"]) @ np.asarray(s["T_cam_part"])[0]
        seq = static_views(s["points"], s["T_world_cam"], views, make_rng("tracking-bench", est.category, args.seed, n),
                           args.turn_deg, args.shift_m, args.depth_noise_m)
        tracker = ObjectTracker(est, tracking_config(args))
        cold, trk = [], []
        for v, (q, Tw) in enumerate(seq):
            t0 = time.perf_counter()
            pose = est.estimate(q, T_world_cam=Tw, seed=v)
            cold_ms.append((time.perf_counter() - t0) * 1e3)
            # Would the part-box test accept the cold start itself? (Its root box's shortfall if not.)
            config = tracker.config
            cold_inside.append(inside_fraction(every_nth(q, config.test_points), pose, 0, config.box_margin_m, config.box_scale))
            if cold_inside[-1] < config.min_inside:
                short_cm.append(float(np.max(np.asarray(s["part_extents"])[0] - pose.extents[0, 0])) * 100)
            cold.append(Tw @ pose.T_cam_part[0, 0])
            t0 = time.perf_counter()
            result = tracker.update(q, Tw, seed=v)
            if v:
                track_ms.append((time.perf_counter() - t0) * 1e3)
                tracked.append(bool(result.tracked[0]))
                if not result.tracked[0]:
                    refusals[refusal_reason(result, tracker.config)] += 1
            trk.append(Tw @ result.estimate.T_cam_part[0, 0])
        a = make_rng("tracking-bench-moved", est.category, args.seed, n).uniform(-np.pi, np.pi)
        shift = args.moved_m * np.array([np.cos(a), np.sin(a), 0.0])  # world frame
        q, Tw = seq[-1]
        moved.append(not tracker.update(q + (invert_transform(Tw)[:3, :3] @ shift), Tw, seed=views).tracked[0])
        cold_rows.append(sequence_metrics(np.stack(cold), T_world_gt, est.symmetry))
        track_rows.append(sequence_metrics(np.stack(trk), T_world_gt, est.symmetry))

    def mean(rows: list[dict]) -> dict:
        return {k: round(float(np.mean([r[k] for r in rows])), 3) for k in rows[0]}

    return {"objects": objects, "views": views,
            "cold": {**mean(cold_rows), "ms_median": round(float(np.median(cold_ms)), 2),
                     "boxes_refused": int(np.sum(np.array(cold_inside) < tracker.config.min_inside)),
                     "boxes_min_inside": round(float(np.min(cold_inside)), 3),
                     "refused_root_shortfall_cm": round(float(np.mean(short_cm)), 2) if short_cm else None},
            "tracked": {**mean(track_rows), "ms_median": round(float(np.median(track_ms)), 2),
                        "tracked_fraction": round(float(np.mean(tracked)), 3), "refused_by": refusals,
                        "moved_refused": round(float(np.mean(moved)), 3)}}


# Why a static view was cold-started, by the first of `track`'s tests it failed (in this order).
REFUSALS = ("cloud median moved", "part boxes", "rotation", "translation")


def refusal_reason(result, config: TrackingConfig) -> str:
    """The test that refused a view's prior: no refinement ran (the tracker's cloud-median test),
    too few points in the refined parts' boxes, or the refinement turned or moved the prior too far."""
    if not np.isfinite(result.inside[0]):
        return REFUSALS[0]
    if result.inside[0] < config.min_inside:
        return REFUSALS[1]
    return REFUSALS[2] if result.correction_deg[0] > config.max_rotation_deg else REFUSALS[3]


def tracking_config(args: argparse.Namespace) -> TrackingConfig:
    return TrackingConfig(mode=args.mode, hypotheses=args.tracked_hypotheses,
                          prior_dims=args.prior_dims, dfm_steps=args.dfm_steps,
                          start_step=args.start_step, flow_steps=args.flow_steps, cfm_steps=args.cfm_steps, prior_weight=args.prior_weight,
                          box_scale=args.box_scale)


def checkpoint_and_test_set(checkpoints: Path, data: Path, category: str):
    """The category's shipped checkpoint as an estimator, and its single-object test set
    (`DATA/<category>-test`); a missing set exits with a one-line error."""
    from sim.dataset import load

    data_dir = data / f"{category}-test"
    if not data_dir.is_dir():
        raise SystemExit(f"error: no test set at {data_dir} (scripts/generate_training_data.sh makes it)")
    return Flow6DEstimator.from_checkpoint(checkpoints / f"{category}.pt"), load(data_dir)


def batched_timing(est: Flow6DEstimator, data, batch: int, repeats: int, args: argparse.Namespace) -> dict:
    """Wall ms per object: B objects' second views tracked in one `track` call, and cold-started in one
    `estimate` call."""
    stride = max(1, len(data) // batch)
    first, second = [], []
    for n in range(batch):
        s = data[(n * stride) % len(data)]
        seq = static_views(s["points"], s["T_world_cam"], 2, make_rng("tracking-bench", est.category, args.seed, n),
                           args.turn_deg, args.shift_m, args.depth_noise_m)
        first.append(seq[0])
        second.append(seq[1])
    Tw1 = np.stack([Tw for _, Tw in first])
    pose = est.estimate([q for q, _ in first], T_world_cam=Tw1, seed=0)
    prior = Tw1 @ pose.T_cam_part[:, 0]
    clouds, Tw2 = [q for q, _ in second], np.stack([Tw for _, Tw in second])
    config = tracking_config(args)

    def timed(fn) -> float:
        fn()
        walls = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            walls.append(time.perf_counter() - t0)
        return float(np.median(walls)) * 1e3 / batch

    result = track(est, clouds, Tw2, prior, config, seed=1)
    stages = refine(est, clouds, Tw2, invert_transform(Tw2) @ prior, config, seed=1).timings_ms
    return {"batch": batch, "tracked_ms_per_object": round(timed(lambda: track(est, clouds, Tw2, prior, config, seed=1)), 3),
            "cold_ms_per_object": round(timed(lambda: est.estimate(clouds, T_world_cam=Tw2, seed=1)), 3),
            "tracked_fraction": round(float(result.tracked.mean()), 3),
            # One refinement's own stage timings, per object: each cloud's preparation, then the model.
            "refine_preprocess_ms_per_object": round(stages["preprocess"] / batch, 3),
            "refine_model_ms_per_object": round(sum(stages.get(k, 0.0) for k in MODEL_STAGES) / batch, 3)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--categories", default="mug,can,box,laptop")
    ap.add_argument("--checkpoints", type=Path, default=Path("assets/checkpoints"))
    ap.add_argument("--data", type=Path, default=Path("data"), help="folder holding <category>-test (default: data)")
    ap.add_argument("--objects", type=int, default=20, help="objects of the view-sequence comparison (0: skip it)")
    ap.add_argument("--views", type=int, default=8)
    ap.add_argument("--turn-deg", type=float, default=2.0)
    ap.add_argument("--shift-m", type=float, default=0.005)
    ap.add_argument("--depth-noise-m", type=float, default=0.001)
    ap.add_argument("--mode", choices=("anchor", "late"), default=TrackingConfig.mode)
    ap.add_argument("--tracked-hypotheses", type=int, default=TrackingConfig.hypotheses)
    ap.add_argument("--prior-dims", choices=PRIOR_DIM_NAMES, default=TrackingConfig.prior_dims,
                    help="where tracked views take the prior's bins (default: each checkpoint's tracking_prior_dims)")
    ap.add_argument("--dfm-steps", type=int, default=TrackingConfig.dfm_steps)
    ap.add_argument("--start-step", type=int, default=TrackingConfig.start_step)
    ap.add_argument("--flow-steps", type=int, default=TrackingConfig.flow_steps, help="late mode's grid")
    ap.add_argument("--cfm-steps", type=int, default=TrackingConfig.cfm_steps, help="anchor mode's CFM steps")
    ap.add_argument("--moved-m", type=float, default=0.05)
    ap.add_argument("--prior-weight", type=float, default=TrackingConfig.prior_weight)
    ap.add_argument("--box-scale", type=float, default=TrackingConfig.box_scale, help="the part-box test's box scale")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--batch", type=int, nargs="*", default=[], metavar="B",
                    help="also time B objects tracked in one call, for each B given")
    ap.add_argument("--repeats", type=int, default=5, help="timed calls of the --batch measurement")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    if any(b < 1 for b in args.batch):
        raise SystemExit(f"error: --batch sizes must be at least 1. Got {args.batch}.")
    try:
        tracking_config(args)
    except ValueError as e:  # TrackingConfig names the bad setting
        raise SystemExit(f"error: {e}") from None
    torch.set_num_threads(args.threads)
    report = {"settings": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items() if k != "json"}}
    print(f"{'category':<10}{'mode':<9}{'rot err':>9}{'trans cm':>10}{'5deg2cm':>9}{'jitter deg':>12}{'jitter cm':>11}{'ms':>8}{'tracked':>9}{'moved refused':>15}")
    for category in args.categories.split(","):
        est, data = checkpoint_and_test_set(args.checkpoints, args.data, category)
        row: dict = {"prior_dims": args.prior_dims or est.tracking_prior_dims}
        if args.objects > 0:
            row.update(bench_category(est, data, args.objects, args.views, args))
            for mode in ("cold", "tracked"):
                r = row[mode]
                print(f"{category:<10}{mode:<9}{r['rot_err_deg']:>9.2f}{r['trans_err_cm']:>10.2f}{r['acc_5deg2cm']:>9.1f}"
                      f"{r['jitter_rot_deg']:>12.2f}{r['jitter_trans_cm']:>11.3f}{r['ms_median']:>8.1f}"
                      f"{r.get('tracked_fraction', float('nan')):>9.2f}{r.get('moved_refused', float('nan')):>15.2f}")
            c = row["cold"]
            print(f"{category:<10}cold starts the part-box test would refuse: {c['boxes_refused']} of {args.objects * args.views}"
                  + (f" (least inside {c['boxes_min_inside']:.2f}; their root box short of the true extents by "
                     f"{c['refused_root_shortfall_cm']:.1f} cm on its most short axis, mean)" if c["boxes_refused"] else ""))
            print(f"{category:<10}tracked views take the prior's bins in: {row['prior_dims']}")
            if any(row["tracked"]["refused_by"].values()):
                print(f"{category:<10}static views refused by: "
                      + ", ".join(f"{k} {n}" for k, n in row["tracked"]["refused_by"].items() if n))
        report[category] = row
        for batch in args.batch:
            b = batched_timing(est, data, batch, args.repeats, args)
            row.setdefault("batched", []).append(b)
            print(f"{category:<10}B={b['batch']} in one call, ms per object: tracked {b['tracked_ms_per_object']:.2f} "
                  f"(tracked {b['tracked_fraction']:.2f}; of a refinement: preprocess {b['refine_preprocess_ms_per_object']:.2f}, "
                  f"model {b['refine_model_ms_per_object']:.2f}), cold {b['cold_ms_per_object']:.2f}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
