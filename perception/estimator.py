"""The public entry point: camera-frame clouds in, typed camera-frame pose estimates out.

    est = Flow6DEstimator.from_checkpoint("assets/checkpoints/mug.pt")
    pose = est.estimate(points, T_world_cam=T)      # points (N, 3) or (B, N, 3), camera frame
    pose.T_cam_part[0, 0]                           # (4, 4) root part of the first cloud
"""
from __future__ import annotations

import dataclasses
import math
import os
import time
from dataclasses import dataclass, field
from typing import Iterator, Sequence

import numpy as np
import torch
from torch import nn

from perception import checkpoint as ckpt_io
from perception.bins import PoseBins
from perception.config import Flow6DConfig, RegressionConfig, check_preprocessing_fields
from perception.frames import flip_reference, symmetry_reference, work_rotation
from perception.geometry import canonical_symmetric_rotation, matrix_to_euler
from perception.hypotheses import pool_hypotheses
from perception.processor import (check_extent, check_points, group_rows, sample_supported, supported_points, symmetry_order,
                                  to_torch)
from sim.categories import get_category

STAGES: tuple[str, ...] = ("preprocess", "encoder", "dfm", "cfm", "joints", "pool", "total")


# Which of the six pose dimensions a prior's bins replace the discrete stage in (`estimate_from_prior`);
# the names are `config.PRIOR_DIM_NAMES`.
PRIOR_DIMS = {"pose": torch.ones(6, dtype=torch.bool), "rotation": torch.tensor([True] * 3 + [False] * 3)}


@dataclass
class EstimateTrace:
    """Inside the sampler, for visual debugging (batch-first numpy).

    Attributes:
        dfm_times: (S,) step start times; dfm_states: (B, S + 1, 6) bins; dfm_probs: (B, S, 6, K).
        cfm_states: (B, S' + 1, 6) residual trajectory in scaled units (rotation / translation
            divided by one bin width), anchor frame.
        bin_centers: (6, K) value of every bin (radians, metres relative to the centroid, working frame).
        bins: the bin grid itself, to place a known pose in it (e.g. `perception.evaluate.true_bins`).
    """

    dfm_times: np.ndarray
    dfm_states: np.ndarray
    dfm_probs: np.ndarray
    cfm_states: np.ndarray | None
    bin_centers: np.ndarray
    bins: PoseBins | None = None


@dataclass
class EstimateDiagnostics:
    """How a learned estimator reached its poses: its working frame, Flow6D's stage-1 bins and,
    when asked for, the sampler's trace. Not part of the result proper; the oracle has none.

    Attributes:
        frame: the working frame ("camera" | "gravity"); R_work_cam: (B, 3, 3); centroid: (B, 3)
            camera frame, the origin of the working-frame translation.
        top_bins, top_probs: (B, 6, N) stage-1 top-N bins and probabilities per pose dimension
            (roll, pitch, yaw, tx, ty, tz of the root in the working frame); None for the
            regression baseline and for tracked (refined) estimates, which run no stage 1.
        anchor_bins: (B, 6) the anchor (top-1) bins; None where `top_bins` is.
        trace: filled when asked for.
    """

    frame: str
    R_work_cam: np.ndarray
    centroid: np.ndarray
    top_bins: np.ndarray | None = None
    top_probs: np.ndarray | None = None
    anchor_bins: np.ndarray | None = None
    trace: EstimateTrace | None = None

    def rows(self, index: np.ndarray | slice) -> EstimateDiagnostics:
        """The diagnostics of the clouds `index` selects (a slice or an index array)."""
        def take(x: np.ndarray | None) -> np.ndarray | None:
            return None if x is None else x[index]

        trace = self.trace
        if trace is not None:
            trace = EstimateTrace(dfm_times=trace.dfm_times, dfm_states=trace.dfm_states[index],
                                  dfm_probs=trace.dfm_probs[index], cfm_states=take(trace.cfm_states),
                                  bin_centers=trace.bin_centers, bins=trace.bins)
        return EstimateDiagnostics(frame=self.frame, R_work_cam=self.R_work_cam[index], centroid=self.centroid[index],
                                   top_bins=take(self.top_bins), top_probs=take(self.top_probs),
                                   anchor_bins=take(self.anchor_bins), trace=trace)


@dataclass
class PoseEstimate:
    """Per-part poses in the camera frame for a batch of B clouds with P parts and J joints.

    Attributes:
        R: (B, P, 3, 3) rotation of each part frame; t: (B, P, 3) its origin, metres.
        extents: (B, P, 3) box sizes, metres.
        joint_type: J names ("revolute" | "prismatic"); joint_axis (unit), joint_origin (a point on
            the axis): (B, J, 3) camera frame; joint_state: (B, J) radians or metres, 0 = closed.
            Empty for rigid categories.
        timings_ms: per-stage wall time for the whole batch: preprocess, encoder, dfm, cfm, joints,
            pool (pooling the hypotheses), total.
        hypotheses: how many resampled runs were pooled per cloud.
        diagnostics: the working frame, stage-1 bins and trace of a learned estimator; None for
            estimators that compute none (the oracle).
    """

    R: np.ndarray
    t: np.ndarray
    extents: np.ndarray
    joint_type: tuple[str, ...]
    joint_axis: np.ndarray
    joint_origin: np.ndarray
    joint_state: np.ndarray
    timings_ms: dict[str, float]
    hypotheses: int = 1
    diagnostics: EstimateDiagnostics | None = field(default=None)

    @property
    def batch_size(self) -> int:
        return self.R.shape[0]

    @property
    def T_cam_part(self) -> np.ndarray:
        """(B, P, 4, 4) homogeneous part poses."""
        T = np.zeros(self.R.shape[:-2] + (4, 4))
        T[..., :3, :3] = self.R
        T[..., :3, 3] = self.t
        T[..., 3, 3] = 1.0
        return T


class Flow6DEstimator:
    """Wraps a trained Flow6D (or regression) model: input checks, frames, batching, timings."""

    def __init__(self, model: nn.Module, device: str | torch.device = "cpu", seed: int = 0):
        self.device = _resolve_device(device)
        self.model = model.to(self.device).eval()
        self.config: Flow6DConfig | RegressionConfig = model.config  # type: ignore[assignment]
        self.bins: PoseBins | None = getattr(model, "bins", None)
        self.seed = seed
        self.model_type = "flow6d" if self.bins is not None else "regression"
        # The symmetry hypotheses are compared under: the category's order with everything in
        # view (a mug counts as asymmetric, since its handle may show).
        self.symmetry = symmetry_order(self.config.category, True)

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, category: str | None = None,
                        device: str | torch.device = "cpu", seed: int = 0) -> "Flow6DEstimator":
        """Load a checkpoint (refusing another category or format version) and wrap it."""
        loaded = ckpt_io.load(path, category=category, device="cpu")
        return cls(loaded.model, device, seed)

    def set_preprocessing(self, **fields: float) -> None:
        """Change how clouds are cleaned before the network sees them, without retraining:
        `support_margin` and `outlier_factor` (`EncoderConfig`). The model's weights and every
        other field stay; the checkpoint on disk is untouched."""
        check_preprocessing_fields(fields)
        encoder = dataclasses.replace(self.config.encoder, **fields)
        self.config = dataclasses.replace(self.config, encoder=encoder)  # type: ignore[type-var]

    def set_sampler_steps(self, dfm: int | None = None, cfm: int | None = None) -> None:
        """Run Flow6D's samplers with fewer (or more) steps than the checkpoint's, without
        retraining (`Flow6D.set_sampler_steps`; the paper runs 10 and 10). Tracking refines on a
        grid of its own (`TrackingConfig.flow_steps`), which this leaves alone."""
        if self.bins is None:
            raise ValueError("sampler steps need a Flow6D checkpoint; this one is a regression baseline.")
        self.model.set_sampler_steps(dfm, cfm)  # type: ignore[operator]
        steps = self.model.config  # type: ignore[attr-defined]
        self.config = dataclasses.replace(self.config, dfm=steps.dfm, cfm=steps.cfm)  # type: ignore[type-var]

    @property
    def sampler_steps(self) -> tuple[int, int] | None:
        """(DFM, CFM) steps of a Flow6D checkpoint; None for a regression baseline."""
        return None if self.bins is None else self.model.sampler_steps  # type: ignore[return-value]

    @property
    def category(self) -> str:
        return self.config.category

    @property
    def tracking_prior_dims(self) -> str:
        """Where this checkpoint's tracked views take their prior's bins ("rotation" or "pose",
        `Flow6DConfig.tracking_prior_dims`; a regression baseline, which cannot track, says "rotation")."""
        return getattr(self.config, "tracking_prior_dims", "rotation")

    @property
    def frame(self) -> str:
        return self.config.frame

    def estimate(self, points: np.ndarray | Sequence[np.ndarray], T_world_cam: np.ndarray | None = None,
                 top_n: int | None = None, stage1_only: bool = False, return_trace: bool = False,
                 seed: int | None = None, hypotheses: int | None = None) -> PoseEstimate:
        """Estimate every part's pose (and, for articulated categories, every joint's parameters).

        Articulated categories: part 0 is the root from the two-stage pipeline; child parts come
        from the joint head's axis, origin and state composed along the category's kinematic tree
        (perception/joints.py); `timings_ms["joints"]` is that step.

        Several hypotheses per cloud (`hypotheses` > 1): the cloud is resampled to the encoder's
        point budget that many times, each resampling goes through the model as its own batch row
        (for Flow6D with its own DFM chain and mixture draw), and the root poses are pooled by
        `perception.hypotheses.pool_hypotheses` in the camera frame. Child parts and joints are
        the medoid row's, moved rigidly with the root's pooling correction; bins, top-N, centroid
        and trace are the medoid row's; extents are the inliers' mean.

        Args:
            points: (N, 3) or (B, N, 3) array, or a list of (N_i, 3) arrays; camera frame, metres.
            T_world_cam: (4, 4) or (B, 4, 4) camera extrinsics (world z up); required by
                gravity-frame models.
            top_n: stage-1 bins kept per dimension (default: the model's).
            stage1_only: return the anchor bin centres (no CFM refinement).
            return_trace: attach the DFM bin distributions and CFM trajectory.
            seed: seed of the resampling and sampler RNGs (default: the estimator's).
            hypotheses: resampled runs pooled per cloud (default: the checkpoint's
                `hypotheses.num`; 1 is one run, as in the paper).
        Raises:
            ValueError: empty, too small, non-finite or degenerate (one point, one line) clouds,
                clouds whose size is off by an order of magnitude for the category (millimetres,
                centimetres), bad shapes, missing T_world_cam.
        """
        t0 = time.perf_counter()
        H = self._hypotheses(hypotheses)
        if top_n is not None and self.bins is not None and not 1 <= top_n <= self.bins.num_bins:
            raise ValueError(f"top_n must be in 1..{self.bins.num_bins}. Got {top_n}.")
        seed = self.seed if seed is None else seed
        B, batch_np, batch = self._prepare(points, T_world_cam, H, np.random.default_rng(seed))
        t_pre = (time.perf_counter() - t0) * 1e3

        gen = torch.Generator(device=self.device).manual_seed(seed)
        # Pooling too: its many small tensor operations cost less without autograd's bookkeeping.
        with torch.inference_mode():
            pred = self.model.predict(batch, top_n_bins=top_n, stage1_only=stage1_only, generator=gen,
                                      return_trace=return_trace)  # type: ignore[operator]
            return self._to_estimate(pred, batch_np, B, H, t0, t_pre, return_trace)

    def refine(self, points: np.ndarray | Sequence[np.ndarray], T_world_cam: np.ndarray | None,
               T_cam_prior: np.ndarray, start_step: int, seed: int | None = None,
               steps: int | None = None) -> PoseEstimate:
        """The continuous stage alone, from a prior root pose per cloud (`Flow6D.refine`): what
        `perception.tracking` runs for consecutive views of one object.

        Args:
            points, T_world_cam: as for `estimate` (one resampling per cloud: no pooling).
            T_cam_prior: (4, 4) or (B, 4, 4) root-part poses in this view's camera frame.
            start_step: the ODE grid step the prior enters at (0 runs the whole flow).
            steps: that grid's steps (None: the CFM sampler's, `sampler_steps[1]`).
            seed: seed of the resampling (the flow itself is deterministic).
        Returns a PoseEstimate with `hypotheses` 1 and no bins (`diagnostics.top_bins` etc. None).
        A symmetric object's root comes back in the prior's member of its symmetry family, and
        does not depend on which member the prior is (docs/speed.md, "What a refinement does to
        a prior").
        """
        if self.bins is None:
            raise ValueError("refining from a prior needs a Flow6D checkpoint; this one is a regression baseline.")
        t0 = time.perf_counter()
        B, batch_np, batch = self._prepare(points, T_world_cam, 1, np.random.default_rng(self.seed if seed is None else seed))
        R_prior, t_prior, S = self._prior_in_work_frame(T_cam_prior, batch_np, B, 1)
        t_pre = (time.perf_counter() - t0) * 1e3
        with torch.inference_mode():
            pred = self.model.refine(batch, torch.from_numpy(R_prior), torch.from_numpy(t_prior),  # type: ignore[operator]
                                     start_step=start_step, steps=steps)
            est = self._to_estimate(pred, batch_np, B, 1, t0, t_pre, False)
        if S is not None:  # est.R is this call's own array
            est.R[:, 0] = est.R[:, 0] @ np.swapaxes(S, -1, -2)
        return est

    def estimate_from_prior(self, points: np.ndarray | Sequence[np.ndarray], T_world_cam: np.ndarray | None,
                            T_cam_prior: np.ndarray, seed: int | None = None, hypotheses: int | None = None,
                            dims: str = "pose", dfm_steps: int | None = None,
                            steps: int | None = None, return_trace: bool = False) -> PoseEstimate:
        """`estimate` with the discrete stage's output replaced by a prior root pose per cloud: its
        bins, with probability 1, are each hypothesis' stage-1 posterior (`Flow6D.predict`'s
        `prior_probs`) in the dimensions `dims` names, and the mixture draw, the continuous stage
        and the pooling run as in a cold start. What `perception.tracking`'s anchor mode runs for
        consecutive views of one object.

        Args:
            points, T_world_cam, seed, hypotheses: as for `estimate`.
            T_cam_prior: (4, 4) or (B, 4, 4) root-part poses in this view's camera frame.
            dims: "pose": the prior's bins replace the discrete stage in all six dimensions (no
                DFM run); "rotation": in the three angles, the DFM (`dfm_steps` steps, None: the
                checkpoint's) still giving the translation's.
            steps: the continuous stage's Euler steps (None: the CFM sampler's).
            return_trace: as for `estimate`, where a DFM runs ("rotation"): its own trajectory,
                whose angles the prior's bins then replace, and the CFM's.
        Returns a PoseEstimate as `estimate`'s; `diagnostics.top_bins` are the prior's bins in
        the dimensions it replaced. A symmetric object's root comes back in the
        prior's member of its symmetry family, as from `refine`.
        """
        if dims not in PRIOR_DIMS:
            raise ValueError(f"dims must be one of {sorted(PRIOR_DIMS)}. Got {dims!r}.")
        if self.bins is None:
            raise ValueError("estimating from a prior needs a Flow6D checkpoint; this one is a regression baseline.")
        t0 = time.perf_counter()
        H = self._hypotheses(hypotheses)
        seed = self.seed if seed is None else seed
        B, batch_np, batch = self._prepare(points, T_world_cam, H, np.random.default_rng(seed))
        R_prior, t_prior, S = self._prior_in_work_frame(T_cam_prior, batch_np, B, H)
        bins = self.bins.encode(matrix_to_euler(torch.from_numpy(R_prior)), torch.from_numpy(t_prior))
        probs = torch.nn.functional.one_hot(bins, self.bins.num_bins).float()  # the prior's bin, p = 1
        t_pre = (time.perf_counter() - t0) * 1e3
        gen = torch.Generator(device=self.device).manual_seed(seed)
        with torch.inference_mode():
            pred = self.model.predict(batch, generator=gen, prior_probs=probs, prior_dims=PRIOR_DIMS[dims],  # type: ignore[operator]
                                      dfm_steps=dfm_steps, cfm_steps=steps, return_trace=return_trace)
            est = self._to_estimate(pred, batch_np, B, H, t0, t_pre, return_trace)
        if S is not None:  # est.R is this call's own array
            est.R[:, 0] = est.R[:, 0] @ np.swapaxes(S[::H], -1, -2)
        return est

    def _hypotheses(self, hypotheses: int | None) -> int:
        """Resampled runs pooled per cloud: `hypotheses`, or the checkpoint's when None."""
        H = self.config.hypotheses.num if hypotheses is None else int(hypotheses)
        if H < 1:
            raise ValueError(f"hypotheses must be >= 1. Got {hypotheses}.")
        return H

    def _prior_in_work_frame(self, T_cam_prior: np.ndarray, batch_np: dict[str, np.ndarray], B: int,
                             H: int) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """(4, 4) or (B, 4, 4) camera-frame root priors -> their rotations (B H, 3, 3) and
        translations (B H, 3) in each row's working frame, relative to its centroid, and the
        symmetries S (B H, 3, 3) that turn them into the canonical member (None without symmetry).

        A symmetric object's prior enters as the member of its family that training anchors are
        (the canonical member in the row's working frame); the result goes back to the prior's
        member as R S^T, S being a symmetry of the object.
        """
        T_prior = np.asarray(T_cam_prior, dtype=np.float64)
        if T_prior.shape == (4, 4):
            T_prior = np.broadcast_to(T_prior, (B, 4, 4))
        if T_prior.shape != (B, 4, 4) or not np.all(np.isfinite(T_prior)):
            raise ValueError(f"T_cam_prior must be finite, (4, 4) or (B, 4, 4) with B = {B}. Got shape {T_prior.shape}.")
        T_prior = np.repeat(T_prior, H, axis=0)
        R_wc, c = batch_np["R_work_cam"], batch_np["centroid"]
        R_prior = R_wc @ T_prior[:, :3, :3]
        t_prior = (R_wc @ (T_prior[:, :3, 3] - c)[..., None])[..., 0]
        if self.symmetry == 1:
            return R_prior, t_prior, None
        R_canon = canonical_symmetric_rotation(torch.from_numpy(R_prior), torch.from_numpy(symmetry_reference(self.frame)),
                                               self.symmetry, up=torch.from_numpy(flip_reference(self.frame))).numpy()
        return R_canon, t_prior, np.swapaxes(R_prior, -1, -2) @ R_canon

    def _prepare(self, points: np.ndarray | Sequence[np.ndarray], T_world_cam: np.ndarray | None, H: int,
                 rng: np.random.Generator) -> tuple[int, dict[str, np.ndarray], dict[str, torch.Tensor]]:
        """Checked clouds -> (B, the prepared numpy batch, the same as tensors); row b * H + h is
        hypothesis h of cloud b."""
        clouds = _as_clouds(points)
        for cloud in clouds:
            check_extent(cloud, self.config.category)
        B = len(clouds)
        Tw = None if T_world_cam is None else np.asarray(T_world_cam, dtype=np.float64)
        if Tw is not None:
            if Tw.shape == (4, 4):
                Tw = np.broadcast_to(Tw, (B, 4, 4))
            if Tw.shape != (B, 4, 4):
                raise ValueError(f"T_world_cam must be (4, 4) or (B, 4, 4) with B = {B}. Got {Tw.shape}.")
            if not np.all(np.isfinite(Tw)):
                raise ValueError("T_world_cam contains NaN or infinite values.")
        if self.frame == "gravity" and Tw is None:
            raise ValueError("this model works in the gravity-aligned frame: pass T_world_cam (camera extrinsics).")
        R_wc_all = work_rotation(self.frame, Tw)  # (B, 3, 3), or (3, 3) for the camera frame without extrinsics
        # The grouping draws nothing from rng: it runs on the threads torch may use, each row's
        # while the next row is prepared.
        cfg = self.config.encoder

        def rows_of(i: int, cloud: np.ndarray) -> Iterator[dict[str, np.ndarray]]:
            T = None if Tw is None else Tw[i]
            base = supported_points(cloud, T, cfg, checked=True)  # once per cloud, not per hypothesis
            R_wc = R_wc_all if R_wc_all.ndim == 2 else R_wc_all[i]
            for _ in range(H):
                yield sample_supported(base, T, self.frame, cfg, rng, R_work_cam=R_wc)

        # A lone row has nothing to overlap its grouping with: it is grouped on this thread.
        threads = torch.get_num_threads() if B * H > 1 else 1
        rows = group_rows((row for i, c in enumerate(clouds) for row in rows_of(i, c)), cfg, threads)
        batch_np = {k: np.stack([r[k] for r in rows]) for k in rows[0]}
        return B, batch_np, to_torch(batch_np, self.device)

    def _to_estimate(self, pred, batch_np: dict[str, np.ndarray], B: int, H: int, t0: float, t_pre: float,
                     return_trace: bool) -> PoseEstimate:
        """A working-frame `Prediction` over B * H rows -> the camera-frame PoseEstimate of B clouds
        (hypotheses pooled when H > 1)."""
        t_pool = time.perf_counter()
        R_wc = batch_np["R_work_cam"]  # (B H, 3, 3)
        c = batch_np["centroid"]  # (B H, 3)
        R_cw = np.swapaxes(R_wc, -1, -2)[:, None]
        R = R_cw @ pred.R.cpu().numpy()
        t = (R_cw @ pred.t.cpu().numpy()[..., None])[..., 0] + c[:, None]
        extents = pred.extents.cpu().numpy().astype(np.float64)
        J = self.config.num_joints
        joint_type: tuple[str, ...] = ()
        axis, origin, state = np.zeros((B * H, J, 3)), np.zeros((B * H, J, 3)), np.zeros((B * H, J))
        if pred.joint_axis is not None and pred.joint_origin is not None and pred.joint_state is not None:
            joint_type = self.model.tree.types  # type: ignore[attr-defined]
            axis = (R_cw @ pred.joint_axis.cpu().numpy()[..., None])[..., 0]
            origin = (R_cw @ pred.joint_origin.cpu().numpy()[..., None])[..., 0] + c[:, None]
            state = pred.joint_state.cpu().numpy()
        pick = np.arange(B) * H  # each cloud's medoid row
        if H > 1:
            pooled = pool_hypotheses(torch.from_numpy(R[:, 0].reshape(B, H, 3, 3)), torch.from_numpy(t[:, 0].reshape(B, H, 3)),
                                     self.symmetry, math.radians(self.config.hypotheses.rot_tol_deg),
                                     self.config.hypotheses.trans_tol_m)
            pick = pick + pooled.medoid.numpy()
            w = pooled.inliers.numpy().astype(np.float64)
            extents = (extents.reshape(B, H, *extents.shape[1:]) * w[:, :, None, None]).sum(1) / w.sum(1)[:, None, None]
            # The rigid correction that takes the medoid row's root to the pooled root, for every part and joint.
            dR = pooled.R.numpy() @ np.swapaxes(R[pick, 0], -1, -2)  # (B, 3, 3)
            dt = pooled.t.numpy() - (dR @ t[pick, 0, :, None])[..., 0]
            R = dR[:, None] @ R[pick]
            t = (dR[:, None] @ t[pick][..., None])[..., 0] + dt[:, None]
            axis = (dR[:, None] @ axis[pick][..., None])[..., 0]
            origin = (dR[:, None] @ origin[pick][..., None])[..., 0] + dt[:, None]
            state = state[pick]
        timings = {"preprocess": t_pre, **pred.timings_ms, "pool": (time.perf_counter() - t_pool) * 1e3}
        timings["total"] = (time.perf_counter() - t0) * 1e3
        trace = None
        if return_trace and pred.dfm_trace is not None and self.bins is not None:
            tr = pred.dfm_trace
            trace = EstimateTrace(
                dfm_times=tr.times.cpu().numpy(),
                dfm_states=tr.states.transpose(0, 1).cpu().numpy()[pick],
                dfm_probs=tr.probs.transpose(0, 1).cpu().numpy()[pick],
                cfm_states=None if pred.cfm_trace is None else pred.cfm_trace.transpose(0, 1).cpu().numpy()[pick],
                bin_centers=self.bins.all_centers().numpy(),
                bins=self.bins,
            )

        def _rows(x: torch.Tensor | None) -> np.ndarray | None:
            return None if x is None else x.cpu().numpy()[pick]

        diagnostics = EstimateDiagnostics(frame=self.frame, R_work_cam=R_wc[pick], centroid=c[pick],
                                          top_bins=_rows(pred.top_idx), top_probs=_rows(pred.top_p),
                                          anchor_bins=_rows(pred.bins), trace=trace)
        return PoseEstimate(R=R, t=t, extents=extents, joint_type=joint_type, joint_axis=axis, joint_origin=origin,
                            joint_state=state, timings_ms=timings, hypotheses=H, diagnostics=diagnostics)


def _resolve_device(device: str | torch.device) -> torch.device:
    d = torch.device(device)
    if d.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {device!r} was asked for but CUDA is not available.")
    if d.type not in ("cpu", "cuda"):
        raise ValueError(f"device must be 'cpu' or 'cuda[:i]'. Got {device!r}.")
    return d


def _as_clouds(points: np.ndarray | Sequence[np.ndarray]) -> list[np.ndarray]:
    if isinstance(points, torch.Tensor):
        points = points.detach().cpu().numpy()
    if isinstance(points, np.ndarray):
        if points.ndim == 2:
            return [check_points(points)]
        if points.ndim == 3:
            if points.shape[0] == 0:
                raise ValueError("the batch is empty: no clouds to estimate.")
            return [check_points(p) for p in points]
        raise ValueError(f"points must have shape (N, 3) or (B, N, 3). Got {tuple(points.shape)}.")
    clouds = [check_points(np.asarray(p)) for p in points]
    if not clouds:
        raise ValueError("the batch is empty: no clouds to estimate.")
    return clouds
