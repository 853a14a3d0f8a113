"""Generate faults: a corrupt shard on resume and on read, a killed parent, litter, absurd sizes,
a failed user-object run followed by the corrected one."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import trimesh

from flow6d_cli.main import main
from sim import dataset
from sim.generate import GenerationConfig, generate
from sim.noise import DepthNoiseConfig

ROOT = Path(__file__).resolve().parents[2]


def small(num=8, **kw):
    return GenerationConfig(category="box", num=num, seed=3, shard_size=4, views_per_instance=2, num_instances=2,
                            noise=DepthNoiseConfig(enabled=False), points=256, **kw)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("objects")


@pytest.fixture(scope="module")
def reference(tmp_path_factory, cache):
    out = tmp_path_factory.mktemp("reference")
    generate(small(), out, cache_dir=cache)
    return {p.name: p.read_bytes() for p in out.glob("shard-*.npz")}


def _copy(reference, out):
    out.mkdir(parents=True, exist_ok=True)
    for name, data in reference.items():
        (out / name).write_bytes(data)


def test_manifest_records_each_shards_checksum(tmp_path, cache, reference):
    import hashlib

    generate(small(), tmp_path, cache_dir=cache)
    shards = json.loads((tmp_path / dataset.MANIFEST).read_text())["shards"]
    assert [s["sha256"] for s in shards] == [hashlib.sha256(reference[s["file"]]).hexdigest() for s in shards]


@pytest.mark.parametrize("damage", ["truncate", "flip a byte", "unlisted and truncated"])
def test_corrupt_shard_is_named_by_readers_and_rewritten_on_resume(tmp_path, cache, reference, damage):
    """The issue's row: resume accepted a truncated shard; evaluate/train then died in a BadZipFile traceback."""
    generate(small(), tmp_path, cache_dir=cache)
    shard = tmp_path / dataset.shard_name(1)
    data = shard.read_bytes()
    if damage == "flip a byte":
        i = len(data) // 2
        shard.write_bytes(data[:i] + bytes([data[i] ^ 0xFF]) + data[i + 1:])
    else:
        shard.write_bytes(data[: len(data) // 3])
    if damage.startswith("unlisted"):  # killed between writing the shard and listing it
        manifest = json.loads((tmp_path / dataset.MANIFEST).read_text())
        manifest["shards"] = [s for s in manifest["shards"] if s["index"] != 1]
        (tmp_path / dataset.MANIFEST).write_text(json.dumps(manifest))
    else:
        with pytest.raises(ValueError, match=rf"dataset shard {shard} is corrupt or truncated") as err:
            list(dataset.load(tmp_path))
        assert "\n" not in str(err.value)
    with pytest.warns(UserWarning, match="writing it again"):
        generate(small(), tmp_path, cache_dir=cache)
    assert shard.read_bytes() == reference[shard.name]
    assert len(list(dataset.load(tmp_path))) == 8


def test_cli_names_the_bad_shard_in_one_line(tmp_path, cache, reference, capsys):
    _copy(reference, tmp_path / "d")
    generate(small(), tmp_path / "d", cache_dir=cache)
    shard = tmp_path / "d" / dataset.shard_name(0)
    shard.write_bytes(shard.read_bytes()[:1000])
    code = main(["train", "--category", "box", "--data", str(tmp_path / "d"), "--out", str(tmp_path / "b.pt"),
                 "--debug", "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and str(shard) in err[0] and "corrupt or truncated" in err[0]


def test_absurd_num_is_refused_at_once(tmp_path):
    started = time.monotonic()
    with pytest.raises(ValueError, match="--num 1000000000000 would make 15625000000 shards"):
        generate(GenerationConfig(category="can", num=10**12), tmp_path / "x")
    assert time.monotonic() - started < 5
    assert not list((tmp_path / "x").glob("shard-*"))


def test_dataset_larger_than_the_free_space_is_refused_up_front(tmp_path, monkeypatch):
    import shutil
    from collections import namedtuple

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda path: usage(10**9, 10**9 - 10**6, 10**6))  # 1 MB free
    with pytest.raises(ValueError, match=r"--num 1000 needs at least 0\.0133 GB but .* has 0\.001 GB free"):
        generate(GenerationConfig(category="can", num=1000), tmp_path / "x")


def test_full_disk_is_one_line_naming_the_file_and_leaves_no_temp(tmp_path, cache, monkeypatch, capsys):
    import errno

    real = os.fsync
    calls = []

    def full(fd):
        calls.append(fd)
        if len(calls) == 2:  # the first shard (after the initial manifest)
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd)

    monkeypatch.setattr(os, "fsync", full)
    out = tmp_path / "d"
    args = ["generate", "--category", "box", "--num", "8", "--seed", "3", "--shard-size", "4", "--instances", "2",
            "--noise", "off", "--points", "256", "--out", str(out), "--cache-dir", str(cache)]
    assert main(args) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if "error" in line]  # not the progress bar
    assert len(err) == 1 and "No space left on device" in err[0] and str(out / dataset.shard_name(0)) in err[0]
    assert err[0].startswith("flow6d generate: error: ")
    assert not list(out.glob(".*.tmp-*"))
    monkeypatch.setattr(os, "fsync", real)
    assert main(args) == 0  # space freed: the same command completes
    assert len(dataset.load(out)) == 8


def test_full_disk_in_the_benchmark_log_names_it(tmp_path, monkeypatch):
    import errno

    from grasping.benchmark import benchmark
    from tests.faults.helpers import fake_episode

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError, match=rf"cannot write {tmp_path / 'b.jsonl'}: No space left on device"):
        benchmark(["box"], 2, 0, log_path=tmp_path / "b.jsonl", episode_fn=fake_episode)


def test_stale_temps_of_dead_writers_are_removed(tmp_path, cache, reference):
    out = tmp_path / "d"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    pid = int(dead.stdout)  # exited: a killed writer
    out.mkdir()
    (out / f".shard-00000.npz.tmp-{pid}").write_bytes(b"half")
    (out / f".manifest.json.tmp-{pid}").write_text("{")
    box_cache = tmp_path / "objects" / "box"
    (box_cache / f".17.tmp-{pid}-abc").mkdir(parents=True)
    (box_cache / f".17.tmp-{pid}-abc" / "mesh.obj").write_text("v 0 0 0")
    (out / f".shard-00001.npz.tmp-{os.getppid()}").write_bytes(b"alive")  # a live writer's: kept
    generate(small(), out, cache_dir=tmp_path / "objects")
    assert sorted(p.name for p in out.glob(".*.tmp-*")) == [f".shard-00001.npz.tmp-{os.getppid()}"]
    assert not list(box_cache.glob(".*.tmp-*"))


def test_failed_user_object_run_does_not_block_the_corrected_retry(tmp_path, cache, monkeypatch):
    """The issue's row: a failed run left a manifest that refused the corrected command."""
    path = tmp_path / "tea.stl"
    trimesh.creation.box((120.0, 80.0, 60.0)).export(path)  # millimetres
    out = tmp_path / "d"
    base = ["generate", "--category", "box", "--num", "4", "--shard-size", "4", "--noise", "off", "--points", "256",
            "--object", str(path), "--out", str(out)]
    assert main(base) == 2  # 150 m across at scale 1: refused with a hint
    # Whatever failed later (here: a sampler that raises) must not block the retry either.
    import sim.generate as gen

    real = gen.shard_samples

    def fails(*a, **k):
        raise RuntimeError("instance never visible; check the camera ranges")

    monkeypatch.setattr(gen, "shard_samples", fails)
    assert main(base + ["--object-scale", "0.01"]) == 2
    monkeypatch.setattr(gen, "shard_samples", real)
    assert main(base + ["--object-scale", "0.001"]) == 0
    assert len(dataset.load(out)) == 4


def _descendants(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        for task in Path(f"/proc/{p}/task").glob("*"):
            kids = (task / "children").read_text().split() if (task / "children").exists() else []
            out += [int(k) for k in kids]
            todo += [int(k) for k in kids]
    return out


def _running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, IndexError):
        return False
    return state not in ("Z", "X")


@pytest.mark.slow  # ~20 s: two spawned workers import the simulator before they render
@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs Linux /proc")
def test_workers_exit_when_generate_parent_is_killed(tmp_path):
    """The issue's row: workers went on for about 60 s after `kill -9` of the parent, writing shards."""
    out = tmp_path / "d"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    # Long shards: a worker is still rendering its first one when the parent dies.
    proc = subprocess.Popen([sys.executable, "-m", "flow6d_cli.main", "generate", "--category", "box", "--num", "400",
                             "--shard-size", "200", "--instances", "4", "--noise", "off", "--points", "256",
                             "--workers", "2", "--out", str(out)], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    # Instance folders appear in the cache once a worker has begun its shard.
    while time.monotonic() < deadline and not any((out / "objects" / "box").glob("[0-9]*")):
        time.sleep(0.05)
    workers = _descendants(proc.pid)
    assert len(workers) >= 2 and proc.poll() is None
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and any(_running(w) for w in workers):
        time.sleep(0.05)
    alive = [w for w in workers if _running(w)]
    for w in alive:  # do not leave them behind if the test fails
        os.kill(w, signal.SIGKILL)
    assert not alive, "workers outlived their parent"
    assert not list(out.glob("shard-*.npz"))  # nothing written after the parent died
