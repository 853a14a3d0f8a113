"""The on-disk dataset: a folder of uncompressed .npz shards plus `manifest.json`.

Layout of DIR:
    manifest.json         format version, generator version, full config, seed, shard list
    shard-00000.npz       arrays stacked over the shard's samples (first axis), no pickles
    shard-00001.npz ...

Each sample (one item of `load(DIR)`) is a dict:
    points        (N, 3) float32  camera frame (OpenCV), metres
    part_labels   (N,)   int8     part index of each point (0 = root part)
    T_cam_part    (P, 4, 4) float64 pose of each part's box frame
    part_extents  (P, 3) float32  part box sizes (rest state, part frame)
    joint_type    (J,)   str      "revolute" | "prismatic"
    joint_axis    (J, 3) float64  unit axes, camera frame
    joint_origin  (J, 3) float64  a point on each axis, camera frame
    joint_state   (J,)   float64  radians (revolute) or metres (prismatic)
    category      str
    instance_id   int
    handle_visible bool           mug handle in view (True for categories without a handle)
    intrinsics    (3, 3) float64
    T_world_cam   (4, 4) float64  camera extrinsics (world z is up)
    T_cam_obj     (4, 4) float64  pose of the whole object's canonical frame
    extents       (3,)   float32  whole-object rest-state box
    num_visible   int             object pixels with valid depth before resampling to N

Shards are written atomically (temp file + rename) with fixed zip timestamps, so the same seed
gives byte-identical files.
"""
from __future__ import annotations

import io
import json
import os
import zipfile
from collections import OrderedDict
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np

FORMAT_VERSION = 1
MANIFEST = "manifest.json"
SCALAR_KEYS = ("category", "instance_id", "handle_visible", "num_visible")


def shard_name(index: int) -> str:
    return f"shard-{index:05d}.npz"


def write_npz_atomic(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write `arrays` as an uncompressed .npz at `path` atomically and byte-reproducibly."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_STORED) as zf:
            for key in sorted(arrays):
                buffer = io.BytesIO()
                np.lib.format.write_array(buffer, np.ascontiguousarray(arrays[key]), allow_pickle=False)
                info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
                info.external_attr = 0o644 << 16
                zf.writestr(info, buffer.getvalue())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_json_atomic(path: Path, data: dict[str, Any]) -> None:
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)


def stack_samples(samples: Sequence[dict[str, Any]]) -> dict[str, np.ndarray]:
    """Stack per-sample dicts into shard arrays (first axis = sample)."""
    if not samples:
        raise ValueError("cannot write an empty shard")
    return {key: np.stack([np.asarray(s[key]) for s in samples]) for key in samples[0]}


def read_manifest(directory: Path) -> dict[str, Any]:
    path = Path(directory) / MANIFEST
    if not path.is_file():
        raise FileNotFoundError(f"{directory} is not a dataset: no {MANIFEST} (create one with `flow6d generate`)")
    manifest = json.loads(path.read_text())
    if manifest.get("format_version") != FORMAT_VERSION:
        raise ValueError(
            f"{path}: dataset format version {manifest.get('format_version')} is not supported (expected {FORMAT_VERSION})"
        )
    return manifest


class ShardedDataset(Sequence):
    """Random access over a dataset folder; usable directly as a torch `Dataset`.

    Shards are read lazily and a few are kept in memory. `column(key)` loads one field of every
    sample as a single array, which is what training loops want.
    """

    def __init__(self, directory: str | os.PathLike, cache_shards: int = 4):
        self.directory = Path(directory)
        self.manifest = read_manifest(self.directory)
        shards = sorted(self.manifest["shards"], key=lambda s: s["index"])
        self._files = [self.directory / s["file"] for s in shards]
        counts = np.array([s["count"] for s in shards], dtype=np.int64)
        self._offsets = np.concatenate([[0], np.cumsum(counts)])
        self._cache: OrderedDict[int, dict[str, np.ndarray]] = OrderedDict()
        self._cache_shards = cache_shards

    @property
    def category(self) -> str:
        return self.manifest["config"]["category"]

    def __len__(self) -> int:
        return int(self._offsets[-1])

    def _shard(self, k: int) -> dict[str, np.ndarray]:
        if k in self._cache:
            self._cache.move_to_end(k)
            return self._cache[k]
        with np.load(self._files[k], allow_pickle=False) as npz:
            arrays = {key: npz[key] for key in npz.files}
        self._cache[k] = arrays
        while len(self._cache) > self._cache_shards:
            self._cache.popitem(last=False)
        return arrays

    def __getitem__(self, index: int) -> dict[str, Any]:  # type: ignore[override]
        if not isinstance(index, (int, np.integer)):
            raise TypeError(f"dataset index must be an integer. Got {type(index).__name__}.")
        if index < 0:
            index += len(self)
        if not 0 <= index < len(self):
            raise IndexError(f"index {index} out of range for a dataset of {len(self)} samples")
        k = int(np.searchsorted(self._offsets, index, side="right") - 1)
        arrays = self._shard(k)
        i = index - int(self._offsets[k])
        item = {key: value[i] for key, value in arrays.items()}
        for key in SCALAR_KEYS:
            if key in item:
                item[key] = item[key].item()
        return item

    def __iter__(self) -> Iterator[dict[str, Any]]:
        for i in range(len(self)):
            yield self[i]

    def column(self, key: str) -> np.ndarray:
        """One field for all samples, concatenated in dataset order: (M, ...)."""
        parts = []
        for f in self._files:
            with np.load(f, allow_pickle=False) as npz:
                if key not in npz.files:
                    raise KeyError(f"{f.name} has no field {key!r}; fields: {sorted(npz.files)}")
                parts.append(npz[key])
        return np.concatenate(parts)


def load(directory: str | os.PathLike) -> ShardedDataset:
    """Open a dataset folder written by `flow6d generate` (see the module docstring)."""
    return ShardedDataset(directory)
