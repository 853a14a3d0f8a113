"""`train(config)`: the training loop for Flow6D and the regression baseline.

Owns what the models do not: data preparation (grouping computed once per sample, cached in
memory), AdamW with cosine decay, a time budget, periodic atomic checkpoints, resume on rerun
(model, optimizer, schedule, RNG states, step, elapsed time), a loss CSV and a progress bar.

Files, for `out = runs/mug.pt`:
    runs/mug.pt            the model checkpoint (what `flow6d evaluate` reads; small)
    runs/mug.pt.state      training state for resuming (model + optimizer + RNG)
    runs/mug.loss.csv      one row every `log_every` steps

Resume: the state holds the model, optimizer, step, the torch (and CUDA) and numpy RNG states and
the epoch's batch order with the place in it; the loss CSV is cut back to the state's step. With
`max_steps` on CPU a resumed run's losses equal an uninterrupted run's bit for bit. With a time
budget alone the learning rate follows elapsed wall time, so no two runs match; on CUDA some
kernels are nondeterministic (docs/faults.md).
"""
from __future__ import annotations

import csv
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import torch
from torch import nn

from perception import checkpoint as ckpt_io
from perception.bins import PoseBins
from perception.config import Flow6DConfig, TrainConfig
from perception.distributed import Ranks
from perception.model import Flow6D
from perception.perturb import occluded_sample
from perception.processor import index_batch, prepare_dataset, to_torch
from perception.stream import BatchPlan, StreamedBatches, label_subset, shard_ranges, stream_batches
from perception.regression import RegressionModel
from sim.lifetime import remove_stale_temps
from sim.seeding import derive_seed, make_rng, set_seed

STATE_SUFFIX = ".state"


@dataclass
class TrainResult:
    checkpoint: Path
    steps: int
    elapsed_s: float
    s_per_step: float
    last_info: dict[str, float]


def paths_for(out: str | Path) -> tuple[Path, Path, Path]:
    """(checkpoint, training state, loss CSV) paths of a run."""
    out = Path(out)
    return out, out.with_name(out.name + STATE_SUFFIX), out.with_name(out.stem + ".loss.csv")


# Fields that may change between a run and its resumption (budget, machinery), not the run itself.
# `out` too: the state file's location already ties it to the run, and a run's files may be renamed.
_RESUMABLE = ("minutes", "max_steps", "progress", "debug", "num_threads", "device", "checkpoint_every_s", "log_every",
              "out", "stream_workers")


def _run_identity(d: Mapping[str, Any]) -> dict[str, Any]:
    """What must not change on resume: everything but the budget and machinery, and only the
    config of the model being trained (the other one's defaults may move on meanwhile)."""
    model = "flow6d" if d.get("model") == "flow6d" else "regression"
    out = {k: v for k, v in d.items() if k not in _RESUMABLE and k not in ("flow6d", "regression")}
    # Inference-only settings (pooled hypotheses) may be edited between sessions, too.
    out[model] = {k: v for k, v in dict(d.get(model, {})).items() if k != "hypotheses"}
    return out


def truncate_loss_log(path: Path, step: int) -> bool:
    """Keep the loss CSV's header and its rows up to `step` (the resumed checkpoint's), dropping
    the rows a killed run logged after its last checkpoint and a half-written last line, so the
    resumed run appends without repeating steps. False when no header survives (start afresh).
    """
    lines = path.read_text().splitlines(keepends=True)
    if not lines or not lines[0].startswith("step,"):
        return False
    keep = [lines[0]]
    for line in lines[1:]:
        head = line.split(",", 1)[0]
        if not line.endswith("\n") or not head.isdigit() or int(head) > step:
            break
        keep.append(line)
    if len(keep) < len(lines):
        tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
        tmp.write_text("".join(keep))
        os.replace(tmp, path)
    return True


def cosine_lr(progress: float, lr: float, min_factor: float) -> float:
    p = min(max(progress, 0.0), 1.0)
    return lr * (min_factor + (1 - min_factor) * 0.5 * (1 + math.cos(math.pi * p)))


def build_model(config: TrainConfig, data: Mapping[str, np.ndarray]) -> nn.Module:
    """A fresh model; Flow6D's translation bins span the training translations (root part); an
    articulated model's joint head starts from the training data's mean joints and rest offsets."""
    mc = config.model_config
    model: nn.Module
    if isinstance(mc, Flow6DConfig):
        bins = PoseBins.from_translations(mc.num_bins, torch.from_numpy(data["t"][:, 0]), mc.bins.trans_margin,
                                          mc.bins.merge_gimbal)
        model = Flow6D(mc, bins)
    else:
        model = RegressionModel(mc)
    head = getattr(model, "joint_head", None)
    if head is not None:
        if "joint_axis_root" not in data:
            raise ValueError(f"the training data has no joint targets; is it {mc.category!r} data?")
        head.set_priors(data)
    return model


def init_weights(model: nn.Module, path: str, new_bins: bool = False) -> dict[str, Any]:
    """Copy a checkpoint's weights (and buffers: bins' priors, joint priors) into `model`, which was
    built from this run's config; returns the source's training stats.

    Raises:
        ValueError: another category or model type, other layer sizes, or other bins.
    """
    src = ckpt_io.load(path)
    if type(src.model) is not type(model) or src.model.config.category != model.config.category:  # type: ignore[union-attr]
        raise ValueError(f"--init-from {path}: a {src.model.config.category} {type(src.model).__name__} "  # type: ignore[union-attr]
                         f"cannot start a {model.config.category} {type(model).__name__} run.")  # type: ignore[union-attr]
    bins_src, bins_new = getattr(src.model, "bins", None), getattr(model, "bins", None)
    if not new_bins and bins_src is not None and bins_new is not None and bins_src.to_dict() != bins_new.to_dict():
        raise ValueError(f"--init-from {path}: its bins differ from the ones this run's data gives "
                         "(another training set? --init-new-bins takes the new data's bins).")
    theirs, ours = src.model.state_dict(), model.state_dict()
    bad = sorted(k for k in set(theirs) | set(ours) if k not in theirs or k not in ours or theirs[k].shape != ours[k].shape)
    if bad:
        raise ValueError(f"--init-from {path}: its layers do not match this run's config ({', '.join(bad[:4])}).")
    model.load_state_dict(theirs)
    return dict(src.train_stats)


class ConcatSamples(Sequence):
    """Several datasets read as one, in order."""

    def __init__(self, parts: Sequence[Sequence[Mapping[str, Any]]]):
        self.parts = list(parts)
        self.offsets = np.cumsum([0] + [len(p) for p in self.parts])

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def __getitem__(self, i):  # type: ignore[override]
        k = int(np.searchsorted(self.offsets, i, side="right") - 1)
        return self.parts[k][i - int(self.offsets[k])]


def occluded_copies(samples: Sequence[Mapping[str, Any]], n: int, fraction: float, seed: int
                    ) -> list[dict[str, Any]]:
    """round(fraction * n) of the first `n` samples (drawn without replacement), each copied with
    its cloud (and per-point part labels) cut by an occluding edge (`perception.perturb`); the pose
    labels are the sample's own. Copy k draws from `make_rng("occluded-copies", seed, k)`."""
    count = int(round(fraction * n))
    if count == 0:
        return []
    picks = make_rng("occluded-copies", seed).choice(n, count, replace=False)
    return [occluded_sample(samples[i], make_rng("occluded-copies", seed, k))
            for k, i in enumerate(sorted(int(i) for i in picks))]


def load_samples(config: TrainConfig) -> Sequence[Mapping[str, Any]]:
    """The run's training samples: `data_dir`, then every `extra_data_dirs` folder."""
    from sim.dataset import load

    parts = []
    for directory in [config.data_dir, *config.extra_data_dirs]:
        ds = load(directory)
        if ds.category != config.model_config.category:
            raise ValueError(f"{directory} holds category '{ds.category}' but the model is configured for "
                             f"'{config.model_config.category}'.")
        parts.append(ds)
    return parts[0] if len(parts) == 1 else ConcatSamples(parts)


def train(config: TrainConfig, samples: Sequence[Mapping[str, Any]] | None = None) -> TrainResult:
    """Train (or resume training) until the time budget or `max_steps` is spent.

    Args:
        config: the run. `config.out` is the checkpoint path.
        samples: dataset-format dicts; default: `sim.dataset.load(config.data_dir)`.
    """
    if not config.out:
        raise ValueError("config.out (the checkpoint path) must be set.")
    if config.num_threads:
        torch.set_num_threads(config.num_threads)
    device = torch.device(config.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {config.device!r} was asked for but CUDA is not available.")
    ckpt_path, state_path, csv_path = paths_for(config.out)
    for path in (ckpt_path, state_path, csv_path):  # temp files of a run killed while saving
        remove_stale_temps(path.parent, f".{path.name}.tmp-*")
    set_seed(config.seed)
    if samples is None:
        samples = load_samples(config)
    n = len(samples) if config.max_samples <= 0 else min(config.max_samples, len(samples))
    if n == 0:
        raise ValueError("no training samples.")
    mc = config.model_config
    if str(samples[0].get("category", mc.category)) != mc.category:
        raise ValueError(f"the training samples are of category {samples[0]['category']!r} but the model is configured for {mc.category!r}.")
    t_prep = time.perf_counter()
    if config.stream:
        # Only a subset is prepared now, for the bins and joint priors; batches are prepared as needed.
        data = prepare_dataset(label_subset(samples, n, config.stream_label_samples, config.seed), mc.frame,
                               mc.encoder, seed=config.seed)
        num_clouds = n
    else:
        chosen = [samples[i] for i in range(n)] + occluded_copies(samples, n, config.occluded_copies, config.seed)
        data = prepare_dataset(chosen, mc.frame, mc.encoder, seed=config.seed, progress=config.progress)
        num_clouds = len(chosen)
        del chosen  # the prepared arrays hold what training reads
    prep_s = time.perf_counter() - t_prep

    model = build_model(config, data)
    init_stats: dict[str, Any] = {}
    if config.init_from and not state_path.is_file():
        src_stats = init_weights(model, config.init_from, config.init_new_bins)
        init_stats = {"init_from": config.init_from, "init_steps": src_stats.get("steps"),
                      "init_elapsed_s": src_stats.get("elapsed_s")}
    model = model.to(device)
    ranks = Ranks.from_env(device)
    if ranks.world > 1:  # the same model on every rank; from here each draws its own noise
        torch.manual_seed(derive_seed("train-rank", config.seed, ranks.rank) % 2**63)
    opt = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    rng = np.random.default_rng(config.seed)
    step, elapsed = 0, 0.0
    prev_s_per_step = None
    state: dict[str, Any] = {}
    if state_path.is_file():
        try:
            state = torch.load(state_path, map_location="cpu", weights_only=True)
        except Exception as exc:  # truncated, foreign or pickled-code files: torch raises many types, many lines
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ValueError(f"{state_path} is not a readable training state ({type(exc).__name__}: {first}); "
                             "delete it to start the run over") from None
        # Round trip the stored config so fields added to the code since (with defaults) compare equal.
        stored = ckpt_io.upgrade_train_config(state["train_config"])
        if _run_identity(TrainConfig.from_dict(stored).to_dict()) != _run_identity(config.to_dict()):
            raise ValueError(f"{state_path} belongs to a run with another configuration; remove it or pick another --out.")
        loaded = ckpt_io.build_from_dict(state["model"], str(state_path), device=device)
        model = loaded.model.to(device)
        model.config.hypotheses = mc.hypotheses  # type: ignore[union-attr]  # this run's inference default
        opt = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
        opt.load_state_dict(state["optimizer"])
        step, elapsed = int(state["step"]), float(state["elapsed_s"])
        prev_s_per_step = state["model"].get("train_stats", {}).get("s_per_step")
        init_stats = {k: v for k, v in state["model"].get("train_stats", {}).items() if k.startswith("init_")}
        if int(state.get("world_size", 1)) != ranks.world:
            raise ValueError(f"{state_path} is a run of {int(state.get('world_size', 1))} training process(es); "
                             f"resume it with as many (this is {ranks.world}).")
        torch.set_rng_state(state["torch_rng_ranks"][ranks.rank] if ranks.world > 1 else state["torch_rng"])
        if device.type == "cuda" and state.get("cuda_rng") is not None:
            torch.cuda.set_rng_state(state["cuda_rng"], device)  # randn_like on CUDA tensors draws from it
        rng.bit_generator.state = state["numpy_rng"]
    model.train()

    budget_s = config.minutes * 60.0 if config.minutes > 0 else float("inf")
    B = min(config.batch_size, n)
    stream = None
    if config.stream:
        for part in getattr(samples, "parts", [samples]):
            if hasattr(part, "keep_shards"):
                part.keep_shards(2 * config.stream_group_shards)
        plan = BatchPlan(tuple(shard_ranges(samples)), n, B, config.stream_group_shards, config.seed)
        # Occluded copies add a fraction f of the samples again; streamed, each sample is cut with
        # probability f / (1 + f): the same mixture.
        f = config.occluded_copies
        batches = StreamedBatches(samples, plan, mc.frame, mc.encoder, f / (1.0 + f), (ranks.rank, ranks.world),
                                  stray_fraction=config.stray_points)
        stream = stream_batches(batches, step, config.stream_workers)
    perm: np.ndarray | None
    if stream is not None:
        perm, pos = None, 0  # streamed batches come from the plan: batch j depends on (seed, j) alone
    elif state.get("batch_perm") is not None and len(state["batch_perm"]) == n:
        # The epoch's order and place in it: redrawing the order on resume (as before these were
        # saved) fed the resumed run other batches than the uninterrupted run's.
        perm, pos = np.asarray(state["batch_perm"], dtype=np.int64), int(state["batch_pos"])
    else:
        perm, pos = rng.permutation(n), 0
    csv_path.parent.mkdir(parents=True, exist_ok=True)
    new_csv = not csv_path.is_file() or step == 0 or (ranks.leader and not truncate_loss_log(csv_path, step))
    csv_file = open(csv_path, "w" if new_csv else "a", newline="") if ranks.leader else None
    writer: csv.DictWriter | None = None
    bar = None
    if config.progress and ranks.leader:
        from tqdm import tqdm

        bar = tqdm(total=config.max_steps or None, initial=step, desc=f"train {mc.category}", dynamic_ncols=True)
    info: dict[str, float] = {}
    run_start = time.perf_counter() - elapsed
    last_ckpt = time.perf_counter()
    step_times: list[float] = []

    def progress_frac() -> float:
        return step / config.max_steps if config.max_steps else elapsed / budget_s

    def s_per_step() -> float | None:
        """Median step time of this call, or the resumed run's when this call took no step."""
        return float(np.median(step_times)) if step_times else prev_s_per_step

    def save_all() -> None:
        ranks.check_same(model)
        rngs = ranks.gather(torch.get_rng_state())  # every rank takes part; the leader writes
        if not ranks.leader:
            return
        stats = {"steps": step, "elapsed_s": elapsed, "num_samples": n, "num_clouds": num_clouds, "seed": config.seed,
                 "data_dir": str(config.data_dir), "s_per_step": s_per_step(), "processes": ranks.world,
                 "batch_size": B, "prep_s": prep_s, "last": info, **init_stats}
        ckpt_io.save(ckpt_path, model, stats)
        ckpt_io.atomic_torch_save({
            "train_config": config.to_dict(), "model": ckpt_io.checkpoint_dict(model, stats),
            "optimizer": opt.state_dict(), "step": step, "elapsed_s": elapsed,
            "torch_rng": rngs[0], "numpy_rng": rng.bit_generator.state, "world_size": ranks.world,
            "torch_rng_ranks": rngs if ranks.world > 1 else None,
            "batch_perm": None if perm is None else torch.from_numpy(np.asarray(perm, dtype=np.int64)), "batch_pos": pos,
            "cuda_rng": torch.cuda.get_rng_state(device) if device.type == "cuda" else None,
        }, state_path)

    try:
        # Rank 0's clock decides when to stop and to checkpoint, for every rank.
        while ranks.agree((config.max_steps == 0 or step < config.max_steps) and elapsed < budget_s):
            t0 = time.perf_counter()
            if stream is not None:
                batch = to_torch(next(stream), device)
            else:
                if pos + B > n:
                    perm, pos = rng.permutation(n), 0
                assert perm is not None
                idx = np.sort(perm[pos:pos + B])
                pos += B
                batch = to_torch(index_batch(data, ranks.share(idx)), device)
            if mc.jitter_std > 0:
                batch["points"] = batch["points"] + mc.jitter_std * torch.randn_like(batch["points"])
            lr = ranks.from_leader(cosine_lr(progress_frac(), config.lr, config.lr_min_factor))
            for g in opt.param_groups:
                g["lr"] = lr
            loss, info = model.compute_loss(batch)  # type: ignore[operator]
            opt.zero_grad(set_to_none=True)
            loss.backward()
            ranks.average_gradients(model.parameters())
            if config.grad_clip > 0:
                info["grad_norm"] = float(nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip))
            opt.step()
            step += 1
            elapsed = time.perf_counter() - run_start
            step_times.append(time.perf_counter() - t0)
            if step % config.log_every == 0 or step == 1:
                info = ranks.mean_info(info)
                row = {"step": step, "elapsed_s": round(elapsed, 2), "lr": lr, **info}
                if csv_file is not None:
                    if writer is None:
                        writer = csv.DictWriter(csv_file, fieldnames=list(row), extrasaction="ignore")
                        if new_csv:
                            writer.writeheader()
                    writer.writerow(row)
                    csv_file.flush()
            if bar is not None:
                bar.update(1)
                bar.set_postfix(loss=f"{info['loss']:.3f}", lr=f"{lr:.1e}")
            if ranks.agree(time.perf_counter() - last_ckpt > config.checkpoint_every_s):
                save_all()
                last_ckpt = time.perf_counter()
        save_all()
    finally:
        if csv_file is not None:
            csv_file.close()
        if bar is not None:
            bar.close()
    ranks.close()
    model.eval()
    return TrainResult(ckpt_path, step, elapsed, float(s_per_step() or "nan"), info)
