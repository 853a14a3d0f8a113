"""Train-then-evaluate runs with config overrides, for the comparisons in NOTES.md.

    python -m tools.experiment --train DIR --test DIR --out runs/mug-ce.pt --minutes 3 \\
        --set flow6d.dfm.loss=ce --set flow6d.frame=camera [--model regression] [--threads 1]
    python -m tools.experiment --train DIR --frame-stats      # pitch / tilt per frame
    python -m tools.experiment --train DIR --test DIR --joints-given-true-root CKPT   # articulated
    python -m tools.experiment --train DIR --test DIR --cfm-given-true-bins CKPT      # stage 2 alone
    python -m tools.experiment --train DIR --test DIR --range-end-stats CKPT          # stage-1 "lever" modes

Writes `<out>.eval.json` (flow6d and stage1 reports, or the regression report) and prints tables.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from perception.config import TrainConfig, apply_overrides
from perception.estimator import Flow6DEstimator
from perception.evaluate import evaluate, format_table, write_json


def frame_stats(data_dir: str, num_bins: int = 60, limit: int = 500) -> dict[str, dict[str, float]]:
    """|pitch| distribution of the root pose in the camera and gravity frames, and the share of
    samples in a gimbal boundary bin (|pitch| within one pitch bin of pi/2)."""
    from perception.frames import work_rotation
    from perception.geometry import matrix_to_euler
    from sim.dataset import load

    ds = load(data_dir)
    n = min(limit, len(ds))
    out = {}
    for frame in ("camera", "gravity"):
        R = np.stack([work_rotation(frame, ds[i]["T_world_cam"]) @ ds[i]["T_cam_part"][0, :3, :3] for i in range(n)])
        rpy = matrix_to_euler(torch.from_numpy(R)).numpy()
        p = np.degrees(np.abs(rpy[:, 1]))
        tilt = np.degrees(np.arccos(np.clip(R[:, 2, 2], -1, 1)))
        out[frame] = {"pitch_abs_deg_median": float(np.median(p)), "pitch_abs_deg_p99": float(np.percentile(p, 99)),
                      "pitch_abs_deg_max": float(p.max()),
                      "in_gimbal_boundary_bin_pct": float(100 * np.mean(p > 90 - 180 / num_bins * 1.5)),
                      "roll_abs_deg_median": float(np.median(np.degrees(np.abs(rpy[:, 0])))),
                      "up_axis_tilt_deg_median": float(np.median(tilt))}
    return out


def joints_given_true_root(checkpoint: str, data_dir: str, max_samples: int = 200, seed: int = 0) -> dict[str, Any]:
    """Diagnostic for articulated checkpoints: the joint head's own error, with the true root pose in
    place of the estimated one (Flow6D: the cloud canonicalized by the true root; both models: child
    parts placed from the true root). Returns the `parts` / `joints` blocks of the report."""
    from perception.evaluate import joint_report
    from perception.joints import place
    from perception.metrics import rotation_errors_deg
    from perception.model import GROUP_KEYS, Flow6D, canonicalize
    from perception.processor import prepare_dataset, to_torch
    from sim.dataset import load

    est = Flow6DEstimator.from_checkpoint(checkpoint)
    model, cfg = est.model, est.config
    ds = load(data_dir)
    samples = [ds[i] for i in range(min(max_samples, len(ds)))]
    b = to_torch(prepare_dataset(samples, cfg.frame, cfg.encoder, seed=seed))
    R0, T0 = b["R"][:, 0], b["t"][:, 0]
    groups = [b[k] for k in GROUP_KEYS]
    with torch.no_grad():
        if isinstance(model, Flow6D):
            feat = model.cfm_encoder(canonicalize(b["points"], R0, T0), *groups)
        else:
            feat = model.encoder(b["points"], *groups)
        out = model.joint_head(feat)
        R, t, axis, origin = place(model.joint_head, out, R0, T0)
    # working frame -> camera frame
    R_cw = b["R_work_cam"].transpose(-1, -2).unsqueeze(1)
    c = b["centroid"].unsqueeze(1)
    R_c = (R_cw @ R).numpy()
    t_c = ((R_cw @ t.unsqueeze(-1)).squeeze(-1) + c).numpy()
    ax_c = (R_cw @ axis.unsqueeze(-1)).squeeze(-1).numpy()
    org_c = ((R_cw @ origin.unsqueeze(-1)).squeeze(-1) + c).numpy()
    gt = np.stack([np.asarray(s["T_cam_part"]) for s in samples])
    diag = np.linalg.norm(np.stack([np.asarray(s["part_extents"], dtype=np.float64) for s in samples]), axis=-1)
    parts = []
    for p in range(R_c.shape[1]):
        te = np.linalg.norm(t_c[:, p] - gt[:, p, :3, 3], axis=-1)
        parts.append({"rot_err_deg_mean": float(rotation_errors_deg(R_c[:, p], gt[:, p, :3, :3], 1).mean()),
                      "trans_err_m_mean": float(te.mean()), "trans_err_norm_mean": float((te / diag[:, p]).mean())})
    joints = joint_report(est, samples, len(samples), ax_c, org_c, out.state.double().numpy())
    return {"checkpoint": str(checkpoint), "num_samples": len(samples), "parts": parts, "joints": joints}


def cfm_given_true_bins(checkpoint: str, data_dir: str, max_samples: int = 200, seed: int = 0) -> dict[str, Any]:
    """Diagnostic for stage 2 alone: a perfect stage 1 (the true bins get probability 0.96 + 0.04 / K,
    every other bin 0.04 / K) feeds the top-N mixture and the CFM. Returns the root's rotation error
    (symmetry-aware) and translation error at the anchor (true bin centres), at the mixture draw z0
    and after the CFM, so the CFM's own precision is separated from stage 1's."""
    from perception.cfm import residual_to_pose, top_n
    from perception.metrics import rotation_errors_deg
    from perception.model import GROUP_KEYS, Flow6D, canonicalize
    from perception.processor import prepare_dataset, to_torch
    from sim.dataset import load

    est = Flow6DEstimator.from_checkpoint(checkpoint)
    model = est.model
    if not isinstance(model, Flow6D):
        raise ValueError(f"{checkpoint} is a regression checkpoint; the diagnostic needs a Flow6D one.")
    ds = load(data_dir)
    b = to_torch(prepare_dataset([ds[i] for i in range(min(max_samples, len(ds)))], model.config.frame,
                                 model.config.encoder, seed=seed))
    R_gt, T_gt, order = b["R"][:, 0], b["t"][:, 0], b["symmetry"]
    K = model.config.num_bins
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        probs = torch.nn.functional.one_hot(model.target_bins(R_gt, T_gt), K).float() * 0.96 + 0.04 / K
        top_idx, top_p = top_n(probs, model.config.cfm.top_n)
        R_a, T_a = model.anchor_pose(top_idx[..., 0])
        g = model.cfm_encoder(canonicalize(b["points"], R_a, T_a), *[b[k] for k in GROUP_KEYS])
        z0 = model._hypothesis_residual(R_a, T_a, top_idx, top_p, gen).float()
        z1, _ = model.ode.integrate(lambda z, t: model._velocity(g, z, t), z0)
        stages = {"anchor": (R_a, T_a), "z0": residual_to_pose(R_a, T_a, z0, model.scale),
                  "cfm": residual_to_pose(R_a, T_a, z1, model.scale)}
    out: dict[str, Any] = {"checkpoint": str(checkpoint), "num_samples": int(len(R_gt))}
    for name, (R, T) in stages.items():
        rot = rotation_errors_deg(R.numpy(), R_gt.numpy(), order.numpy())
        trans_cm = (T - T_gt).norm(dim=-1).numpy() * 100
        out[name] = {"rot_err_deg_median": float(np.median(rot)), "rot_err_deg_mean": float(rot.mean()),
                     "acc_5deg_pct": float(100 * (rot < 5).mean()), "trans_err_cm_mean": float(trans_cm.mean())}
    return out


def range_end_stats(checkpoint: str, data_dir: str, max_samples: int = 400, seed: int = 0,
                    batch_size: int = 100) -> dict[str, Any]:
    """Stage-1 "lever" diagnostic: how often the anchor bin, and how much of the top-N probability,
    falls in the bins beyond the training translations' range.

    A translation bin range is the training [min, max] widened by `bins.trans_margin` of the span on
    each side, so floor(K m / (1 + 2 m)) bins at each end (5 at K = 60, m = 0.1) hold no training
    sample at all: mass there is the network's, not the data's. Per translation dimension (tx, ty,
    tz), in percent of the clouds (one run each, seeds as `evaluate`).
    """
    from sim.dataset import load

    est = Flow6DEstimator.from_checkpoint(checkpoint)
    if est.bins is None:
        raise ValueError(f"{checkpoint} is a regression checkpoint; the diagnostic needs a Flow6D one.")
    K, m = est.config.num_bins, est.config.bins.trans_margin
    n_end = int(np.floor(K * m / (1 + 2 * m)))
    ends = np.r_[np.arange(n_end), np.arange(K - n_end, K)]
    ds = load(data_dir)
    n = min(max_samples, len(ds))
    anchor_hits, end_mass = [], []
    for b0 in range(0, n, batch_size):
        chunk = [ds[i] for i in range(b0, min(n, b0 + batch_size))]
        pose = est.estimate([np.asarray(s["points"]) for s in chunk], T_world_cam=np.stack([s["T_world_cam"] for s in chunk]),
                            seed=seed + b0, hypotheses=1)
        d = pose.diagnostics
        assert d is not None and d.anchor_bins is not None and d.top_bins is not None and d.top_probs is not None
        anchor_hits.append(np.isin(d.anchor_bins[:, 3:], ends))
        end_mass.append((d.top_probs[:, 3:] * np.isin(d.top_bins[:, 3:], ends)).sum(-1))
    hits, mass = np.concatenate(anchor_hits), np.concatenate(end_mass)
    return {"checkpoint": str(checkpoint), "num_samples": int(n), "end_bins_per_side": n_end,
            "anchor_in_end_bins_pct": dict(zip(("tx", "ty", "tz"), (100 * hits.mean(0)).round(2).tolist())),
            "any_anchor_in_end_bins_pct": float(round(100 * hits.any(-1).mean(), 2)),
            "topn_prob_in_end_bins_mean": dict(zip(("tx", "ty", "tz"), mass.astype(np.float64).mean(0).round(4).tolist()))}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--train", required=True)
    ap.add_argument("--test")
    ap.add_argument("--out")
    ap.add_argument("--model", default="flow6d", choices=("flow6d", "regression"))
    ap.add_argument("--minutes", type=float, default=3.0)
    ap.add_argument("--max-steps", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--eval-samples", type=int, default=300)
    ap.add_argument("--hypotheses", type=int, default=1,
                    help="pooled runs per cloud in the evaluation (default: 1, as the tables in NOTES.md)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--frame-stats", action="store_true")
    ap.add_argument("--joints-given-true-root", metavar="CKPT", default=None,
                    help="articulated diagnostic: evaluate CKPT's joint head on --test with the true root pose")
    ap.add_argument("--cfm-given-true-bins", metavar="CKPT", default=None,
                    help="stage-2 diagnostic: CKPT's CFM on --test with a perfect stage 1 (true bins)")
    ap.add_argument("--range-end-stats", metavar="CKPT", default=None,
                    help="stage-1 diagnostic: share of CKPT's anchors on --test in the translation bins beyond the training range")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.frame_stats:
        print(json.dumps(frame_stats(args.train), indent=2))
        return
    if args.cfm_given_true_bins:
        print(json.dumps(cfm_given_true_bins(args.cfm_given_true_bins, args.test, args.eval_samples, args.seed), indent=2))
        return
    if args.range_end_stats:
        print(json.dumps(range_end_stats(args.range_end_stats, args.test, args.eval_samples, args.seed), indent=2))
        return
    if args.joints_given_true_root:
        print(json.dumps(joints_given_true_root(args.joints_given_true_root, args.test, args.eval_samples, args.seed), indent=2))
        return
    from perception.train import train
    from sim.dataset import load

    from sim.categories import get_category

    category = load(args.train).category
    spec = get_category(category)
    base = TrainConfig(data_dir=args.train, out=args.out, model=args.model, minutes=args.minutes, max_steps=args.max_steps,
                       seed=args.seed, progress=not args.no_progress).to_dict()
    for model in ("flow6d", "regression"):  # as `flow6d train` does: the category's parts, joints, point budget
        base[model].update(category=category, num_parts=spec.num_parts, num_joints=spec.num_joints)
        base[model]["encoder"]["num_points"] = spec.num_points
    cfg = TrainConfig.from_dict(apply_overrides(base, args.set))
    res = train(cfg)
    print(f"trained {res.steps} steps in {res.elapsed_s:.0f} s ({res.s_per_step:.2f} s/step); last {res.last_info}")
    if not args.test:
        return
    est = Flow6DEstimator.from_checkpoint(res.checkpoint)
    test = load(args.test)
    kinds = ("flow6d", "stage1") if args.model == "flow6d" else ("regression",)
    reports = {}
    for kind in kinds:
        r = evaluate(est, test, kind=kind, max_samples=args.eval_samples, latency_samples=30, seed=args.seed,
                     hypotheses=args.hypotheses)
        print(format_table(r.report))
        reports[kind] = r.report
    reports["train"] = {"steps": res.steps, "elapsed_s": res.elapsed_s, "s_per_step": res.s_per_step, "overrides": args.set}
    write_json(reports, Path(str(args.out) + ".eval.json"))


if __name__ == "__main__":
    main()
