"""Evaluate an estimator on a dataset: the report JSON of DESIGN.md, predictions and error CDFs.

`evaluate(...)` runs batched for the accuracy figures and separately at batch 1 for latency
(median per stage over the first `latency_samples` clouds).
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import torch

from perception.bins import PoseBins
from perception.estimator import STAGES, Flow6DEstimator, PoseEstimate
from perception.frames import flip_reference, symmetry_reference
from perception.geometry import canonical_symmetric_rotation, matrix_to_euler
from perception.metrics import (VISIBILITY_BUCKETS, axis_errors_deg, grouped, gt_in_top_n, line_distances,
                                rotation_errors_deg, size_errors_cm, summarize, translation_errors_cm,
                                visibility_bucket)
from perception.processor import symmetry_order
from sim.scene import REST_POSES

GROSS_MISS_DEG = 15.0  # a part's rotation off by more than this is a miss, not a spread (`rot_over_15deg`)

ESTIMATORS: tuple[str, ...] = ("flow6d", "stage1", "regression")


@dataclass
class EvaluationResult:
    """The report dict plus per-sample arrays (dataset order)."""

    report: dict[str, Any]
    R_pred: np.ndarray  # (M, P, 3, 3) camera frame
    t_pred: np.ndarray  # (M, P, 3)
    rot_err_deg: np.ndarray  # (M,) root part
    trans_err_cm: np.ndarray  # (M,)
    size_err_cm: np.ndarray  # (M,)
    # Articulated categories (J = 0 otherwise): camera frame, dataset order.
    joint_axis_pred: np.ndarray | None = None  # (M, J, 3)
    joint_origin_pred: np.ndarray | None = None  # (M, J, 3)
    joint_state_pred: np.ndarray | None = None  # (M, J)


def true_bins(bins: PoseBins, frame: str, R_work_cam: np.ndarray, centroid: np.ndarray, T_cam_root: np.ndarray,
              sym: np.ndarray) -> np.ndarray:
    """True bins of the root in an estimate's own working frame (same centroid), symmetry-canonical.

    The bins the DFM was trained to reach for this pose, so they can be compared with its top-N.

    Args:
        bins: the model's bin grid.
        frame: the working frame ("camera" | "gravity"), `EstimateDiagnostics.frame`.
        R_work_cam: (B, 3, 3) and centroid: (B, 3), as in `EstimateDiagnostics`.
        T_cam_root: (B, 4, 4) true root-part poses, camera frame.
        sym: (B,) symmetry orders (see `processor.symmetry_order`).

    Returns:
        (B, 6) long bin indices (roll, pitch, yaw, tx, ty, tz).
    """
    T = np.asarray(T_cam_root, dtype=np.float64)
    R_work_cam = np.asarray(R_work_cam, dtype=np.float64)
    R_w = R_work_cam @ T[:, :3, :3]
    t_w = np.einsum("bij,bj->bi", R_work_cam, T[:, :3, 3] - np.asarray(centroid, dtype=np.float64))
    R_t = torch.from_numpy(R_w)
    ref = torch.from_numpy(symmetry_reference(frame))
    R_t = canonical_symmetric_rotation(R_t, ref, torch.from_numpy(np.asarray(sym)), torch.from_numpy(flip_reference(frame)))
    return bins.encode(matrix_to_euler(R_t), torch.from_numpy(t_w)).numpy()


def _gt_bins(est: Flow6DEstimator, pose: PoseEstimate, samples: Sequence[Mapping[str, Any]], sym: np.ndarray) -> np.ndarray:
    assert est.bins is not None
    T = np.stack([np.asarray(s["T_cam_part"], dtype=np.float64)[0] for s in samples])
    d = pose.diagnostics
    return true_bins(est.bins, d.frame, d.R_work_cam, d.centroid, T, sym)


def evaluate(estimator: Flow6DEstimator, samples: Sequence[Mapping[str, Any]], kind: str = "flow6d",
             top_n: int | None = None, batch_size: int = 64, latency_samples: int = 50, max_samples: int = 0,
             seed: int = 0, progress: bool = False, hypotheses: int | None = None) -> EvaluationResult:
    """Run `estimator` over `samples` (dicts in the dataset format) and score it.

    Args:
        kind: "flow6d" (both stages), "stage1" (anchor bin centres only), or "regression"
            (must match a regression checkpoint).
        hypotheses: Flow6D runs pooled per cloud (default: the checkpoint's; see `Flow6DEstimator.estimate`).
    """
    if kind not in ESTIMATORS:
        raise ValueError(f"estimator must be one of {ESTIMATORS}. Got {kind!r}.")
    if (kind == "regression") != (estimator.model_type == "regression"):
        raise ValueError(f"estimator {kind!r} does not match a {estimator.model_type} checkpoint.")
    M = len(samples) if max_samples <= 0 else min(max_samples, len(samples))
    if M == 0:
        raise ValueError("the dataset is empty.")
    stage1 = kind == "stage1"
    J = estimator.config.num_joints
    R_all, t_all, ext_all, rot_e, tr_e, sz_e, top_r, top_t = [], [], [], [], [], [], [], []
    ax_all, org_all, st_all = [], [], []
    starts = range(0, M, batch_size)
    if progress:
        from tqdm import tqdm

        starts = tqdm(starts, desc="evaluate", leave=False)
    for b0 in starts:
        chunk = [samples[i] for i in range(b0, min(M, b0 + batch_size))]
        Tw = np.stack([np.asarray(s["T_world_cam"]) for s in chunk]) if "T_world_cam" in chunk[0] else None
        pose = estimator.estimate([np.asarray(s["points"]) for s in chunk], T_world_cam=Tw, top_n=top_n,
                                  stage1_only=stage1, seed=seed + b0, hypotheses=hypotheses)
        T_gt = np.stack([np.asarray(s["T_cam_part"], dtype=np.float64) for s in chunk])
        sym = np.array([symmetry_order(str(s["category"]), bool(s.get("handle_visible", True))) for s in chunk])
        rot_e.append(rotation_errors_deg(pose.R[:, 0], T_gt[:, 0, :3, :3], sym))
        tr_e.append(translation_errors_cm(pose.t[:, 0], T_gt[:, 0, :3, 3]))
        sz_e.append(size_errors_cm(pose.extents, np.stack([np.asarray(s["part_extents"]) for s in chunk])))
        if pose.diagnostics is not None and pose.diagnostics.top_bins is not None:
            r, t = gt_in_top_n(pose.diagnostics.top_bins, _gt_bins(estimator, pose, chunk, sym))
            top_r.append(r)
            top_t.append(t)
        R_all.append(pose.R)
        t_all.append(pose.t)
        ext_all.append(pose.extents)
        ax_all.append(pose.joint_axis)
        org_all.append(pose.joint_origin)
        st_all.append(pose.joint_state)
    rot, tr, sz = np.concatenate(rot_e), np.concatenate(tr_e), np.concatenate(sz_e)
    metrics = summarize(rot, tr, sz, np.concatenate(top_r) if top_r else None, np.concatenate(top_t) if top_t else None)

    lat: dict[str, list[float]] = {k: [] for k in STAGES}
    for i in range(min(latency_samples, M)):
        s = samples[i]
        p = estimator.estimate(np.asarray(s["points"]), T_world_cam=s.get("T_world_cam"), top_n=top_n,
                               stage1_only=stage1, seed=seed + i, hypotheses=hypotheses)
        for k in STAGES:
            lat[k].append(p.timings_ms.get(k, 0.0))
    latency = {k: float(np.median(v)) if v else None for k, v in lat.items()}

    R_pred, t_pred = np.concatenate(R_all), np.concatenate(t_all)
    P = R_pred.shape[1]
    gt_T = np.stack([np.asarray(samples[i]["T_cam_part"], dtype=np.float64) for i in range(M)])
    if gt_T.shape[1] != P:
        raise ValueError(f"the dataset's samples have {gt_T.shape[1]} parts but the {estimator.category} model predicts {P}.")
    from sim.categories import get_category

    part_names = get_category(estimator.category).part_names
    parts = []
    for p in range(P):
        sym_all = np.array([symmetry_order(str(samples[i]["category"]), bool(samples[i].get("handle_visible", True)))
                            for i in range(M)]) if p == 0 else np.ones(M, dtype=np.int64)
        re = rotation_errors_deg(R_pred[:, p], gt_T[:, p, :3, :3], sym_all)
        te = np.linalg.norm(t_pred[:, p] - gt_T[:, p, :3, 3], axis=-1)
        diag = np.linalg.norm(np.stack([np.asarray(samples[i]["part_extents"], dtype=np.float64)[p] for i in range(M)]), axis=-1)
        # The mean is the target's figure; the median and the share of gross misses say whether
        # it is a spread of small errors or a few objects turned by a symmetry-like flip.
        parts.append({"name": part_names[p] if p < len(part_names) else str(p), "rot_err_deg_mean": float(re.mean()),
                      "rot_err_deg_median": float(np.median(re)), "rot_over_15deg": float((re > GROSS_MISS_DEG).mean()),
                      "trans_err_m_mean": float(te.mean()), "trans_err_norm_mean": float((te / diag).mean())})
    joints, ax, org, st = [], None, None, None
    if J > 0:
        ax, org, st = np.concatenate(ax_all), np.concatenate(org_all), np.concatenate(st_all)
        joints = joint_report(estimator, samples, M, ax, org, st)
    report = {
        "category": estimator.category,
        "num_samples": int(M),
        "estimator": kind,
        "hypotheses": int(pose.hypotheses),
        "metrics": metrics,
        "parts": parts,
        "joints": joints,
        "latency_ms": latency,
        **scene_groups(samples, M, rot, tr),
    }
    return EvaluationResult(report, R_pred, t_pred, rot, tr, sz, ax, org, st)


def scene_groups(samples: Sequence[Mapping[str, Any]], M: int, rot: np.ndarray, tr: np.ndarray) -> dict[str, Any]:
    """The root's accuracy by visible-fraction bucket (`by_visibility`) and by how the object came to
    rest (`by_rest_pose`, plus "toppled": every rest pose but upright), for datasets that record them."""
    out: dict[str, Any] = {}
    if M and "visib_fract" in samples[0]:
        visib = np.array([float(samples[i]["visib_fract"]) for i in range(M)])
        out["by_visibility"] = grouped(rot, tr, visibility_bucket(visib), [b[0] for b in VISIBILITY_BUCKETS])
    if M and "rest_pose" in samples[0]:
        rest = np.array([str(samples[i]["rest_pose"]) for i in range(M)], dtype=object)
        by_rest = grouped(rot, tr, rest, REST_POSES)
        by_rest.update(grouped(rot, tr, np.where(rest == "upright", "upright", "toppled"), ["toppled"]))
        out["by_rest_pose"] = by_rest
    return out


class VisibleSubset(Sequence):
    """The samples of a dataset whose `visib_fract` is at least `min_visib`, in dataset order."""

    def __init__(self, samples: Sequence[Mapping[str, Any]], min_visib: float):
        self.samples = samples
        if len(samples) and "visib_fract" not in samples[0]:
            raise ValueError("--min-visib needs a dataset that records visib_fract (flow6d generate, generator 1.1).")
        column = getattr(samples, "column", None)
        visib = column("visib_fract") if column is not None else np.array([float(s["visib_fract"]) for s in samples])
        self.indices = np.flatnonzero(np.asarray(visib) >= min_visib)

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, i):  # type: ignore[override]
        return self.samples[int(self.indices[i])]


def joint_report(estimator: Flow6DEstimator, samples: Sequence[Mapping[str, Any]], M: int, axis: np.ndarray,
                 origin: np.ndarray, state: np.ndarray) -> list[dict[str, Any]]:
    """One entry per joint: signed axis angle, line-to-line distance of the axes, |state error|.

    Args:
        axis, origin: (M, J, 3), state: (M, J) predictions in the camera frame, dataset order.
    """
    tree = estimator.model.tree  # type: ignore[attr-defined]
    J = tree.num_joints
    try:
        gt_axis = np.stack([np.asarray(samples[i]["joint_axis"], dtype=np.float64).reshape(J, 3) for i in range(M)])
        gt_origin = np.stack([np.asarray(samples[i]["joint_origin"], dtype=np.float64).reshape(J, 3) for i in range(M)])
        gt_state = np.stack([np.asarray(samples[i]["joint_state"], dtype=np.float64).reshape(J) for i in range(M)])
    except (KeyError, ValueError) as e:
        raise ValueError(f"the dataset's samples do not carry the {J} joints of {tree.category}: {e}") from None
    from sim.categories import get_category

    names = [j.name for j in get_category(tree.category).joints]
    out = []
    for j in range(J):
        out.append({
            "name": names[j], "type": tree.types[j],
            "axis_err_deg_mean": float(axis_errors_deg(axis[:, j], gt_axis[:, j]).mean()),
            "origin_err_m_mean": float(line_distances(origin[:, j], axis[:, j], gt_origin[:, j], gt_axis[:, j]).mean()),
            "state_err_mean": float(np.abs(state[:, j] - gt_state[:, j]).mean()),
            "state_unit": tree.state_units[j],
        })
    return out


def write_json(report: Mapping[str, Any], path: str | os.PathLike) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(report, indent=2) + "\n")
    os.replace(tmp, path)


def write_predictions(result: EvaluationResult, path: str | os.PathLike) -> None:
    """npz with R_pred (M, P, 3, 3) and t_pred (M, P, 3), dataset order; articulated categories add
    joint_axis_pred, joint_origin_pred (M, J, 3) and joint_state_pred (M, J), camera frame."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    extra = {}
    if result.joint_axis_pred is not None:
        extra = {"joint_axis_pred": result.joint_axis_pred, "joint_origin_pred": result.joint_origin_pred,
                 "joint_state_pred": result.joint_state_pred}
    np.savez(path, R_pred=result.R_pred, t_pred=result.t_pred, **extra)


def format_table(report: Mapping[str, Any]) -> str:
    """A few human-readable lines of the report."""
    m, lat = report["metrics"], report["latency_ms"]

    def f(v: Any, fmt: str = "{:.1f}") -> str:
        return "-" if v is None else fmt.format(v)

    lines = [
        f"{report['category']}  {report['estimator']}  n={report['num_samples']}"
        + (f"  hypotheses={report['hypotheses']}" if report.get("hypotheses") else ""),
        f"  rot err  mean {f(m['rot_err_deg_mean'])} deg  median {f(m['rot_err_deg_median'])} deg   "
        f"trans err mean {f(m['trans_err_cm_mean'], '{:.2f}')} cm   size err {f(m['size_err_cm_mean'], '{:.2f}')} cm",
        f"  5deg2cm {f(m['acc_5deg2cm'])}%  5deg5cm {f(m['acc_5deg5cm'])}%  10deg2cm {f(m['acc_10deg2cm'])}%  "
        f"10deg5cm {f(m['acc_10deg5cm'])}%   GT-in-top-N rot {f(m['gt_in_topn_rot'])}% trans {f(m['gt_in_topn_trans'])}%",
        "  latency ms (median, batch 1): " + "  ".join(f"{k} {f(v, '{:.2f}')}" for k, v in lat.items()),
    ]
    if len(report.get("parts", [])) > 1:
        for p, part in enumerate(report["parts"]):
            spread = (f" (median {part['rot_err_deg_median']:.2f}, {100 * part['rot_over_15deg']:.1f}% over 15)"
                      if "rot_err_deg_median" in part else "")  # reports written before these fields
            lines.append(f"  part {p}: rot {part['rot_err_deg_mean']:.2f} deg{spread}  trans {100 * part['trans_err_m_mean']:.2f} cm "
                         f"({part['trans_err_norm_mean']:.3f} of its diagonal)")
    for j in report.get("joints", []):
        lines.append(f"  joint {j['name']}: axis {j['axis_err_deg_mean']:.2f} deg  origin {100 * j['origin_err_m_mean']:.2f} cm  "
                     f"state {j['state_err_mean']:.4f} {j['state_unit']}")
    for key, title in (("by_visibility", "visible fraction"), ("by_rest_pose", "rest pose")):
        for name, g in report.get(key, {}).items():
            lines.append(f"  {title} {name:>11}: n={g['num_samples']:<4d} 5deg2cm {g['acc_5deg2cm']:5.1f}%  "
                         f"10deg5cm {g['acc_10deg5cm']:5.1f}%  rot mean {g['rot_err_deg_mean']:.1f} deg  "
                         f"trans mean {g['trans_err_cm_mean']:.2f} cm")
    return "\n".join(lines)


def plot_error_cdfs(result: EvaluationResult, out_dir: str | os.PathLike) -> list[Path]:
    """Write rotation and translation error CDFs as PNG; returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    name = f"{result.report['category']}-{result.report['estimator']}"
    for err, label, fname in ((result.rot_err_deg, "rotation error (deg)", "rot"), (result.trans_err_cm, "translation error (cm)", "trans")):
        fig, ax = plt.subplots(figsize=(4, 3), dpi=120)
        x = np.sort(err)
        ax.plot(x, np.arange(1, len(x) + 1) / len(x) * 100)
        ax.set_xlabel(label)
        ax.set_ylabel("% of samples <=")
        ax.set_title(name)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        p = out / f"{name}-{fname}-cdf.png"
        fig.savefig(p)
        plt.close(fig)
        paths.append(p)
    return paths
