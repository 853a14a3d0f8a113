"""Pose-error metrics of the evaluation report (DESIGN.md): errors, accuracies, GT-in-top-N."""
from __future__ import annotations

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
    }
    for deg, cm in THRESHOLDS:
        out[f"acc_{deg}deg{cm}cm"] = float(100.0 * np.mean((rot <= deg) & (tr <= cm)))
    out["gt_in_topn_rot"] = None if topn_rot is None else float(100.0 * np.mean(topn_rot))
    out["gt_in_topn_trans"] = None if topn_trans is None else float(100.0 * np.mean(topn_trans))
    out["size_err_cm_mean"] = None if size_cm is None else float(np.mean(size_cm))
    return out
