"""Recorder life cycle, and recording off costing nothing."""
from __future__ import annotations

import sys

import numpy as np
import pytest
import rerun as rr

import recording as rec_api
from recording import NullRecorder, Recorder, open_recorder, paths, read_entities, read_recording
from recording import recorder as recorder_module
from tests.recording.synthetic import make_images, make_sample


def _count_calls(fn) -> tuple[int, int]:
    """(Python calls, C calls) made while running `fn()`, `fn` itself excluded."""
    counts = {"call": 0, "c_call": 0}

    def profiler(frame, event, arg):
        if event in counts:
            counts[event] += 1

    sys.setprofile(profiler)
    try:
        fn()
    finally:
        sys.setprofile(None)
    # The outer lambda is one Python call; the logging function it calls is another.
    return counts["call"] - 2, counts["c_call"] - 1  # minus the sys.setprofile(None) C call


def test_null_recorder_does_no_work():
    rng = np.random.default_rng(0)
    sample = make_sample(rng)
    depth, seg = make_images(rng)
    null = NullRecorder()
    # Arguments are built up front so only the logging call itself is profiled.
    T, ones3, ones, probs, traj = (np.tile(np.eye(4), (50, 1, 1)), np.ones((50, 3)), np.ones(50),
                                   np.ones((10, 6, 60)), np.ones((10, 6)))
    verts, faces, timing = np.zeros((3, 3)), np.zeros((1, 3)), paths.timing("dfm")
    calls = {
        "log_sample": lambda: rec_api.log_sample(null, sample, depth, seg, index=0),
        "log_boxes": lambda: rec_api.log_boxes(null, paths.EST_BOXES, T, ones3),
        "log_pose_frames": lambda: rec_api.log_pose_frames(null, paths.GRASP_CANDIDATES, T),
        "log_grippers": lambda: rec_api.log_grippers(null, paths.GRASP_CHOSEN, T, ones),
        "log_bin_distributions": lambda: rec_api.log_bin_distributions(null, paths.ESTIMATOR_DFM, probs),
        "log_scalar_trajectory": lambda: rec_api.log_scalar_trajectory(null, timing, traj),
        "log_scalar": lambda: rec_api.log_scalar(null, timing, 1.0),
        "log_mesh": lambda: rec_api.log_mesh(null, "m", verts, faces),
        "log_transform": lambda: rec_api.log_transform(null, "m", T[0]),
    }
    for name, call in calls.items():
        # No numpy conversion, no geometry, no rerun: the function returns on its first line.
        assert _count_calls(call) == (0, 0), name


def test_call_counter_sees_real_work(tmp_path):
    # Guards the test above: with a live recorder the same counter must see calls.
    value = np.ones(3)
    with Recorder(tmp_path / "c.rrd") as rec:
        py_calls, c_calls = _count_calls(lambda: rec_api.log_scalar(rec, "x", value))
    assert py_calls > 0 and c_calls > 0


def test_open_recorder_off_is_null_and_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rec = open_recorder(None, kind="evaluate")
    assert isinstance(rec, NullRecorder) and not rec.enabled
    with rec:
        rec.set_sample(0)
        rec_api.log_sample(rec, make_sample(np.random.default_rng(0)), index=0)
    assert list(tmp_path.iterdir()) == []


def test_recorder_needs_a_sink():
    with pytest.raises(ValueError, match="NullRecorder"):
        Recorder()


def test_file_is_complete_after_close(tmp_path):
    rrd = tmp_path / "a" / "b" / "x.rrd"
    rec = open_recorder(rrd, name="closing", kind="evaluate")
    assert isinstance(rec, Recorder)
    rec_api.log_scalar(rec, paths.timing("total"), 1.0)
    rec.close()
    rec.close()  # idempotent
    # The footer (chunk manifest) is written: the lazy store only opens complete files.
    assert len(rr.chunk.RrdReader(rrd).store()) > 0
    assert read_entities(rrd) == {paths.timing("total"): 1}
    with pytest.raises(RuntimeError, match="closed"):
        rec_api.log_scalar(rec, paths.timing("total"), 2.0)


def test_context_manager_closes_on_error(tmp_path):
    rrd = tmp_path / "crash.rrd"
    with pytest.raises(KeyError), Recorder(rrd) as rec:
        rec_api.log_text(rec, paths.EPISODE_PHASE, "grasp")
        raise KeyError("boom")
    assert read_entities(rrd) == {paths.EPISODE_PHASE: 1}


def test_unwritable_path_is_an_os_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(OSError):
        Recorder(blocker / "x.rrd")


def test_set_time_needs_exactly_one_kind(tmp_path):
    with Recorder(tmp_path / "t.rrd") as rec:
        with pytest.raises(ValueError, match="exactly one"):
            rec.set_time(paths.SAMPLE)
        with pytest.raises(ValueError, match="exactly one"):
            rec.set_time(paths.SIM_TIME, sequence=1, duration=1.0)


def test_private_stream_leaves_global_recording_alone(tmp_path):
    before = rr.get_global_data_recording()
    with Recorder(tmp_path / "g.rrd"):
        assert rr.get_global_data_recording() is before
        assert rr.get_thread_local_data_recording() is None


def test_spawn_streams_to_viewer_and_file(tmp_path, monkeypatch):
    # No viewer is started here: check the wiring (viewer spawned unconnected, then both sinks).
    monkeypatch.setattr(recorder_module, "has_display", lambda: True)
    spawned, sinks = [], []
    monkeypatch.setattr(rr.RecordingStream, "spawn", lambda self, **kw: spawned.append(kw))
    monkeypatch.setattr(rr.RecordingStream, "set_sinks", lambda self, *s, **kw: sinks.extend(s))
    rec = Recorder(tmp_path / "s.rrd", spawn=True, port=9999)
    rec.close()
    assert spawned == [{"port": 9999, "connect": False}]
    assert [type(s) for s in sinks] == [rr.GrpcSink, rr.FileSink]


def test_recording_and_application_ids(tmp_path):
    rrd = tmp_path / "ids.rrd"
    with Recorder(rrd, recording_id="fixed-id", application_id="flow6d-test") as rec:
        rec_api.log_scalar(rec, "x", 0.0)
    s = read_recording(rrd)
    assert (s.application_id, s.recording_id) == ("flow6d-test", "fixed-id")
    assert "x" in s and "__properties" not in s.entities


def test_spawn_without_display(tmp_path, monkeypatch, caplog):
    monkeypatch.setattr(recorder_module, "has_display", lambda: False)
    monkeypatch.setattr(rr.RecordingStream, "spawn", lambda self, **kw: pytest.fail("spawned without a display"))
    with pytest.raises(RuntimeError, match="no display"):
        Recorder(spawn=True)
    # With a file to write, the viewer is skipped and the file still written.
    rrd = tmp_path / "headless.rrd"
    with caplog.at_level("WARNING"), Recorder(rrd, spawn=True) as rec:
        rec_api.log_scalar(rec, "x", 1.0)
    assert "not spawning" in caplog.text
    assert read_entities(rrd) == {"x": 1}


def test_rerun_off_environment_records_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv("RERUN", "off")
    rrd = tmp_path / "off.rrd"
    with Recorder(rrd) as rec:
        assert not rec.enabled
        rec.set_sample(0)
        rec_api.log_sample(rec, make_sample(np.random.default_rng(0)), index=0)
    assert not rrd.exists()


def test_each_kind_has_its_layout_and_an_unknown_kind_is_refused(tmp_path):
    from recording import RECORDING_KINDS, blueprint

    assert RECORDING_KINDS == ("generate", "evaluate", "episode", "benchmark")
    with pytest.raises(ValueError, match="recording kind must be one of"):
        blueprint("benchmarks")
    with pytest.raises(ValueError, match="recording kind must be one of"):
        Recorder(tmp_path / "x.rrd", kind="benchmarks")
    assert not (tmp_path / "x.rrd").exists()
