"""Typed, validated configs for the estimator, the baseline and training; saved inside checkpoints.

Every config is a dataclass checked in `__post_init__` (ValueError "... Got {x}.") and converts to
and from plain JSON-able dicts (`to_dict` / `from_dict`), which is what a checkpoint stores.
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from typing import Any, TypeVar

from perception.frames import FRAMES

DFM_LOSSES: tuple[str, ...] = ("gkl", "ce", "gkl+ce")
ANCHOR_SOURCES: tuple[str, ...] = ("model", "noise")
TOPN_SOURCES: tuple[str, ...] = ("final", "first", "mean")
MSE_FORMS: tuple[str, ...] = ("mean", "expected")
SYMMETRIC_TARGETS: tuple[str, ...] = ("hypothesis", "anchor")
CFM_OUTPUTS: tuple[str, ...] = ("velocity", "endpoint", "endpoint-offset")
MODEL_TYPES: tuple[str, ...] = ("flow6d", "regression")
# The EncoderConfig fields that only clean the input cloud: changing them needs no retraining.
PREPROCESSING_FIELDS: tuple[str, ...] = ("support_margin", "outlier_factor")


def check_preprocessing_fields(fields: dict[str, Any]) -> None:
    """Refuse (ValueError, one line) any name that is not in PREPROCESSING_FIELDS."""
    bad = sorted(set(fields) - set(PREPROCESSING_FIELDS))
    if bad:
        raise ValueError(f"preprocessing fields are {PREPROCESSING_FIELDS}. Got {bad}.")

C = TypeVar("C")


def _positive(name: str, value: float) -> None:
    if not value > 0:
        raise ValueError(f"{name} must be positive. Got {value}.")


def _choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{name} must be one of {choices}. Got {value!r}.")


class _Serializable:
    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            v = getattr(self, f.name)
            out[f.name] = v.to_dict() if isinstance(v, _Serializable) else (list(v) if isinstance(v, tuple) else v)
        return out

    @classmethod
    def from_dict(cls: type[C], d: dict[str, Any]) -> C:
        kwargs: dict[str, Any] = {}
        hints = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
        for key, value in d.items():
            if key not in hints:
                raise ValueError(f"{cls.__name__} has no field {key!r}. Got keys {sorted(d)}.")
            default = hints[key].default_factory() if hints[key].default_factory is not dataclasses.MISSING else hints[key].default  # type: ignore[misc]
            if isinstance(default, _Serializable):
                kwargs[key] = type(default).from_dict(value)
            elif isinstance(default, tuple):
                kwargs[key] = tuple(value)
            else:
                kwargs[key] = value
        return cls(**kwargs)


@dataclass
class EncoderConfig(_Serializable):
    """PointNet++ (single-scale grouping, kNN) sized for 2 CPU cores; see NOTES.md for timings."""

    num_points: int = 1024
    # Set abstraction 1: FPS centroids over the cloud, kNN neighbours, shared point MLP.
    sa1_centroids: int = 128
    sa1_neighbors: int = 16
    sa1_mlp: tuple[int, ...] = (32, 64)
    # BatchNorm in the SA1 MLP. Off by default: SA1 sees B x S1 x k1 rows (262 k at batch 128),
    # where BatchNorm cost as much as the matmuls (NOTES.md); its inputs are already metric offsets
    # scaled to ~1. Checkpoints written before this field existed had it on (see checkpoint.py).
    sa1_norm: bool = False
    # Set abstraction 2: FPS over the SA1 centroids.
    sa2_centroids: int = 32
    sa2_neighbors: int = 16
    sa2_mlp: tuple[int, ...] = (64, 128)
    # Global set abstraction over the SA2 centroids, max-pooled to the cloud feature.
    global_mlp: tuple[int, ...] = (128, 256)
    # Points are in metres; objects are ~0.05-0.3 m. Multiplying by this puts coordinates near 1
    # while keeping metric size (which the size head and translation need).
    point_scale: float = 10.0
    # Points within this height (m) above the support plane, world z = 0 (the table top, which a
    # robot knows), are dropped before resampling: a mask that bleeds onto the table brings them
    # (`sim.masks`). 0 keeps every point; needs T_world_cam. Not the paper's: its masks are exact.
    support_margin: float = 0.0
    # Isolated points are dropped after resampling and replaced by repeats of the others: a point
    # whose distance to its nearest reference points (`processor.drop_isolated`) is more than this
    # many times the cloud's median such distance. Stray mask pixels (background, a neighbour
    # seen past the object's edge) land far from the surface the other points sample. 0 keeps
    # every point. Not the paper's: its masks are exact.
    outlier_factor: float = 0.0

    def __post_init__(self) -> None:
        if self.support_margin < 0:
            raise ValueError(f"support_margin must be >= 0. Got {self.support_margin}.")
        if self.outlier_factor < 0 or 0 < self.outlier_factor <= 1:
            raise ValueError(f"outlier_factor must be 0 (off) or above 1. Got {self.outlier_factor}.")
        for name in ("num_points", "sa1_centroids", "sa1_neighbors", "sa2_centroids", "sa2_neighbors"):
            _positive(name, getattr(self, name))
        if not self.sa2_centroids <= self.sa1_centroids <= self.num_points:
            raise ValueError(f"need sa2_centroids <= sa1_centroids <= num_points. Got {self.sa2_centroids}, {self.sa1_centroids}, {self.num_points}.")
        if self.sa1_neighbors > self.num_points or self.sa2_neighbors > self.sa1_centroids:
            raise ValueError(f"neighbour counts exceed the point counts. Got {self.sa1_neighbors}, {self.sa2_neighbors}.")
        for name in ("sa1_mlp", "sa2_mlp", "global_mlp"):
            widths = tuple(getattr(self, name))
            if not widths or min(widths) <= 0:
                raise ValueError(f"{name} must be a non-empty tuple of positive widths. Got {widths}.")
            setattr(self, name, widths)
        _positive("point_scale", self.point_scale)

    @property
    def feature_dim(self) -> int:
        return self.global_mlp[-1]


@dataclass
class BinConfig(_Serializable):
    """K bins per pose dimension; translation range = training range widened by `trans_margin`."""

    num_bins: int = 60
    trans_margin: float = 0.1
    merge_gimbal: bool = True

    def __post_init__(self) -> None:
        if self.num_bins < 2:
            raise ValueError(f"num_bins must be >= 2. Got {self.num_bins}.")
        if self.trans_margin < 0:
            raise ValueError(f"trans_margin must be >= 0. Got {self.trans_margin}.")


@dataclass
class DFMConfig(_Serializable):
    """Stage 1: discrete flow matching over 6 x K bins."""

    hidden: int = 512
    num_layers: int = 3
    bin_embedding: int = 32
    time_embedding: int = 32
    # Mixture path schedule kappa_t = t ** kappa_power (paper: 2).
    kappa_power: float = 2.0
    # "gkl": the paper's generalized KL; "ce": cross-entropy on the x1-posterior at uniform t;
    # "gkl+ce": both. The MSE of the expected bin index is added in every case.
    loss: str = "gkl"
    kl_weight: float = 1.0
    ce_weight: float = 1.0
    mse_weight: float = 0.1
    # Divide bin indices by K - 1 in the MSE (a fraction of the range). Off = the paper's raw
    # indices, whose squared error reaches ~K^2 / 4 and dominates the gradient early on; the
    # short runs in NOTES.md did not show the normalized form to be better, so it is opt-in.
    mse_normalize: bool = False
    # "mean": the paper's squared error of the expected index, (E_p[k] - k*)^2. It only sees the
    # posterior's mean, so mass on a far bin is as good as mass near the truth if it moves the mean
    # the right way: trained posteriors grow "lever" modes at the ends of the translation range
    # (NOTES.md). "expected" (default, measured better there): the expected squared error
    # E_p[(k - k*)^2] = the paper's term plus the posterior's variance, which charges far mass by
    # its squared distance. Checkpoints that predate the field were trained with "mean".
    mse_form: str = "expected"
    # Training times are drawn from U[0, 1 - t_eps]: the KL's jump weight diverges at t = 1.
    t_eps: float = 1e-3
    # Euler step of the sampler (paper: 0.1, i.e. 10 network evaluations).
    step_size: float = 0.1
    # Which posterior gives p(b | P) for the anchor and the top-N: the last step's ("final"),
    # the first step's at t = 0 ("first": x_t is pure noise there, so it is the network's direct
    # estimate), or the mean over steps ("mean").
    topn_from: str = "final"

    def __post_init__(self) -> None:
        _choice("dfm.loss", self.loss, DFM_LOSSES)
        _choice("dfm.topn_from", self.topn_from, TOPN_SOURCES)
        _choice("dfm.mse_form", self.mse_form, MSE_FORMS)
        for name in ("hidden", "num_layers", "bin_embedding", "time_embedding", "kappa_power", "step_size"):
            _positive(f"dfm.{name}", getattr(self, name))
        if not 0 < self.t_eps < 1:
            raise ValueError(f"dfm.t_eps must be in (0, 1). Got {self.t_eps}.")
        if not 0 < self.step_size <= 1:
            raise ValueError(f"dfm.step_size must be in (0, 1]. Got {self.step_size}.")
        for name in ("kl_weight", "ce_weight", "mse_weight"):
            if getattr(self, name) < 0:
                raise ValueError(f"dfm.{name} must be >= 0. Got {getattr(self, name)}.")


@dataclass
class CFMConfig(_Serializable):
    """Stage 2: continuous flow matching of the sub-bin residual on the canonicalized cloud."""

    enabled: bool = True
    hidden: int = 512
    num_layers: int = 3
    time_embedding: int = 32
    sigma_min: float = 1e-4
    step_size: float = 0.1
    top_n: int = 5
    # Std of each mixture component, in bin widths ("sigma from the bin width").
    sigma_bins: float = 0.5
    # Where training anchors come from: "model" = stage 1's own top-N mixture (sampled with the
    # current network, no gradient); "noise" = a synthetic top-N around the ground truth.
    anchor_source: str = "model"
    # DFM sampler steps used to draw training anchors (fewer than at inference to save time).
    anchor_steps: int = 10
    # "noise" source: std, in bins, of the synthetic anchor offset.
    noise_bins: float = 1.5
    # "model" source: a sample whose model anchor is off by more than this many bins in any
    # rotation dimension (a flip stage 2 cannot undo) trains on a "noise" anchor instead, so early, wild
    # anchors do not swamp the CFM loss. 0 disables the substitution.
    max_residual_bins: float = 8.0
    # The ODE state is the residual divided by one rotation bin width and by this many mean
    # translation bin widths (translation bins are sub-millimetre, so stage-1 translation errors
    # are many bins; a larger unit keeps the squared CFM loss from being all translation).
    trans_scale_bins: float = 10.0
    # Share the stage-1 encoder weights for the canonical cloud (False: a second encoder).
    share_encoder: bool = False
    # Symmetric objects: which member of the true rotation's symmetry family the flow aims at.
    # "hypothesis": the member nearest the flow's own starting pose z0, so no rotation about the
    # symmetry axis has to be transported (it is invisible in the cloud and the top-N yaw bins of
    # a symmetric object are arbitrary, up to 180 deg from the anchor); "anchor": the member
    # nearest the anchor pose (the first implementation).
    symmetric_target: str = "hypothesis"
    # What the network outputs: "endpoint" (regress z1 from (z_t, t) and turn it into the OT
    # path's velocity; the loss is the endpoint's squared error) or "velocity" (the paper: regress
    # u_t = z1 - (1 - sigma_min) z0). Same path, ODE and sampler either way; on the mug at equal
    # steps endpoint reached 5deg2cm 87.3 % against 58.7 % (NOTES.md).
    # "endpoint-offset": the same endpoint, output as an offset from the current state
    # (z1_hat = z_t + network), so that a good start is kept unless the cloud says otherwise
    # (stage 2 re-estimated the translation instead of refining it); on the mug at equal steps it
    # measured worse (5deg2cm 90.8 vs 96.2 %, NOTES.md), so it is opt-in.
    predict: str = "endpoint"

    def __post_init__(self) -> None:
        _choice("cfm.anchor_source", self.anchor_source, ANCHOR_SOURCES)
        _choice("cfm.symmetric_target", self.symmetric_target, SYMMETRIC_TARGETS)
        _choice("cfm.predict", self.predict, CFM_OUTPUTS)
        for name in ("hidden", "num_layers", "time_embedding", "top_n", "sigma_bins", "anchor_steps", "noise_bins", "trans_scale_bins"):
            _positive(f"cfm.{name}", getattr(self, name))
        if self.max_residual_bins < 0:
            raise ValueError(f"cfm.max_residual_bins must be >= 0. Got {self.max_residual_bins}.")
        if not 0 <= self.sigma_min < 1:
            raise ValueError(f"cfm.sigma_min must be in [0, 1). Got {self.sigma_min}.")
        if not 0 < self.step_size <= 1:
            raise ValueError(f"cfm.step_size must be in (0, 1]. Got {self.step_size}.")


@dataclass
class HypothesisConfig(_Serializable):
    """Inference only: H resampled runs per cloud, pooled (perception/hypotheses.py, estimator.py).

    The paper runs once per cloud. Each run sees its own random resampling of the cloud to the
    encoder's point budget (a random subset; for a cloud already at the budget a random order,
    which moves the farthest-point-sampling start and so the whole grouping) and, for Flow6D, its
    own DFM chain and mixture draw; pooling H runs removes most of that spread (NOTES.md,
    "Several hypotheses per cloud"). 3 keeps the rigid and articulated latencies inside their
    25 and 30 ms targets; 5 is a little more accurate and slower. Not used in training;
    checkpoints written before this existed load with these defaults.
    """

    num: int = 3
    # Inlier tolerances around the medoid hypothesis (also the distance units that pick it).
    rot_tol_deg: float = 10.0
    trans_tol_m: float = 0.02

    def __post_init__(self) -> None:
        if self.num < 1:
            raise ValueError(f"hypotheses.num must be >= 1. Got {self.num}.")
        _positive("hypotheses.rot_tol_deg", self.rot_tol_deg)
        _positive("hypotheses.trans_tol_m", self.trans_tol_m)


@dataclass
class JointConfig(_Serializable):
    """Articulated categories: the joint head on the root-canonicalized cloud (see perception/joints.py).

    For every joint it predicts the axis u, a point q on the axis and the state s in the root part's
    frame, plus each child part's rest-state box centre in that frame; child poses follow by
    composing along the category's kinematic tree. Outputs are residuals around priors measured on
    the training data (stored in the checkpoint as buffers).
    """

    hidden: int = 256
    num_layers: int = 3
    # Loss weights: 1 - cos for the axis (signed: the sign is the category's declared convention),
    # smooth-L1 of the point-to-line distance of q (decimetres), smooth-L1 of s divided by the
    # joint's range, smooth-L1 of the rest centres (decimetres), and the mean distance (decimetres)
    # between the child boxes' corners under the predicted and true root-to-child transforms.
    axis_weight: float = 1.0
    origin_weight: float = 1.0
    # Pins q along the line (to the foot of the perpendicular from the root origin) so the output is
    # unique; small, since the position along the line does not change the motion.
    origin_along_weight: float = 0.1
    state_weight: float = 1.0
    rest_weight: float = 1.0
    pose_weight: float = 1.0
    # Training canonicalizes the cloud with the true root pose perturbed by these (per Euler angle
    # and per axis std), so the head tolerates the root errors stage 1 + 2 leave at inference.
    rot_noise_deg: float = 5.0
    trans_noise_m: float = 0.005

    def __post_init__(self) -> None:
        for name in ("hidden", "num_layers"):
            _positive(f"joints.{name}", getattr(self, name))
        for name in ("axis_weight", "origin_weight", "origin_along_weight", "state_weight", "rest_weight", "pose_weight",
                     "rot_noise_deg", "trans_noise_m"):
            if getattr(self, name) < 0:
                raise ValueError(f"joints.{name} must be >= 0. Got {getattr(self, name)}.")


# Where a tracked re-estimate takes its prior's bins for the discrete stage's (perception/tracking.py,
# the anchor mode): in the three angles, a shortened DFM giving the translation's, or in all six.
PRIOR_DIM_NAMES = ("rotation", "pose")


@dataclass
class Flow6DConfig(_Serializable):
    """The full two-stage estimator for one category."""

    category: str = "mug"
    num_parts: int = 1
    # Articulated categories: the category's joint count (a joint head is built when > 0).
    num_joints: int = 0
    frame: str = "gravity"
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    bins: BinConfig = field(default_factory=BinConfig)
    dfm: DFMConfig = field(default_factory=DFMConfig)
    cfm: CFMConfig = field(default_factory=CFMConfig)
    joints: JointConfig = field(default_factory=JointConfig)
    hypotheses: HypothesisConfig = field(default_factory=HypothesisConfig)
    # Inference only: the dimensions of `PRIOR_DIM_NAMES` in which a tracked view takes its prior's
    # bins (`perception.tracking.TrackingConfig.prior_dims`, whose None means this). Measured per
    # checkpoint with scripts/tracking_bench.py (docs/speed.md, "Tracking"); checkpoints written
    # before this existed load with "rotation".
    tracking_prior_dims: str = "rotation"
    cfm_weight: float = 1.0
    size_weight: float = 1.0
    joint_weight: float = 1.0
    # Gaussian jitter (metres) added to training points; grouping indices stay valid.
    jitter_std: float = 0.001

    def __post_init__(self) -> None:
        _choice("frame", self.frame, FRAMES)
        _choice("tracking_prior_dims", self.tracking_prior_dims, PRIOR_DIM_NAMES)
        _positive("num_parts", self.num_parts)
        if self.num_joints < 0:
            raise ValueError(f"num_joints must be >= 0. Got {self.num_joints}.")
        if self.num_bins < self.cfm.top_n:
            raise ValueError(f"cfm.top_n must not exceed num_bins. Got {self.cfm.top_n} > {self.num_bins}.")
        for name in ("cfm_weight", "size_weight", "joint_weight", "jitter_std"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0. Got {getattr(self, name)}.")

    @property
    def num_bins(self) -> int:
        return self.bins.num_bins


@dataclass
class RegressionConfig(_Serializable):
    """Baseline: the same encoder, an MLP regressing 6-D rotation, translation and size."""

    category: str = "mug"
    num_parts: int = 1
    num_joints: int = 0
    frame: str = "gravity"
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    hidden: int = 512
    num_layers: int = 3
    # Articulated categories: the same joint head as Flow6D's, on this model's (observed-cloud) features.
    joints: JointConfig = field(default_factory=JointConfig)
    # Inference only, as for Flow6D: the baseline is deterministic per resampling, so its
    # hypotheses differ by the resampled points alone.
    hypotheses: HypothesisConfig = field(default_factory=HypothesisConfig)
    rot_weight: float = 1.0
    trans_weight: float = 1.0
    size_weight: float = 1.0
    joint_weight: float = 1.0
    jitter_std: float = 0.001
    # Translation targets are divided by this (metres) so all terms are O(1).
    trans_scale: float = 0.02

    def __post_init__(self) -> None:
        _choice("frame", self.frame, FRAMES)
        for name in ("num_parts", "hidden", "num_layers", "trans_scale"):
            _positive(name, getattr(self, name))
        if self.num_joints < 0:
            raise ValueError(f"num_joints must be >= 0. Got {self.num_joints}.")
        for name in ("rot_weight", "trans_weight", "size_weight", "joint_weight", "jitter_std"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0. Got {getattr(self, name)}.")


@dataclass
class TrainConfig(_Serializable):
    """One training run. `model` picks which of `flow6d` / `regression` is trained."""

    data_dir: str = ""
    # More dataset folders of the same category, trained on together with `data_dir` (mixed
    # single and hard scenes).
    extra_data_dirs: list[str] = field(default_factory=list)
    out: str = ""
    model: str = "flow6d"
    flow6d: Flow6DConfig = field(default_factory=Flow6DConfig)
    regression: RegressionConfig = field(default_factory=RegressionConfig)
    minutes: float = 10.0
    # Stop after this many steps even if time is left (0 = no limit); also the cosine horizon
    # when set, otherwise the horizon is the time budget.
    max_steps: int = 0
    batch_size: int = 128
    lr: float = 5e-4
    lr_min_factor: float = 0.01
    weight_decay: float = 0.0
    # Global gradient-norm clip. At 1.0 the early CFM loss (grad norms ~50-100) scaled every
    # gradient, the DFM's included, down by ~100x; 5.0 with trans_scale_bins = 10 is the recipe
    # measured in NOTES.md.
    grad_clip: float = 5.0
    seed: int = 0
    device: str = "cpu"
    num_threads: int = 0  # 0: leave torch's default
    checkpoint_every_s: float = 60.0
    log_every: int = 10
    # Use at most this many training samples (0 = all).
    max_samples: int = 0
    # Add this fraction of the samples again with a straight occluding edge cutting 20-40 % of
    # the cloud away (`perception.perturb.occluding_edge`; drawn once, before training): partial
    # views whose centre is not the cloud's.
    occluded_copies: float = 0.0
    # Streamed runs only: each sample's cloud (after any cut) gets 2 % stray points with this
    # probability (`perception.perturb.stray_points`, labelled off the object), drawn per batch.
    stray_points: float = 0.0
    # Stream the data (`perception.stream`): read shards and prepare each batch as it is needed,
    # in bounded memory, instead of preparing every sample up front. Batch j then depends on
    # (seed, j) only; the bins and joint priors are fit on `stream_label_samples` samples.
    stream: bool = False
    stream_workers: int = 1  # DataLoader processes preparing batches (0: in the training process)
    stream_group_shards: int = 8  # shards shuffled together (the shuffle buffer)
    stream_label_samples: int = 4096
    # Start from this checkpoint's weights instead of a fresh model (fine-tuning, e.g. with another
    # loss). Its model must be the one this config builds: same category, sizes and bins.
    init_from: str = ""
    # With `init_from`: take the bins this run's data gives instead of requiring the source's
    # (new data spans other translation ranges; the translation heads then relearn their bins).
    init_new_bins: bool = False
    debug: bool = False
    progress: bool = True

    def __post_init__(self) -> None:
        _choice("model", self.model, MODEL_TYPES)
        if not 0.0 <= self.occluded_copies <= 1.0:
            raise ValueError(f"occluded_copies must be in [0, 1]. Got {self.occluded_copies}.")
        if not 0.0 <= self.stray_points <= 1.0:
            raise ValueError(f"stray_points must be in [0, 1]. Got {self.stray_points}.")
        if self.stray_points > 0 and not self.stream:
            raise ValueError("stray_points draws strays per streamed batch: it needs stream (flow6d train --stream).")
        if self.stream_workers < 0 or self.stream_group_shards < 1 or self.stream_label_samples < 1:
            raise ValueError("stream_workers must be >= 0, stream_group_shards and stream_label_samples >= 1.")
        if self.debug and self.max_steps == 0:
            self.max_steps = 3  # a few steps, for smoke tests
        for name in ("batch_size", "lr", "log_every"):
            _positive(name, getattr(self, name))
        if self.minutes <= 0 and self.max_steps <= 0:
            raise ValueError(f"give a time budget (minutes > 0) or max_steps > 0. Got {self.minutes}, {self.max_steps}.")
        if self.max_steps < 0 or self.max_samples < 0 or self.num_threads < 0:
            raise ValueError(f"max_steps, max_samples, num_threads must be >= 0. Got {self.max_steps}, {self.max_samples}, {self.num_threads}.")
        if not 0 <= self.lr_min_factor <= 1:
            raise ValueError(f"lr_min_factor must be in [0, 1]. Got {self.lr_min_factor}.")
        if self.device not in ("cpu", "cuda") and not self.device.startswith("cuda:"):
            raise ValueError(f"device must be 'cpu' or 'cuda[:i]'. Got {self.device!r}.")

    @property
    def model_config(self) -> Flow6DConfig | RegressionConfig:
        return self.flow6d if self.model == "flow6d" else self.regression


def apply_overrides(d: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply `a.b.c=value` overrides (value parsed as JSON when it parses) to a config dict."""
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep:
            raise ValueError(f"--set needs KEY=VALUE. Got {item!r}.")
        try:
            value: Any = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        node = d
        *parents, leaf = key.split(".")
        for p in parents:
            if not isinstance(node.get(p), dict):
                raise ValueError(f"unknown config key {key!r}")
            node = node[p]
        if leaf not in node:
            raise ValueError(f"unknown config key {key!r}")
        node[leaf] = value
    return d
