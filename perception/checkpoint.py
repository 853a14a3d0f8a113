"""Model checkpoints: state dict + JSON-able config + bin ranges + format version + category + stats.

Everything in the file is tensors and plain python containers, so `torch.load(weights_only=True)`
reads it without executing pickled code, and the model is rebuilt from the checkpoint alone.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import torch
from torch import nn

from perception.bins import PoseBins
from perception.config import Flow6DConfig, RegressionConfig

FORMAT_VERSION = 1
FORMAT_NAME = "flow6d-checkpoint"


@dataclass
class LoadedModel:
    """A rebuilt model and what its checkpoint says about it."""

    model: nn.Module
    model_type: str
    config: Flow6DConfig | RegressionConfig
    bins: PoseBins | None
    category: str
    train_stats: dict[str, Any]


def atomic_torch_save(obj: Any, path: str | os.PathLike) -> None:
    """torch.save to a temp file in the same folder, then rename: readers never see half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        torch.save(obj, tmp)
        os.replace(tmp, path)
    except BaseException as exc:
        tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError):  # a full disk: say which file, in one line
            raise OSError(exc.errno, f"cannot write {path}: {exc.strerror or exc}") from None
        if isinstance(exc, RuntimeError) and "write" in str(exc).lower():  # torch's zip writer wraps OSErrors
            raise OSError(None, f"cannot write {path}: {str(exc).splitlines()[0]}") from None
        raise


def checkpoint_dict(model: nn.Module, train_stats: dict[str, Any] | None = None) -> dict[str, Any]:
    """What `save` writes, as a dict (also embedded in the training state)."""
    from perception.model import Flow6D

    is_flow = isinstance(model, Flow6D)
    config = model.config  # type: ignore[attr-defined]
    return {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "model_type": "flow6d" if is_flow else "regression",
        "category": config.category,
        "config": config.to_dict(),
        "bins": model.bins.to_dict() if is_flow else None,  # type: ignore[attr-defined]
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "train_stats": dict(train_stats or {}),
    }


def save(path: str | os.PathLike, model: nn.Module, train_stats: dict[str, Any] | None = None) -> None:
    """Write a model checkpoint atomically."""
    atomic_torch_save(checkpoint_dict(model, train_stats), path)


# Config fields added after format version 1 shipped, with the value that older checkpoints
# implicitly used; `upgrade_config` fills them in so those checkpoints keep loading unchanged.
LEGACY_ENCODER_DEFAULTS: dict[str, Any] = {"sa1_norm": True}
LEGACY_CFM_DEFAULTS: dict[str, Any] = {"symmetric_target": "anchor", "predict": "velocity"}
LEGACY_DFM_DEFAULTS: dict[str, Any] = {"mse_form": "mean"}


def upgrade_config(config: dict[str, Any]) -> dict[str, Any]:
    """A checkpoint's config dict with fields it predates set to what it was trained with."""
    config = dict(config)
    if "encoder" in config:
        config["encoder"] = {**LEGACY_ENCODER_DEFAULTS, **config["encoder"]}
    if "cfm" in config:
        config["cfm"] = {**LEGACY_CFM_DEFAULTS, **config["cfm"]}
    if "dfm" in config:
        config["dfm"] = {**LEGACY_DFM_DEFAULTS, **config["dfm"]}
    return config


def upgrade_train_config(train_config: dict[str, Any]) -> dict[str, Any]:
    """A training state's TrainConfig dict with both model configs upgraded (see `upgrade_config`)."""
    return {k: upgrade_config(v) if k in ("flow6d", "regression") else v for k, v in train_config.items()}


def build_from_dict(ckpt: dict[str, Any], source: str = "checkpoint", category: str | None = None,
                    device: str | torch.device = "cpu") -> LoadedModel:
    """Rebuild a model from a checkpoint dict, checking its format, version and category."""
    from perception.model import Flow6D
    from perception.regression import RegressionModel

    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT_NAME:
        raise ValueError(f"{source} is not a Flow6D checkpoint (no '{FORMAT_NAME}' header).")
    if ckpt.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{source} has checkpoint format version {ckpt.get('format_version')}; this code reads version {FORMAT_VERSION}.")
    if category is not None and ckpt["category"] != category:
        raise ValueError(f"{source} is a checkpoint for category '{ckpt['category']}', not '{category}'.")
    model_type = ckpt["model_type"]
    if model_type == "flow6d":
        config: Flow6DConfig | RegressionConfig = Flow6DConfig.from_dict(upgrade_config(ckpt["config"]))
        bins = PoseBins.from_dict(ckpt["bins"])
        model: nn.Module = Flow6D(config, bins)  # type: ignore[arg-type]
    elif model_type == "regression":
        config = RegressionConfig.from_dict(upgrade_config(ckpt["config"]))
        bins = None
        model = RegressionModel(config)  # type: ignore[arg-type]
    else:
        raise ValueError(f"{source} holds an unknown model type {model_type!r}.")
    model.load_state_dict(ckpt["state_dict"])
    model.to(device).eval()
    return LoadedModel(model, model_type, config, bins, ckpt["category"], ckpt.get("train_stats", {}))


def _read(path: Path) -> Any:
    """A checkpoint file's contents, unpickled without executing code (FileNotFoundError, ValueError)."""
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # unpickling refused or corrupt file
        raise ValueError(f"{path} cannot be read as a Flow6D checkpoint: {type(e).__name__}: {str(e).splitlines()[0]}") from None


def set_preprocessing(path: str | os.PathLike, out: str | os.PathLike, **fields: float) -> None:
    """Copy the checkpoint at `path` to `out` with its input cleaning changed (the EncoderConfig
    fields in `PREPROCESSING_FIELDS`: they act before the network, so the weights stay valid).
    The weights, bins and training stats are copied unchanged; the change is listed in the
    copy's `train_stats["preprocessing_set"]`."""
    from perception.config import check_preprocessing_fields

    check_preprocessing_fields(fields)
    ckpt = _read(Path(path))
    config = upgrade_config(ckpt.get("config", {}) if isinstance(ckpt, dict) else {})
    config["encoder"] = {**config.get("encoder", {}), **{k: float(v) for k, v in fields.items()}}
    ckpt = {**ckpt, "config": config,
            "train_stats": {**ckpt.get("train_stats", {}),
                            "preprocessing_set": {**ckpt.get("train_stats", {}).get("preprocessing_set", {}), **fields}}}
    build_from_dict(ckpt, source=str(path))  # refuses a bad value (or a non-checkpoint) before writing
    atomic_torch_save(ckpt, out)


def load(path: str | os.PathLike, category: str | None = None, device: str | torch.device = "cpu") -> LoadedModel:
    """Read a checkpoint without executing pickled code and rebuild its model (in eval mode).

    Raises:
        FileNotFoundError: no such file.
        ValueError: not a Flow6D checkpoint, another format version, or another category.
    """
    path = Path(path)
    return build_from_dict(_read(path), str(path), category, device)


def set_hypotheses(path: str | os.PathLike, num: int) -> None:
    """Rewrite how many pooled hypotheses a checkpoint runs by default (inference only: the
    weights, bins and training stats are untouched; see `config.HypothesisConfig`).

    Raises:
        FileNotFoundError, ValueError: as `load`, or an invalid count.
    """
    _edit_config(path, lambda ckpt, config: {**config, "hypotheses": {**config.get("hypotheses", {}), "num": int(num)}})


def set_tracking_prior_dims(path: str | os.PathLike, dims: str) -> None:
    """Rewrite where a Flow6D checkpoint's tracked views take their prior's bins ("rotation" or
    "pose", `config.Flow6DConfig.tracking_prior_dims`; inference only, as `set_hypotheses`).

    Raises:
        FileNotFoundError, ValueError: as `load`, a regression checkpoint, or another value.
    """
    def edit(ckpt: dict[str, Any], config: dict[str, Any]) -> dict[str, Any]:
        if ckpt.get("model_type") != "flow6d":
            raise ValueError(f"{path} is a {ckpt.get('model_type')} checkpoint; only a Flow6D one tracks")
        return {**config, "tracking_prior_dims": str(dims)}
    _edit_config(path, edit)


def _edit_config(path: str | os.PathLike, edit: Callable[[dict[str, Any], dict[str, Any]], dict[str, Any]]) -> None:
    """Rewrite a checkpoint's config dict as `edit(checkpoint, config)` returns it, in place, after
    validating it by rebuilding the model."""
    ckpt = _read(Path(path))
    if isinstance(ckpt, dict) and isinstance(ckpt.get("config"), dict):
        ckpt["config"] = edit(ckpt, ckpt["config"])
    build_from_dict(ckpt, str(path))  # refuses another format, and validates the edited config
    atomic_torch_save(ckpt, path)

