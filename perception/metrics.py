"""Pose-error metrics of the evaluation report (DESIGN.md): errors, accuracies, GT-in-top-N."""
from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from perception.geometry import rotation_error

THRESHOLDS: tuple[tuple[int, int], ...] = ((5, 2), (5, 5), (10, 2), (10, 5))


def rotation_errors_deg(R_pred: np.ndarray, R_gt: np.ndarray, symmetry: np.ndarray | int | bool) -> np.ndarray:
    """(M, 3, 3) x2, (M,) symmetry orders (0 continuous, n-fold; bools accepted) -> (M,) degrees.

    See `perception.geometry.rotation_error`.
    """
    err = rotation_error(torch.tensor(np.asarray(R_pred), dtype=torch.float64), torch.tensor(np.asarray(R_gt), dtype=torch.float64),
                         torch.as_tensor(np.asarray(symmetry)))
    return np.degrees(err.numpy())


def translation_errors_cm(t_pred: np.ndarray, t_gt: np.ndarray) -> np.ndarray:
    """(M, 3) x2 -> (M,) Euclidean distance in cm."""
    return 100.0 * np.linalg.norm(np.asarray(t_pred) - np.asarray(t_gt), axis=-1)


def size_errors_cm(ext_pred: np.ndarray, ext_gt: np.ndarray) -> np.ndarray:
    """(M, ..., 3) x2 -> (M,) mean absolute per-axis extent error in cm."""
    d = np.abs(np.asarray(ext_pred, dtype=np.float64) - np.asarray(ext_gt, dtype=np.float64))
    return 100.0 * d.reshape(d.shape[0], -1).mean(-1)


def gt_in_top_n(top_bins: np.ndarray, gt_bins: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(M, 6, N), (M, 6) -> per-sample (rot, trans) flags: the true bin of *every* rotation
    (resp. translation) dimension is among that dimension's top-N."""
    hit = (np.asarray(top_bins) == np.asarray(gt_bins)[..., None]).any(-1)  # (M, 6)
    return hit[:, :3].all(-1), hit[:, 3:].all(-1)


def summarize(rot_deg: np.ndarray, trans_cm: np.ndarray, size_cm: np.ndarray | None = None,
              topn_rot: np.ndarray | None = None, topn_trans: np.ndarray | None = None) -> dict[str, float | None]:
    """The `metrics` block of the evaluation JSON; percentages in 0..100, None where not defined."""
    rot, tr = np.asarray(rot_deg, dtype=np.float64), np.asarray(trans_cm, dtype=np.float64)
    out: dict[str, float | None] = {
        "rot_err_deg_mean": float(rot.mean()),
        "rot_err_deg_median": float(np.median(rot)),
        "trans_err_cm_mean": float(tr.mean()),
        # The tail: how far the worst estimates sit from the accuracy thresholds.
        "rot_err_deg_p99": float(np.percentile(rot, 99)),
        "rot_err_deg_max": float(rot.max()),
        "trans_err_cm_p99": float(np.percentile(tr, 99)),
        "trans_err_cm_max": float(tr.max()),
    }
    for deg, cm in THRESHOLDS:
        out[f"acc_{deg}deg{cm}cm"] = float(100.0 * np.mean((rot <= deg) & (tr <= cm)))
    out["gt_in_topn_rot"] = None if topn_rot is None else float(100.0 * np.mean(topn_rot))
    out["gt_in_topn_trans"] = None if topn_trans is None else float(100.0 * np.mean(topn_trans))
    out["size_err_cm_mean"] = None if size_cm is None else float(np.mean(size_cm))
    return out


# Visible-fraction buckets of the hard world (BOP's visib_fract), most visible first: (name, low, high).
VISIBILITY_BUCKETS: tuple[tuple[str, float, float], ...] = (
    (">=0.9", 0.9, float("inf")), ("0.6-0.9", 0.6, 0.9), ("0.3-0.6", 0.3, 0.6), ("<0.3", float("-inf"), 0.3),
)


def grouped(rot_deg: np.ndarray, trans_cm: np.ndarray, groups: np.ndarray, names: Sequence[str]) -> dict[str, dict]:
    """Accuracy per group: name -> {"num_samples", and the accuracies and error means of `summarize`}.

    Args:
        rot_deg, trans_cm: (M,) errors. groups: (M,) the group name of each sample.
        names: the groups to report, in order; empty groups are left out.
    """
    keys = ("rot_err_deg_mean", "rot_err_deg_median", "trans_err_cm_mean",
            *(f"acc_{deg}deg{cm}cm" for deg, cm in THRESHOLDS))
    out = {}
    for name in names:
        sel = np.asarray(groups) == name
        if sel.any():
            m = summarize(np.asarray(rot_deg)[sel], np.asarray(trans_cm)[sel])
            out[name] = {"num_samples": int(sel.sum()), **{k: m[k] for k in keys}}
    return out


def visibility_bucket(visib_fract: np.ndarray) -> np.ndarray:
    """(M,) visible fractions -> (M,) bucket names of `VISIBILITY_BUCKETS`."""
    v = np.asarray(visib_fract, dtype=np.float64)
    out = np.empty(v.shape, dtype=object)
    for name, lo, hi in VISIBILITY_BUCKETS:
        out[(v >= lo) & (v < hi)] = name
    return out


def axis_errors_deg(u_pred: np.ndarray, u_gt: np.ndarray) -> np.ndarray:
    """(..., 3) x2 axes -> (...) angle between them in degrees (0..180).

    Signed: the axis's sign fixes which way a positive state turns (the category's convention), so
    a flipped axis counts as 180 degrees, not 0.
    """
    a = np.asarray(u_pred, dtype=np.float64)
    b = np.asarray(u_gt, dtype=np.float64)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), (a * b).sum(-1)))


def line_distances(q_pred: np.ndarray, u_pred: np.ndarray, q_gt: np.ndarray, u_gt: np.ndarray,
                   parallel_eps: float = 1e-6) -> np.ndarray:
    """(..., 3) points and directions of two lines each -> (...) their distance (shortest segment), in
    the points' unit.

    Skew lines: |(q_p - q_g) . (u_p x u_g)| / |u_p x u_g|. (Nearly) parallel lines, |u_p x u_g| <
    `parallel_eps`: the distance from q_p to the true line, |(q_p - q_g) x u_g|.
    """
    qp, qg = np.asarray(q_pred, dtype=np.float64), np.asarray(q_gt, dtype=np.float64)
    up = np.asarray(u_pred, dtype=np.float64)
    ug = np.asarray(u_gt, dtype=np.float64)
    up = up / np.linalg.norm(up, axis=-1, keepdims=True)
    ug = ug / np.linalg.norm(ug, axis=-1, keepdims=True)
    d = qp - qg
    n = np.cross(up, ug)
    n_norm = np.linalg.norm(n, axis=-1)
    parallel = n_norm < parallel_eps
    skew = np.abs((d * n).sum(-1)) / np.where(parallel, 1.0, n_norm)
    par = np.linalg.norm(np.cross(d, ug), axis=-1)
    return np.where(parallel, par, skew)
