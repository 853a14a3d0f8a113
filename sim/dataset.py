"""The on-disk dataset: a folder of uncompressed .npz shards plus `manifest.json`.

Layout of DIR:
    manifest.json         format version, generator version, full config, seed, shard list
                          (index, file, count, sha256 of each shard)
    shard-00000.npz       arrays stacked over the shard's samples (first axis), no pickles
    shard-00001.npz ...

Each sample (one item of `load(DIR)`) is a dict:
    points        (N, 3) float32  camera frame (OpenCV), metres
    part_labels   (N,)   int8     part index of each point (0 = root part; -1 off the object)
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
    visib_fract   float32         visible pixels / pixels of the object rendered alone (BOP)
    foreign_fraction float32      fraction of the points not on the object (mask errors)
    scene_id      int             the sample's scene, unique in the dataset
    object_index  int             the object's index in its scene (0: the target)
    num_objects   int             objects on the table
    rest_pose     str             "upright" | "tilted" | "side" | "upside_down"

Shards are written atomically (temp file + fsync + rename) with fixed zip timestamps, so the same
seed gives byte-identical files. A damaged shard is reported in one line naming it.
"""
from __future__ import annotations

import hashlib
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


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """`data` to `path` via a temp file beside it (fsynced, then renamed): readers see the old
    file or the whole new one. An OSError (a full disk) names `path` and leaves no temp file."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise OSError(exc.errno, f"cannot write {path}: {exc.strerror or exc}") from None
        raise


def write_npz_atomic(path: Path, arrays: dict[str, np.ndarray]) -> str:
    """Write `arrays` as an uncompressed .npz at `path` atomically and byte-reproducibly.

    Returns:
        The file's sha256 (hex), as the manifest records it.
    """
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_STORED) as zf:
        for key in sorted(arrays):
            array = io.BytesIO()
            np.lib.format.write_array(array, np.ascontiguousarray(arrays[key]), allow_pickle=False)
            info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.external_attr = 0o644 << 16
            zf.writestr(info, array.getvalue())
    data = buffer.getvalue()
    write_bytes_atomic(Path(path), data)
    return hashlib.sha256(data).hexdigest()


def write_json_atomic(path: Path, data: dict[str, Any]) -> None:
    write_bytes_atomic(Path(path), (json.dumps(data, indent=2, sort_keys=True) + "\n").encode())


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def shard_problem(path: Path, count: int, sha256: str | None = None) -> str | None:
    """Why the shard at `path` is not a whole shard of `count` samples, or None when it is.

    With `sha256` (the manifest's) the file must match it; without (a shard the manifest does not
    list yet, or an older manifest) every member's zip CRC and the sample count are checked.
    """
    try:
        if sha256 is not None:
            return None if file_sha256(path) == sha256 else "its checksum differs from the manifest's"
        with zipfile.ZipFile(path) as zf:
            bad = zf.testzip()
            if bad is not None:
                return f"member {bad} fails its CRC check"
        with np.load(path, allow_pickle=False) as npz:
            n = npz["points"].shape[0] if "points" in npz.files else -1
        return None if n == count else f"it holds {n} samples, not {count}"
    except (OSError, zipfile.BadZipFile, ValueError, EOFError, KeyError) as exc:
        return f"it is not a readable shard ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"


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
        with _open_shard(self._files[k]) as npz:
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

    def shard_ranges(self) -> list[tuple[int, int]]:
        """(start, stop) sample indices of every shard, in order."""
        return [(int(a), int(b)) for a, b in zip(self._offsets[:-1], self._offsets[1:])]

    def keep_shards(self, count: int) -> None:
        """Keep up to `count` shards in memory (reading in shard-local order wants a few more)."""
        self._cache_shards = max(1, int(count))

    def column(self, key: str) -> np.ndarray:
        """One field for all samples, concatenated in dataset order: (M, ...)."""
        parts = []
        for f in self._files:
            with _open_shard(f) as npz:
                if key not in npz.files:
                    raise KeyError(f"{f.name} has no field {key!r}; fields: {sorted(npz.files)}")
                parts.append(npz[key])
        return np.concatenate(parts)


class _open_shard:
    """`np.load` of a shard whose failures (truncated, corrupt, missing) are one line naming it."""

    def __init__(self, path: Path):
        self.path = path
        self.npz: Any = None

    def __enter__(self) -> _LazyShard:
        try:
            self.npz = np.load(self.path, allow_pickle=False)
        except FileNotFoundError:
            raise FileNotFoundError(f"dataset shard {self.path} is missing; rerun the same `flow6d generate` "
                                    "to write it") from None
        except (OSError, zipfile.BadZipFile, ValueError, EOFError) as exc:
            raise _bad_shard(self.path, exc) from None
        return _LazyShard(self.npz, self.path)

    def __exit__(self, *exc: Any) -> None:
        self.npz.close()


class _LazyShard:
    """The open npz; reading a member that turns out damaged raises the same one-line error."""

    def __init__(self, npz: Any, path: Path):
        self._npz, self._path, self.files = npz, path, npz.files

    def __getitem__(self, key: str) -> np.ndarray:
        try:
            return self._npz[key]
        except (OSError, zipfile.BadZipFile, ValueError, EOFError) as exc:
            raise _bad_shard(self._path, exc) from None


def _bad_shard(path: Path, exc: BaseException) -> ValueError:
    detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return ValueError(f"dataset shard {path} is corrupt or truncated ({detail}); rerun the same "
                      "`flow6d generate` command to rewrite it")


def load(directory: str | os.PathLike) -> ShardedDataset:
    """Open a dataset folder written by `flow6d generate` (see the module docstring)."""
    return ShardedDataset(directory)
