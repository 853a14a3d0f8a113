"""Baseline: the Flow6D encoder with an MLP head regressing a 6-D rotation, translation and size.

Same data pipeline, frames, symmetric targets and training loop as Flow6D, so the comparison
isolates the two-stage flow heads.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from perception.config import RegressionConfig
from perception.encoder import PointNet2Encoder, mlp
from perception.geometry import rot6d_to_matrix
from perception.model import GROUP_KEYS, Prediction, _Timer


class RegressionModel(nn.Module):
    """Direct regression of the root pose (working frame, relative to the cloud centroid)."""

    def __init__(self, config: RegressionConfig):
        super().__init__()
        if config.num_joints > 0:
            raise ValueError(f"articulated categories (num_joints > 0) are not implemented yet. Got {config.num_joints}.")
        self.config = config
        self.encoder = PointNet2Encoder(config.encoder)
        self.head = mlp(self.encoder.out_dim, config.hidden, 6 + 3 + 3 * config.num_parts, config.num_layers)

    def _forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor, Tensor]:
        feat = self.encoder(batch["points"], *[batch[k] for k in GROUP_KEYS])
        out = self.head(feat)
        # Bias the 6-D output toward identity so early rotations are well-conditioned.
        eye6 = torch.tensor([1.0, 0, 0, 0, 1.0, 0], device=out.device)
        R = rot6d_to_matrix(out[:, :6] + eye6)
        T = out[:, 6:9] * self.config.trans_scale
        size = (out[:, 9:] / self.config.encoder.point_scale).view(-1, self.config.num_parts, 3)
        return R, T, size

    def compute_loss(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, float]]:
        """Frobenius rotation loss + smooth-L1 translation (in trans_scale units) + size."""
        c = self.config
        R, T, size = self._forward(batch)
        R_gt, T_gt = batch["R"][:, 0].float(), batch["t"][:, 0].float()
        l_rot = ((R - R_gt) ** 2).sum((-1, -2)).mean()
        l_t = F.smooth_l1_loss(T / c.trans_scale, T_gt / c.trans_scale)
        l_size = F.smooth_l1_loss(size * c.encoder.point_scale, batch["extents"] * c.encoder.point_scale)
        loss = c.rot_weight * l_rot + c.trans_weight * l_t + c.size_weight * l_size
        return loss, {"loss": loss.item(), "rot": l_rot.item(), "trans": l_t.item(), "size": l_size.item()}

    @torch.no_grad()
    def predict(self, batch: dict[str, Tensor], top_n_bins: int | None = None, stage1_only: bool = False,
                generator: torch.Generator | None = None, return_trace: bool = False) -> Prediction:
        """Same signature as `Flow6D.predict`; bins, top-N and traces are absent."""
        timer = _Timer(batch["points"].device)
        R, T, size = self._forward(batch)
        total = timer.lap()
        return Prediction(R=R.double().unsqueeze(1), t=T.double().unsqueeze(1), extents=size,
                          timings_ms={"encoder": total, "dfm": 0.0, "cfm": 0.0, "joints": 0.0})
