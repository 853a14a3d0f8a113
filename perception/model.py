"""Flow6D: encoder -> DFM over 6 x K bins -> anchor + top-N -> canonicalize -> CFM residual -> pose.

`compute_loss(batch)` trains all heads jointly; `predict(batch)` runs inference on a prepared
batch (see `processor.prepare_cloud`) and returns working-frame poses; `estimator.py` wraps it
with input checks, frame conversion and timings.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from perception.bins import PoseBins
from perception.cfm import (ConditionedVelocity, EulerODESolver, OTPath, ResidualScale, VelocityHead, cfm_loss, noise_probs,
                            pose_to_residual, residual_to_pose, sample_mixture, top_n)
from perception.config import Flow6DConfig
from perception.dfm import (ConditionedDFM, DFMHead, DiscreteEulerSampler, DiscreteTrace, MixturePath, PolynomialSchedule,
                            expected_index_mse, generalized_kl, posterior_cross_entropy)
from perception.encoder import PointNet2Encoder, mlp
from perception.geometry import canonical_symmetric_rotation, euler_to_matrix, matrix_to_euler
from perception.joints import JointHead, KinematicTree, joint_loss, perturb_pose, place
from sim.categories import get_category

GROUP_KEYS = ("idx1", "nbr1", "idx2", "nbr2")


@dataclass
class Prediction:
    """Working-frame output of a model on one prepared batch (translations relative to the centroid).

    Attributes:
        R: (B, P, 3, 3) float64; t: (B, P, 3) float64; extents: (B, P, 3) float32.
        bins: (B, 6) long anchor bins; top_idx, top_p: (B, 6, N) top-N bins and probabilities.
        R_anchor, t_anchor: (B, 3, 3), (B, 3) the anchor pose (bin centres).
        timings_ms: encoder / dfm / cfm / joints stage times for the whole batch.
        dfm_trace, cfm_trace: optional sampler traces (see `DiscreteTrace`; cfm: (S + 1, B, 6) states).
        joint_axis, joint_origin: (B, J, 3) float64 working frame (origin relative to the centroid);
            joint_state: (B, J). None for rigid categories.
    """

    R: Tensor
    t: Tensor
    extents: Tensor
    bins: Tensor | None = None
    top_idx: Tensor | None = None
    top_p: Tensor | None = None
    R_anchor: Tensor | None = None
    t_anchor: Tensor | None = None
    timings_ms: dict[str, float] = field(default_factory=dict)
    dfm_trace: DiscreteTrace | None = None
    cfm_trace: Tensor | None = None
    joint_axis: Tensor | None = None
    joint_origin: Tensor | None = None
    joint_state: Tensor | None = None


class _Timer:
    def __init__(self, device: torch.device):
        self.cuda = device.type == "cuda"
        self.t = time.perf_counter()

    def lap(self) -> float:
        if self.cuda:
            torch.cuda.synchronize()
        now = time.perf_counter()
        dt, self.t = (now - self.t) * 1e3, now
        return dt


def check_articulation(config) -> KinematicTree | None:
    """The category's kinematic tree when the config is articulated (None for rigid), checked against it."""
    spec = get_category(config.category)
    if config.num_joints == 0 and spec.num_joints == 0:
        return None
    if config.num_joints != spec.num_joints or config.num_parts != spec.num_parts:
        raise ValueError(f"category {config.category!r} has {spec.num_parts} parts and {spec.num_joints} joints; "
                         f"the config says {config.num_parts} and {config.num_joints}.")
    return KinematicTree.from_category(config.category)


def check_batch_points(points: Tensor, num_points: int) -> None:
    """A prepared batch must hold exactly the encoder's point budget per cloud."""
    if points.dim() != 3 or points.shape[-1] != 3:
        raise ValueError(f"prepared points must have shape (B, N, 3). Got {tuple(points.shape)}.")
    if points.shape[1] != num_points:
        raise ValueError(f"this model takes {num_points} points per cloud (its category's budget). Got {points.shape[1]}; "
                         "prepare clouds with perception.processor.prepare_cloud, which resamples.")


def canonicalize(points: Tensor, R_a: Tensor, T_a: Tensor) -> Tensor:
    """P_inv = R_a^T (P - T_a) for row-vector clouds: (B, N, 3), (B, 3, 3), (B, 3) -> (B, N, 3)."""
    return ((points.double() - T_a.unsqueeze(1)) @ R_a).to(points.dtype)


class Flow6D(nn.Module):
    """The two-stage estimator of one category; for articulated ones a joint head places the child parts."""

    def __init__(self, config: Flow6DConfig, bins: PoseBins):
        super().__init__()
        self.tree = check_articulation(config)
        if bins.num_bins != config.num_bins:
            raise ValueError(f"bins have K = {bins.num_bins} but the config says {config.num_bins}.")
        self.config, self.bins = config, bins
        self.scale = ResidualScale.from_bins(bins, config.cfm.trans_scale_bins)
        c = config
        self.encoder = PointNet2Encoder(c.encoder)
        F_dim = self.encoder.out_dim
        self.dfm = DFMHead(F_dim, c.num_bins, c.dfm.hidden, c.dfm.num_layers, c.dfm.bin_embedding, c.dfm.time_embedding)
        self.schedule = PolynomialSchedule(c.dfm.kappa_power)
        self.path = MixturePath(self.schedule)
        self.sampler = DiscreteEulerSampler(self.schedule, c.dfm.step_size)
        self.cfm_encoder = self.encoder if c.cfm.share_encoder else PointNet2Encoder(c.encoder)
        self.velocity = VelocityHead(F_dim, c.cfm.hidden, c.cfm.num_layers, c.cfm.time_embedding)
        self.ot_path = OTPath(c.cfm.sigma_min)
        self.ode = EulerODESolver(c.cfm.step_size)
        self.size_head = mlp(F_dim, 256, 3 * c.num_parts, 2)
        # Articulated: reads the canonical-cloud encoder (cfm_encoder) on the root-canonicalized cloud.
        self.joint_head = None if self.tree is None else JointHead(F_dim, self.tree, c.joints, c.encoder.point_scale)

    def set_sampler_steps(self, dfm: int | None = None, cfm: int | None = None) -> None:
        """Run the samplers with `dfm` DFM and `cfm` CFM steps (the paper: 10 and 10) from now on,
        without retraining; None keeps a stage's count. The config follows, so a checkpoint saved
        afterwards records the counts it was run with. Training draws its anchors with
        `cfm.anchor_steps`, which this leaves alone."""
        for name, n in (("dfm", dfm), ("cfm", cfm)):
            if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 1):
                raise ValueError(f"{name} sampler steps must be an integer >= 1. Got {n!r}.")
        c = self.config
        if dfm is not None:
            c = dataclasses.replace(c, dfm=dataclasses.replace(c.dfm, step_size=1.0 / dfm))
            self.sampler = DiscreteEulerSampler(self.schedule, c.dfm.step_size)
        if cfm is not None:
            c = dataclasses.replace(c, cfm=dataclasses.replace(c.cfm, step_size=1.0 / cfm))
            self.ode = EulerODESolver(c.cfm.step_size)
        self.config = c

    @property
    def sampler_steps(self) -> tuple[int, int]:
        """(DFM steps, CFM steps) the samplers run."""
        return len(self.sampler.time_grid()) - 1, len(self.ode.grid()) - 1

    # -- pieces ---------------------------------------------------------------------------------
    def _groups(self, batch: dict[str, Tensor]) -> list[Tensor]:
        return [batch[k] for k in GROUP_KEYS]

    def target_bins(self, R: Tensor, t: Tensor) -> Tensor:
        """Root pose (B, 3, 3), (B, 3) -> (B, 6) target bins."""
        return self.bins.encode(matrix_to_euler(R), t)

    def anchor_pose(self, bins_idx: Tensor) -> tuple[Tensor, Tensor]:
        """(B, 6) bins -> bin-centre pose R_a (B, 3, 3), T_a (B, 3) float64."""
        c = self.bins.centers(bins_idx)
        return euler_to_matrix(c[:, :3]), c[:, 3:]

    def _hypothesis_residual(self, R_a: Tensor, T_a: Tensor, top_idx: Tensor, top_p: Tensor,
                             generator: torch.Generator | None) -> Tensor:
        """r0 ~ anchor-probs mixture, mapped into the anchor frame: (B, 6) scaled residual."""
        v = sample_mixture(self.bins, top_idx, top_p, self.config.cfm.sigma_bins, generator)
        return pose_to_residual(R_a, T_a, euler_to_matrix(v[:, :3]), v[:, 3:], self.scale)

    def _stage1_probs(self, s) -> Tensor:
        """p(b | P) (B, 6, K) from a sampler run, as `dfm.topn_from` says."""
        src = self.config.dfm.topn_from
        return s.probs if src == "final" else (s.first_probs if src == "first" else s.mean_probs)

    def _bin_offset(self, a: Tensor, b: Tensor) -> Tensor:
        """(B, 6) x2 bins -> (B, 6) |a - b| in bins, circular for periodic dimensions."""
        d = (a - b).abs()
        per = torch.tensor(self.bins.periodic, device=a.device)
        return torch.where(per, torch.minimum(d, self.config.num_bins - d), d)

    def _size(self, feat: Tensor) -> Tensor:
        """Canonical-cloud features -> (B, P, 3) extents in metres (head works in scaled units)."""
        out = self.size_head(feat) / self.config.encoder.point_scale
        return out.view(feat.shape[0], self.config.num_parts, 3)

    def _velocity(self, g: Tensor, z: Tensor, t: Tensor) -> Tensor:
        """The CFM velocity field at (z, t) on canonical-cloud features g: (B, 6)."""
        out = self.velocity(g, z, t)
        if self.config.cfm.predict == "velocity":
            return out
        return self.ot_path.velocity_from_endpoint(self._endpoint(out, z), z, t)

    def _endpoint(self, out: Tensor, z: Tensor) -> Tensor:
        """The network's endpoint estimate z1_hat (B, 6) from its output at state z (endpoint outputs)."""
        return out + z if self.config.cfm.predict == "endpoint-offset" else out

    def symmetric_target(self, R_gt: Tensor, R_a: Tensor, T_a: Tensor, z0: Tensor, order: Tensor) -> Tensor:
        """The member of each true rotation's symmetry family the flow should reach: (B, 3, 3).

        The canonical cloud cannot show a rotation about the symmetry axis, so the target is the
        member nearest the flow's start z0 (`cfm.symmetric_target = "hypothesis"`: nothing about
        the axis to transport) or nearest the anchor ("anchor"). Order 1 returns R_gt.
        """
        R_ref = R_a
        if self.config.cfm.symmetric_target == "hypothesis":
            R_ref, _ = residual_to_pose(R_a, T_a, z0, self.scale)
        return canonical_symmetric_rotation(R_gt, R_ref[:, :, 0], order, up=R_ref[:, :, 2])

    # -- training -------------------------------------------------------------------------------
    def compute_loss(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, float]]:
        """Joint loss of both stages and the size head.

        Args:
            batch: prepared tensors: points (B, N, 3), grouping indices, R (B, P, 3, 3), t (B, P, 3),
                extents (B, P, 3), symmetry (B,) orders (see `processor.symmetry_order`).
        Returns:
            (scalar loss, info dict of floats).
        """
        c = self.config
        points, groups = batch["points"], self._groups(batch)
        check_batch_points(points, c.encoder.num_points)
        R_gt, T_gt = batch["R"][:, 0], batch["t"][:, 0]
        B, dev = points.shape[0], points.device
        x1 = self.target_bins(R_gt, T_gt)

        feat = self.encoder(points, *groups)
        # Stage 1: one point on the mixture path per sample.
        t = torch.rand(B, device=dev) * (1 - c.dfm.t_eps)
        x0 = torch.randint(0, c.num_bins, x1.shape, device=dev)
        x_t = self.path.sample(x0, x1, t)
        logits = self.dfm(feat, x_t, t)
        gkl = generalized_kl(logits, x1, x_t, t, self.schedule).mean()
        ce = posterior_cross_entropy(logits, x1).mean()
        mse = expected_index_mse(logits, x1, c.dfm.mse_normalize, c.dfm.mse_form).mean()
        loss_dfm = c.dfm.mse_weight * mse
        if "gkl" in c.dfm.loss:
            loss_dfm = loss_dfm + c.dfm.kl_weight * gkl
        if "ce" in c.dfm.loss:
            loss_dfm = loss_dfm + c.dfm.ce_weight * ce
        info = {"gkl": gkl.item(), "ce": ce.item(), "mse": mse.item(),
                "bin_acc": (logits.argmax(-1) == x1).float().mean().item()}
        loss = loss_dfm

        if c.cfm.enabled or c.size_weight > 0:
            # Anchors as stage 1 leaves them: its own top-N (no gradient), or a calibrated stand-in.
            with torch.no_grad():
                probs = noise_probs(self.bins, x1, c.cfm.noise_bins)
                if c.cfm.anchor_source == "model":
                    sampler = DiscreteEulerSampler(self.schedule, 1.0 / c.cfm.anchor_steps)
                    feat_d = feat.detach()
                    s = sampler.sample(lambda x, tt: self.dfm(feat_d, x, tt),
                                       torch.randint(0, c.num_bins, x1.shape, device=dev))
                    model_probs = self._stage1_probs(s)
                    if c.cfm.max_residual_bins > 0:
                        # Rotation only: a flip is what stage 2 cannot undo; translation bins are
                        # sub-millimetre, so a few bins off there is ordinary and fixable.
                        off = self._bin_offset(model_probs.argmax(-1), x1)[:, :3].amax(-1)
                        keep = off <= c.cfm.max_residual_bins
                        info["anchor_from_model"] = keep.float().mean().item()
                        probs = torch.where(keep.view(-1, 1, 1), model_probs, probs)
                    else:
                        probs = model_probs
                top_idx, top_p = top_n(probs, c.cfm.top_n)
                R_a, T_a = self.anchor_pose(top_idx[..., 0])
                z0 = self._hypothesis_residual(R_a, T_a, top_idx, top_p, None)
                R_tgt = self.symmetric_target(R_gt, R_a, T_a, z0, batch["symmetry"])
                z1 = pose_to_residual(R_a, T_a, R_tgt, T_gt, self.scale)
                info["anchor_in_topn"] = (top_idx == x1.unsqueeze(-1)).any(-1).all(-1).float().mean().item()
                info["z1_abs"] = z1.abs().mean().item()
            g = self.cfm_encoder(canonicalize(points, R_a, T_a), *groups)
            if c.cfm.enabled:
                tc = torch.rand(B, device=dev)
                z1c = z1.float().clamp(-50, 50)
                z_t, u = self.ot_path.sample(z0.float(), z1c, tc)
                out = self.velocity(g, z_t, tc)
                if c.cfm.predict == "velocity":
                    l_cfm = cfm_loss(out, u).mean()
                else:
                    l_cfm = cfm_loss(self._endpoint(out, z_t), z1c).mean()
                loss = loss + c.cfm_weight * l_cfm
                info["cfm"] = l_cfm.item()
            size = self._size(g)
            l_size = F.smooth_l1_loss(size * c.encoder.point_scale, batch["extents"] * c.encoder.point_scale)
            loss = loss + c.size_weight * l_size
            info["size"] = l_size.item()
        if self.joint_head is not None:
            # Canonicalize by the true root pose, perturbed about as much as stages 1 + 2 miss it,
            # so the head learns root-frame joints from clouds that are nearly, not exactly, canonical.
            R_c, T_c = perturb_pose(R_gt, T_gt, c.joints.rot_noise_deg, c.joints.trans_noise_m)
            g_j = self.cfm_encoder(canonicalize(points, R_c, T_c), *groups)
            l_j, info_j = joint_loss(self.joint_head, self.joint_head(g_j), batch, c.joints)
            loss = loss + c.joint_weight * l_j
            info.update(info_j)
        info["loss"] = loss.item()
        return loss, info

    # -- inference ------------------------------------------------------------------------------
    @torch.no_grad()
    def predict(self, batch: dict[str, Tensor], top_n_bins: int | None = None, stage1_only: bool = False,
                generator: torch.Generator | None = None, return_trace: bool = False,
                prior_probs: Tensor | None = None, prior_dims: Tensor | None = None,
                dfm_steps: int | None = None, cfm_steps: int | None = None) -> Prediction:
        """Estimate root poses (working frame, relative to the centroid) for a prepared batch.

        Tracking gives a stage-1 posterior of its own: `prior_probs` (B, 6, K), the bins of a
        prior pose with probability 1, replaces the DFM's in the dimensions `prior_dims` (6,)
        bool marks (None: all six). Where it replaces all six, the discrete stage and its encoder
        pass are skipped (no `dfm_trace`); the top-N, the anchor, the mixture draw and the
        continuous stage run as after the DFM. `dfm_steps`, `cfm_steps`: the samplers' steps
        (None: the checkpoint's).
        """
        c = self.config
        n = top_n_bins or c.cfm.top_n
        points, groups = batch["points"], self._groups(batch)
        check_batch_points(points, c.encoder.num_points)
        B, dev = points.shape[0], points.device
        timer = _Timer(dev)
        timings: dict[str, float] = {}
        if prior_probs is not None and prior_probs.shape != (B, 6, c.num_bins):
            raise ValueError(f"prior_probs must be (B, 6, K) = ({B}, 6, {c.num_bins}). Got {tuple(prior_probs.shape)}.")
        if prior_probs is not None and (prior_dims is None or bool(prior_dims.all())):
            top_idx, top_p = top_n(prior_probs.to(dev), n)
            dfm_trace = None
            timings["encoder"] = 0.0
        else:
            feat = self.encoder(points, *groups)
            timings["encoder"] = timer.lap()
            x_init = torch.randint(0, c.num_bins, (B, 6), device=dev, generator=generator)
            sampler = self.sampler if dfm_steps is None else DiscreteEulerSampler(self.schedule, 1.0 / dfm_steps)
            # Inference: what every sampler step reuses (the features' and times' first-layer terms) once.
            posterior = ConditionedDFM(self.dfm, feat, sampler.time_grid(dev))
            s = sampler.sample(posterior, x_init, generator, return_trace=return_trace, keep=(c.dfm.topn_from,))
            probs = self._stage1_probs(s)
            if prior_probs is not None:
                probs = torch.where(prior_dims.to(dev).view(1, 6, 1), prior_probs.to(dev, probs.dtype), probs)
            top_idx, top_p = top_n(probs, n)
            dfm_trace = s.trace
        anchor = top_idx[..., 0]
        R_a, T_a = self.anchor_pose(anchor)
        timings["dfm"] = timer.lap()

        g = self.cfm_encoder(canonicalize(points, R_a, T_a), *groups)
        traj = None
        if stage1_only or not c.cfm.enabled:
            R, T = R_a, T_a
        else:
            z0 = self._hypothesis_residual(R_a, T_a, top_idx, top_p, generator).float()
            ode = self.ode if cfm_steps is None else EulerODESolver(1.0 / cfm_steps)
            velocity_field = ConditionedVelocity(self.velocity, g, ode.grid(dev, z0.dtype), self.ot_path, c.cfm.predict)
            z, traj = ode.integrate(velocity_field, z0, return_trace)
            R, T = residual_to_pose(R_a, T_a, z, self.scale)
        size = self._size(g)
        timings["cfm"] = timer.lap()
        return self._with_parts(points, groups, R, T, timer, timings, extents=size, bins=anchor, top_idx=top_idx,
                                top_p=top_p, R_anchor=R_a, t_anchor=T_a, dfm_trace=dfm_trace, cfm_trace=traj)

    @torch.no_grad()
    def refine(self, batch: dict[str, Tensor], R_prior: Tensor, T_prior: Tensor, start_step: int,
               return_trace: bool = False, steps: int | None = None) -> Prediction:
        """Tracking: the continuous stage alone, started from a prior pose instead of the DFM's anchor.

        The cloud is canonicalized by the prior (R_prior (B, 3, 3), T_prior (B, 3): working frame,
        relative to the centroid, as `predict` returns poses) and the residual ODE runs from
        z = 0 at grid step `start_step` to t = 1: the prior is taken as the point the flow has
        reached by then, on a grid of `steps` steps (None: the sampler's, `cfm.step_size`). No
        randomness: the same cloud and prior give the same pose. Child parts and joints follow from
        the refined root as in `predict`; `bins` and `top_*` are None.
        """
        c = self.config
        points, groups = batch["points"], self._groups(batch)
        check_batch_points(points, c.encoder.num_points)
        timer = _Timer(points.device)
        timings: dict[str, float] = {"encoder": 0.0, "dfm": 0.0}
        R_prior = R_prior.to(device=points.device, dtype=torch.float64)
        T_prior = T_prior.to(device=points.device, dtype=torch.float64)
        g = self.cfm_encoder(canonicalize(points, R_prior, T_prior), *groups)
        z0 = torch.zeros(points.shape[0], 6, dtype=points.dtype, device=points.device)
        ode = self.ode if steps is None else EulerODESolver(1.0 / steps)
        velocity_field = ConditionedVelocity(self.velocity, g, ode.grid(points.device, z0.dtype), self.ot_path,
                                             c.cfm.predict)
        z, traj = ode.integrate(velocity_field, z0, return_trace, start_step=start_step)
        R, T = residual_to_pose(R_prior, T_prior, z, self.scale)
        timings["cfm"] = timer.lap()
        return self._with_parts(points, groups, R, T, timer, timings, extents=self._size(g),
                                R_anchor=R_prior, t_anchor=T_prior, cfm_trace=traj)

    def _with_parts(self, points: Tensor, groups: list[Tensor], R: Tensor, T: Tensor, timer: "_Timer",
                    timings: dict[str, float], **fields) -> Prediction:
        """The root pose (B, 3, 3), (B, 3) -> a Prediction with every part (and joint, if any)."""
        R_parts, t_parts = R.unsqueeze(1), T.unsqueeze(1)
        axis = origin = state = None
        if self.joint_head is not None:
            # The root-canonicalized cloud of the final root pose, through the canonical-cloud encoder.
            out = self.joint_head(self.cfm_encoder(canonicalize(points, R, T), *groups))
            R_parts, t_parts, axis, origin = place(self.joint_head, out, R, T)
            state = out.state.double()
        timings["joints"] = timer.lap() if self.joint_head is not None else 0.0
        return Prediction(R=R_parts, t=t_parts, timings_ms=timings, joint_axis=axis, joint_origin=origin,
                          joint_state=state, **fields)
