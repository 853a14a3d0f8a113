"""Batched inverse kinematics of the Panda's TCP with pytorch-kinematics (damped least squares).

Why not `pytorch_kinematics.PseudoInverseIK`: in the installed version (0.10) its restarts come
from torch's global RNG, it lets iterates leave the joint limits and only clamps and re-polishes
at the end, and its tolerances are on axis-angle radians. We need restarts drawn from an RNG passed
in, iterates that stay inside the limits throughout, and errors reported in mm and degrees, so
this module keeps pytorch-kinematics for the kinematic chain (FK and geometric Jacobian) and runs
its own solver:

    dq = J^T (J J^T + (lambda0^2 + mu |e|^2) I)^-1 e,    q <- clip(q + dq, lower, upper)

where e = (p_target - p, log(R_target R^T)) in the base frame. Joints pinned at a limit whose
step points outward are dropped from the Jacobian for that step (a one-step active set), so the
remaining joints take up the motion instead of stalling against the clamp.

All poses here are in the robot base frame (`T_base_tcp`); `grasping.control` converts world
targets with the robot's `T_world_base`.
"""
from __future__ import annotations

import contextlib
import io
import math
from dataclasses import dataclass

import numpy as np
import pytorch_kinematics as pk
import torch

from grasping.robot import ARM_JOINTS, HAND_LINK, TCP_OFFSET, panda_urdf_path
from sim.geometry import rotation_angle_deg


@dataclass
class IKConfig:
    """Solver parameters.

    The acceptance tolerances are what `IKResult.success` means; the solver iterates until each
    restart meets them (or stops improving).
    """

    # Restarts: the seed configuration (if given) plus this many uniform samples in the limits.
    num_restarts: int = 16
    max_iterations: int = 150
    # Acceptance
    pos_tolerance: float = 5e-4  # metres
    rot_tolerance_deg: float = 0.5
    # Damped least squares
    damping: float = 1e-3  # lambda0, keeps the solve defined at singularities
    lm_damping: float = 0.05  # mu: more damping while the error is large, for stable big steps
    max_step: float = 0.3  # radians, the largest joint change per iteration
    # Keep solutions this far inside the URDF limits so that position control, which overshoots
    # by a little, never hits a hard stop.
    limit_margin: float = 0.01
    # Stop a problem early once it has this many converged restarts (they feed the
    # nearest-to-current choice); 0 means run every restart to convergence or max_iterations.
    enough_solutions: int = 4

    def __post_init__(self) -> None:
        if self.num_restarts < 0 or self.max_iterations < 1:
            raise ValueError(
                "num_restarts must be >= 0 and max_iterations >= 1. "
                f"Got {self.num_restarts}, {self.max_iterations}."
            )
        if self.pos_tolerance <= 0 or self.rot_tolerance_deg <= 0:
            raise ValueError(
                f"tolerances must be > 0. Got {self.pos_tolerance}, {self.rot_tolerance_deg}."
            )
        if self.damping < 0 or self.lm_damping < 0 or self.max_step <= 0:
            raise ValueError(
                "damping, lm_damping must be >= 0 and max_step > 0. "
                f"Got {self.damping}, {self.lm_damping}, {self.max_step}."
            )


@dataclass
class IKResult:
    """Per-target IK outcome.

    Attributes:
        q: (N, 7) chosen solution per target: among the converged restarts the one nearest the
            reference configuration; where none converged, the restart with the smallest error.
        success: (N,) bool, error within tolerance and joints within limits.
        pos_err: (N,) metres, position error of `q`.
        rot_err_deg: (N,) degrees, orientation error of `q`.
        all_q: (N, M, 7) every restart's final configuration.
        all_success: (N, M) which restarts converged.
        iterations: iterations run.
    """

    q: np.ndarray
    success: np.ndarray
    pos_err: np.ndarray
    rot_err_deg: np.ndarray
    all_q: np.ndarray
    all_success: np.ndarray
    iterations: int


def _load_chain(urdf_path: str) -> pk.SerialChain:
    with open(urdf_path, "rb") as f:
        data = f.read()
    # pytorch-kinematics' URDF parser prints a warning per unknown tag (pybullet's <contact>...).
    with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
        return pk.build_serial_chain_from_urdf(data, HAND_LINK)


def _rotation_log(R: torch.Tensor) -> torch.Tensor:
    """(B, 3, 3) rotations -> (B, 3) rotation vectors (axis * angle, angle in [0, pi])."""
    quat = pk.matrix_to_quaternion(R)  # (w, x, y, z)
    quat = torch.where(quat[:, :1] < 0, -quat, quat)  # shortest way round
    v = quat[:, 1:]
    s = v.norm(dim=-1, keepdim=True)
    angle = 2 * torch.atan2(s, quat[:, :1])
    # angle / s -> 2 as s -> 0; a small floor keeps the ratio finite.
    return v * torch.where(s > 1e-12, angle / s.clamp_min(1e-12), torch.full_like(s, 2.0))


class PandaIK:
    """Inverse kinematics of the Panda TCP (7 arm joints), batched over targets and restarts.

    Args:
        config: solver parameters.
        urdf_path: the robot description; default pybullet_data's panda.urdf, the file `Panda`
            loads, so FK here and pybullet's link poses agree.
        tcp_offset: metres from the `panda_hand` origin along its z axis (see `grasping.robot`).
    """

    def __init__(self, config: IKConfig | None = None, urdf_path: str | None = None,
                 tcp_offset: float = TCP_OFFSET) -> None:
        self.config = config if config is not None else IKConfig()
        self.dtype = torch.float64  # float32 Jacobians stall short of a 0.5 mm tolerance
        self.urdf_path = urdf_path or panda_urdf_path()
        self.chain = _load_chain(self.urdf_path).to(dtype=self.dtype)
        names = tuple(self.chain.get_joint_parameter_names())
        if names != ARM_JOINTS:
            raise ValueError(f"expected the chain's joints to be {ARM_JOINTS}. Got {names}.")
        low, high = self.chain.get_joint_limits()
        self.lower = np.asarray(low, dtype=np.float64)  # (7,) URDF limits
        self.upper = np.asarray(high, dtype=np.float64)
        m = self.config.limit_margin
        self._lo = torch.tensor(self.lower + m, dtype=self.dtype)
        self._hi = torch.tensor(self.upper - m, dtype=self.dtype)
        self.tcp_offset = float(tcp_offset)
        self._tool = pk.Transform3d(pos=torch.tensor([0.0, 0.0, self.tcp_offset], dtype=self.dtype),
                                    dtype=self.dtype)

    # ----------------------------------------------------------------------------------------

    def fk(self, q: np.ndarray) -> np.ndarray:
        """(..., 7) joint positions -> (..., 4, 4) `T_base_tcp`."""
        q = np.asarray(q, dtype=np.float64)
        flat = torch.as_tensor(q.reshape(-1, 7), dtype=self.dtype)
        with torch.no_grad():
            T_base_hand = self.chain.forward_kinematics(flat).get_matrix()
            T = T_base_hand @ self._tool.get_matrix()
        return T.numpy().reshape(q.shape[:-1] + (4, 4))

    def within_limits(self, q: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(..., 7) -> (...) bool, every joint inside the URDF limits shrunk by `margin`."""
        q = np.asarray(q)
        return np.all((q >= self.lower + margin - 1e-12) & (q <= self.upper - margin + 1e-12), axis=-1)

    def sample_configurations(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """(n, 7) configurations uniform within the limits (less the margin)."""
        lo, hi = self._lo.numpy(), self._hi.numpy()
        return lo + rng.random((n, 7)) * (hi - lo)

    def solve(self, T_base_tcp: np.ndarray, q_seed: np.ndarray | None = None,
              rng: np.random.Generator | None = None, num_restarts: int | None = None) -> IKResult:
        """Solve for one or many TCP targets.

        Args:
            T_base_tcp: (4, 4) or (N, 4, 4) targets in the robot base frame.
            q_seed: (7,) reference configuration (usually the current one): the first restart
                starts there, and among converged restarts the one nearest it is chosen.
                (N, 7) gives one reference per target.
            rng: source of the random restarts; required when there are any.
            num_restarts: random restarts per target; default `config.num_restarts`.

        Returns:
            `IKResult` with N rows (N = 1 for a single (4, 4) target).
        """
        cfg = self.config
        T_target = np.asarray(T_base_tcp, dtype=np.float64).reshape(-1, 4, 4)
        N = T_target.shape[0]
        R = cfg.num_restarts if num_restarts is None else int(num_restarts)
        seeds = []
        if q_seed is not None:
            q_ref = np.broadcast_to(np.asarray(q_seed, dtype=np.float64), (N, 7))
            seeds.append(np.clip(q_ref, self._lo.numpy(), self._hi.numpy())[:, None])
        else:
            q_ref = None
        if R > 0:
            if rng is None:
                raise ValueError("solve() with random restarts needs an rng.")
            seeds.append(self.sample_configurations(rng, N * R).reshape(N, R, 7))
        if not seeds:
            raise ValueError("solve() needs a q_seed or num_restarts > 0.")
        q0 = np.concatenate(seeds, axis=1)  # (N, M, 7)
        M = q0.shape[1]

        q_all, iterations = self._iterate(T_target, q0)  # (N, M, 7)

        # Judge every restart in float64 by its own FK, independent of the solver's bookkeeping.
        T_all = self.fk(q_all)  # (N, M, 4, 4)
        pos_err = np.linalg.norm(T_all[..., :3, 3] - T_target[:, None, :3, 3], axis=-1)
        rot_err = rotation_angle_deg(T_all[..., :3, :3], T_target[:, None, :3, :3])
        ok = (pos_err < cfg.pos_tolerance) & (rot_err < cfg.rot_tolerance_deg) & self.within_limits(q_all)

        if q_ref is not None:
            dist = np.linalg.norm(q_all - q_ref[:, None], axis=-1)
        else:
            dist = np.zeros((N, M))
        # Converged restarts rank by distance to the reference; the rest come after, by error.
        err = pos_err / cfg.pos_tolerance + rot_err / cfg.rot_tolerance_deg
        key = np.where(ok, dist, 1e6 + err)
        best = np.argmin(key, axis=1)
        rows = np.arange(N)
        return IKResult(
            q=q_all[rows, best], success=ok[rows, best], pos_err=pos_err[rows, best],
            rot_err_deg=rot_err[rows, best], all_q=q_all, all_success=ok, iterations=iterations,
        )

    # ----------------------------------------------------------------------------------------

    def _iterate(self, T_target: np.ndarray, q0: np.ndarray) -> tuple[np.ndarray, int]:
        """Run damped least squares from (N, M, 7) starts; returns final (N, M, 7) and the count."""
        cfg = self.config
        N, M, _ = q0.shape
        target = torch.as_tensor(T_target, dtype=self.dtype).repeat_interleave(M, dim=0)  # (B, 4, 4)
        q = torch.as_tensor(q0.reshape(-1, 7), dtype=self.dtype).clone()  # (B, 7)
        B = q.shape[0]
        pos_tol, rot_tol = cfg.pos_tolerance, math.radians(cfg.rot_tolerance_deg)
        active = torch.ones(B, dtype=torch.bool)
        done = torch.zeros(B, dtype=torch.bool)
        best_err = torch.full((B,), math.inf, dtype=self.dtype)
        stall = torch.zeros(B, dtype=torch.long)
        eye = torch.eye(6, dtype=self.dtype)
        it = 0
        with torch.no_grad():
            for it in range(1, cfg.max_iterations + 1):
                idx = active.nonzero().squeeze(1)
                qa = q[idx]
                J, T = self.chain.jacobian(qa, locations=self._tool, ret_eef_pose=True)  # (A,6,7), (A,4,4)
                tgt = target[idx]
                e_pos = tgt[:, :3, 3] - T[:, :3, 3]
                e_rot = _rotation_log(tgt[:, :3, :3] @ T[:, :3, :3].transpose(1, 2))
                e = torch.cat([e_pos, e_rot], dim=1)  # (A, 6)
                conv = (e_pos.norm(dim=1) < pos_tol * 0.5) & (e_rot.norm(dim=1) < rot_tol * 0.5)
                # Aim at half the tolerance so float64 FK re-checks pass with room to spare.
                done[idx] = conv

                err = e_pos.norm(dim=1) + 0.1 * e_rot.norm(dim=1)
                improved = err < best_err[idx] * (1 - 1e-3)
                best_err[idx] = torch.where(improved, err, best_err[idx])
                stall[idx] = torch.where(improved, torch.zeros_like(stall[idx]), stall[idx] + 1)

                dq = self._dls_step(J, e, qa, eye)
                q[idx] = torch.minimum(torch.maximum(qa + dq, self._lo), self._hi)
                # A converged restart keeps its pre-step value: the step from a converged point
                # is tiny, but undoing it makes "converged" mean exactly what was checked.
                q[idx[conv]] = qa[conv]

                active = ~done & (stall < 15)
                if cfg.enough_solutions > 0:
                    per_problem = done.view(N, M).sum(dim=1) >= min(cfg.enough_solutions, M)
                    active &= ~per_problem.repeat_interleave(M)
                if not active.any():
                    break
        return q.view(N, M, 7).numpy(), it

    def _dls_step(self, J: torch.Tensor, e: torch.Tensor, q: torch.Tensor, eye: torch.Tensor) -> torch.Tensor:
        """One damped least-squares step (A, 7) with joints pinned at a limit removed."""
        cfg = self.config
        lam = cfg.damping ** 2 + cfg.lm_damping * (e * e).sum(dim=1)  # (A,)

        def solve(Jm: torch.Tensor) -> torch.Tensor:
            A = Jm @ Jm.transpose(1, 2) + lam[:, None, None] * eye
            return (Jm.transpose(1, 2) @ torch.linalg.solve(A, e.unsqueeze(2))).squeeze(2)

        dq = solve(J)
        pinned = ((q <= self._lo + 1e-9) & (dq < 0)) | ((q >= self._hi - 1e-9) & (dq > 0))
        if pinned.any():
            dq = solve(J * (~pinned).unsqueeze(1).to(J.dtype))
        # Scale the whole step (not per joint) so its direction is kept.
        scale = (cfg.max_step / dq.abs().amax(dim=1).clamp_min(1e-12)).clamp(max=1.0)
        return dq * scale.unsqueeze(1)

