"""Training killed after a checkpoint and resumed: the loss log continues without repeats, and on
CPU the resumed losses equal an uninterrupted run's step for step."""
from __future__ import annotations

import csv

import pytest

from perception import checkpoint as ckpt_io
from perception.train import paths_for, train
from tests.perception.conftest import tiny_train
from tests.perception.synthetic import make_samples

STEPS = 8


class Killed(BaseException):
    """Stands in for SIGKILL: not an Exception, so nothing on the way catches it."""


@pytest.fixture(scope="module")
def samples():
    # 40 samples, batch 16: the batch order crosses an epoch boundary inside the run.
    return make_samples(40, seed=0, category="mug", num_points=300)


def _rows(out):
    with open(paths_for(out)[2], newline="") as f:
        return list(csv.DictReader(f))


def _losses(rows):
    return [{k: v for k, v in r.items() if k != "elapsed_s"} for r in rows]


@pytest.mark.parametrize("jitter", [0.0, 0.002])
def test_resumed_training_matches_uninterrupted_run(samples, tmp_path, monkeypatch, jitter):
    def config(out):
        cfg = tiny_train(out, max_steps=STEPS, log_every=1, checkpoint_every_s=0.0, num_threads=1)
        cfg.flow6d.jitter_std = jitter  # the point-noise draws come from the global torch RNG
        return cfg

    clean = tmp_path / "clean" / "mug.pt"
    train(config(clean), samples=samples)

    out = tmp_path / "killed" / "mug.pt"
    real_save, saves = ckpt_io.atomic_torch_save, []

    def save_then_die(obj, path):
        # The state is saved at step 3; steps 4 and 5 are logged but never checkpointed (the
        # kill comes before their save), as when a process dies between two checkpoints.
        if "step" not in obj:  # the model checkpoint beside the state
            return real_save(obj, path)
        saves.append(obj["step"])
        if obj["step"] <= 3:
            real_save(obj, path)
        if obj["step"] == 5:
            raise Killed

    monkeypatch.setattr(ckpt_io, "atomic_torch_save", save_then_die)
    with pytest.raises(Killed):
        train(config(out), samples=samples)
    monkeypatch.setattr(ckpt_io, "atomic_torch_save", real_save)
    assert saves == [1, 2, 3, 4, 5] and [int(r["step"]) for r in _rows(out)] == [1, 2, 3, 4, 5]

    train(config(out), samples=samples)
    rows = _rows(out)
    assert [int(r["step"]) for r in rows] == list(range(1, STEPS + 1))  # no repeated steps
    assert _losses(rows) == _losses(_rows(clean))  # bit for bit, as CSV text


@pytest.mark.filterwarnings("ignore:Detected pickle protocol:UserWarning")  # torch, on the pickle payload
@pytest.mark.parametrize("content", [b"", b"PK\x03\x04 truncated", b"\x80\x04cos\nsystem\n(S'true'\ntR."])
def test_unreadable_state_file_is_one_line_naming_it(samples, tmp_path, content):
    out = tmp_path / "mug.pt"
    state = paths_for(out)[1]
    state.write_bytes(content)  # empty, truncated, a pickle payload that would run code
    with pytest.raises(ValueError, match="is not a readable training state") as err:
        train(tiny_train(out, max_steps=2), samples=samples)
    assert str(state) in str(err.value) and "\n" not in str(err.value)


def test_temp_files_of_a_run_killed_while_saving_are_removed(samples, tmp_path):
    import subprocess
    import sys

    pid = int(subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                             text=True).stdout)  # a process that has exited: a killed writer
    out = tmp_path / "mug.pt"
    for name in (f".mug.pt.tmp-{pid}", f".mug.pt.state.tmp-{pid}"):
        (tmp_path / name).write_bytes(b"half a checkpoint")
    train(tiny_train(out, max_steps=1), samples=samples)
    assert not list(tmp_path.glob(".*.tmp-*"))
