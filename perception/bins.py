"""Uniform bins over the 6 pose dimensions (roll, pitch, yaw, tx, ty, tz): value <-> index <-> centre.

Where the edges fall matters. Roll and yaw are periodic over 2*pi and pitch spans [-pi/2, pi/2];
with K even, a symmetric range puts 0 (an upright object, a square-on view) exactly on a bin edge,
so every such pose lands half a bin from the nearest centre, a floor on stage-1 error. The angle
grids are therefore shifted by half a bin so that 0 (and, for K divisible by 4, +-90 and 180
degrees) is a bin centre. For pitch (width pi/K, not periodic) this leaves bin 0 starting half a
bin below -pi/2 and the last bin clipping [pi/2 - 3w/2, pi/2]: both are the gimbal boundary bins.

Gimbal lock: near pitch = +-pi/2 only yaw -+ roll is observable, so Euler targets there are
ill-defined. `PoseBins.encode` applies boundary-bin merging (the paper's remedy): a pose whose
pitch falls in the first or last pitch bin is re-expressed with roll = 0 and the whole rotation
about the lock axis moved into yaw, so all poses that look alike get one target. In a
gravity-aligned frame pitch is the object's tilt and stays far from the lock (NOTES.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

# Index of each pose dimension in the 6-vector.
ROLL, PITCH, YAW, TX, TY, TZ = range(6)
DIM_NAMES: tuple[str, ...] = ("roll", "pitch", "yaw", "tx", "ty", "tz")


def _centred_lo(anchor: float, start: float, width: float) -> float:
    """Lowest edge of a grid of `width` bins near `start` that has `anchor` at a bin centre."""
    n = math.floor((anchor - start) / width + 0.5)
    return anchor - width / 2 - n * width


@dataclass
class PoseBins:
    """K uniform bins per pose dimension.

    Attributes:
        num_bins: K.
        lo: (6,) lower edge of bin 0 per dimension.
        width: (6,) bin width per dimension (radians, metres).
        periodic: (6,) whether a dimension wraps (roll, yaw) or clips (pitch, translation).
        merge_gimbal: apply boundary-bin merging near pitch = +-pi/2 in `encode`.
    """

    num_bins: int
    lo: tuple[float, ...]
    width: tuple[float, ...]
    periodic: tuple[bool, ...]
    merge_gimbal: bool = True

    def __post_init__(self) -> None:
        if self.num_bins < 2:
            raise ValueError(f"num_bins must be >= 2. Got {self.num_bins}.")
        if not (len(self.lo) == len(self.width) == len(self.periodic) == 6):
            raise ValueError(f"lo, width, periodic must have 6 entries. Got {len(self.lo)}, {len(self.width)}, {len(self.periodic)}.")
        if min(self.width) <= 0:
            raise ValueError(f"bin widths must be positive. Got {self.width}.")
        self.lo = tuple(float(v) for v in self.lo)
        self.width = tuple(float(v) for v in self.width)
        self.periodic = tuple(bool(v) for v in self.periodic)

    @classmethod
    def create(cls, num_bins: int, trans_lo: "list[float] | Tensor", trans_hi: "list[float] | Tensor",
               merge_gimbal: bool = True) -> "PoseBins":
        """Angle grids with 0 at a bin centre; translation grids spanning [trans_lo, trans_hi]."""
        K = num_bins
        w_circ, w_pitch = 2 * math.pi / K, math.pi / K
        lo_circ = _centred_lo(0.0, -math.pi, w_circ)
        lo_pitch = _centred_lo(0.0, -math.pi / 2, w_pitch)
        tlo = [float(v) for v in trans_lo]
        thi = [float(v) for v in trans_hi]
        if any(h <= l for l, h in zip(tlo, thi)):
            raise ValueError(f"translation range must have hi > lo on every axis. Got lo={tlo}, hi={thi}.")
        tw = [(h - l) / K for l, h in zip(tlo, thi)]
        return cls(
            num_bins=K,
            lo=(lo_circ, lo_pitch, lo_circ, *tlo),
            width=(w_circ, w_pitch, w_circ, *tw),
            periodic=(True, False, True, False, False, False),
            merge_gimbal=merge_gimbal,
        )

    @classmethod
    def from_translations(cls, num_bins: int, translations: Tensor, margin: float = 0.1,
                          merge_gimbal: bool = True) -> "PoseBins":
        """Ranges from training translations (M, 3): [min, max] widened by `margin` of the span."""
        t = torch.as_tensor(translations, dtype=torch.float64)
        lo, hi = t.min(0).values, t.max(0).values
        span = (hi - lo).clamp_min(1e-3)
        return cls.create(num_bins, (lo - margin * span).tolist(), (hi + margin * span).tolist(), merge_gimbal)

    # -- serialisation (plain python, JSON-able, fits `torch.load(weights_only=True)`) --------------
    def to_dict(self) -> dict:
        return {"num_bins": self.num_bins, "lo": list(self.lo), "width": list(self.width),
                "periodic": list(self.periodic), "merge_gimbal": self.merge_gimbal}

    @classmethod
    def from_dict(cls, d: dict) -> "PoseBins":
        return cls(int(d["num_bins"]), tuple(d["lo"]), tuple(d["width"]), tuple(d["periodic"]), bool(d["merge_gimbal"]))

    # -- tensors ------------------------------------------------------------------------------------
    def _t(self, like: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        dtype = like.dtype if like.is_floating_point() else torch.float64
        lo = torch.tensor(self.lo, dtype=dtype, device=like.device)
        w = torch.tensor(self.width, dtype=dtype, device=like.device)
        per = torch.tensor(self.periodic, device=like.device)
        return lo, w, per

    def width_tensor(self, like: Tensor) -> Tensor:
        return self._t(like)[1]

    def to_index(self, values: Tensor) -> Tensor:
        """(..., 6) pose values -> (..., 6) long bin indices (periodic dims wrap, others clip)."""
        lo, w, per = self._t(values)
        raw = torch.floor((values - lo) / w).long()
        K = self.num_bins
        return torch.where(per, torch.remainder(raw, K), raw.clamp(0, K - 1))

    def centers(self, index: Tensor, dtype: torch.dtype = torch.float64) -> Tensor:
        """(..., 6) long indices -> (..., 6) bin-centre values; periodic angles wrapped to [-pi, pi)."""
        lo = torch.tensor(self.lo, dtype=dtype, device=index.device)
        w = torch.tensor(self.width, dtype=dtype, device=index.device)
        per = torch.tensor(self.periodic, device=index.device)
        c = lo + (index.to(dtype) + 0.5) * w
        return torch.where(per, torch.remainder(c + math.pi, 2 * math.pi) - math.pi, c)

    def all_centers(self, dtype: torch.dtype = torch.float64) -> Tensor:
        """(6, K) the centre of every bin of every dimension."""
        idx = torch.arange(self.num_bins).unsqueeze(0).expand(6, -1).T  # (K, 6)
        return self.centers(idx, dtype).T

    def diff(self, a: Tensor, b: Tensor) -> Tensor:
        """(..., 6) a - b with periodic dimensions wrapped to [-pi, pi)."""
        _, _, per = self._t(a)
        d = a - b
        return torch.where(per, torch.remainder(d + math.pi, 2 * math.pi) - math.pi, d)

    def encode(self, rpy: Tensor, trans: Tensor) -> Tensor:
        """Pose -> training target bins, with boundary-bin merging near gimbal lock.

        Args:
            rpy: (..., 3) roll, pitch, yaw (as `matrix_to_euler` returns them).
            trans: (..., 3) translation.
        Returns:
            (..., 6) long bin indices.
        """
        rpy = rpy.clone()
        if self.merge_gimbal:
            pitch_idx = self.to_index(torch.cat([rpy, trans], -1))[..., PITCH]
            boundary = (pitch_idx == 0) | (pitch_idx == self.num_bins - 1)
            sign = torch.sign(rpy[..., PITCH])
            # R = Rz(y) Ry(+-pi/2) Rx(r) = Rz(y -+ r) Ry(+-pi/2): move roll into yaw.
            merged_yaw = rpy[..., YAW] - sign * rpy[..., ROLL]
            rpy[..., YAW] = torch.where(boundary, merged_yaw, rpy[..., YAW])
            rpy[..., ROLL] = torch.where(boundary, torch.zeros_like(merged_yaw), rpy[..., ROLL])
        return self.to_index(torch.cat([rpy, trans], -1))
