"""Baseline: the Flow6D encoder with an MLP head regressing a 6-D rotation, translation and size.

Same data pipeline, frames, symmetric targets and training loop as Flow6D, so the comparison
isolates the two-stage flow heads. For articulated categories the same joint head (perception/joints.py)
reads this model's features of the observed cloud (there is no canonicalized cloud here) and places
the child parts with the regressed root pose.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from perception.config import RegressionConfig
from perception.encoder import PointNet2Encoder, mlp
from perception.geometry import rot6d_to_matrix
from perception.joints import JointHead, joint_loss, place
from perception.model import GROUP_KEYS, Prediction, _Timer, check_articulation, check_batch_points


class RegressionModel(nn.Module):
    """Direct regression of the root pose (working frame, relative to the cloud centroid)."""

    def __init__(self, config: RegressionConfig):
        super().__init__()
        self.tree = check_articulation(config)
        self.config = config
        self.encoder = PointNet2Encoder(config.encoder)
        self.head = mlp(self.encoder.out_dim, config.hidden, 6 + 3 + 3 * config.num_parts, config.num_layers)
        self.joint_head = None if self.tree is None else JointHead(self.encoder.out_dim, self.tree, config.joints,
                                                                   config.encoder.point_scale)

    def _forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        check_batch_points(batch["points"], self.config.encoder.num_points)
        feat = self.encoder(batch["points"], *[batch[k] for k in GROUP_KEYS])
        out = self.head(feat)
        # Bias the 6-D output toward identity so early rotations are well-conditioned.
        eye6 = torch.tensor([1.0, 0, 0, 0, 1.0, 0], device=out.device)
        R = rot6d_to_matrix(out[:, :6] + eye6)
        T = out[:, 6:9] * self.config.trans_scale
        size = (out[:, 9:] / self.config.encoder.point_scale).view(-1, self.config.num_parts, 3)
        return R, T, size, feat

    def compute_loss(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, float]]:
        """Frobenius rotation loss + smooth-L1 translation (in trans_scale units) + size."""
        c = self.config
        R, T, size, feat = self._forward(batch)
        R_gt, T_gt = batch["R"][:, 0].float(), batch["t"][:, 0].float()
        l_rot = ((R - R_gt) ** 2).sum((-1, -2)).mean()
        l_t = F.smooth_l1_loss(T / c.trans_scale, T_gt / c.trans_scale)
        l_size = F.smooth_l1_loss(size * c.encoder.point_scale, batch["extents"] * c.encoder.point_scale)
        loss = c.rot_weight * l_rot + c.trans_weight * l_t + c.size_weight * l_size
        info = {"rot": l_rot.item(), "trans": l_t.item(), "size": l_size.item()}
        if self.joint_head is not None:
            l_j, info_j = joint_loss(self.joint_head, self.joint_head(feat), batch, c.joints)
            loss = loss + c.joint_weight * l_j
            info.update(info_j)
        return loss, {"loss": loss.item(), **info}

    @torch.no_grad()
    def predict(self, batch: dict[str, Tensor], top_n_bins: int | None = None, stage1_only: bool = False,
                generator: torch.Generator | None = None, return_trace: bool = False) -> Prediction:
        """Same signature as `Flow6D.predict`; bins, top-N and traces are absent."""
        timer = _Timer(batch["points"].device)
        R, T, size, feat = self._forward(batch)
        R, T = R.double(), T.double()
        total = timer.lap()
        R_parts, t_parts = R.unsqueeze(1), T.unsqueeze(1)
        axis = origin = state = None
        if self.joint_head is not None:
            out = self.joint_head(feat)
            R_parts, t_parts, axis, origin = place(self.joint_head, out, R, T)
            state = out.state.double()
        joints_ms = timer.lap() if self.joint_head is not None else 0.0
        return Prediction(R=R_parts, t=t_parts, extents=size, joint_axis=axis, joint_origin=origin, joint_state=state,
                          timings_ms={"encoder": total, "dfm": 0.0, "cfm": 0.0, "joints": joints_ms})
