"""Where logged data goes: a `Recorder` owning its own rerun stream, or a `NullRecorder` that drops it.

Every logging function in this package takes either one as its first argument and returns at once
when `rec.enabled` is false, so code paths with recording off do no rerun or numpy work at all.
"""
from __future__ import annotations

import logging
import os
import sys
import uuid
from pathlib import Path
from types import TracebackType
from typing import Protocol

import rerun as rr
import rerun.blueprint as rrb

from recording import paths
from recording.blueprint import RecordingKind, blueprint as layout_of

APPLICATION_ID = "flow6d-grasp"
DEFAULT_PORT = 9876

_logger = logging.getLogger(__name__)


class RecorderLike(Protocol):
    """What the logging functions need from a recorder; `Recorder` and `NullRecorder` both fit."""

    enabled: bool

    def set_time(self, timeline: str, *, sequence: int | None = None, duration: float | None = None) -> None: ...
    def set_sample(self, index: int) -> None: ...
    def set_control_step(self, step: int, sim_time: float | None = None) -> None: ...
    def disable_timeline(self, timeline: str) -> None: ...
    def log(self, path: str, *archetypes: rr.AsComponents, static: bool = False) -> None: ...
    def flush(self) -> None: ...
    def close(self) -> None: ...


class NullRecorder:
    """Recording switched off: same methods as `Recorder`, each a no-op, no rerun state at all."""

    enabled: bool = False

    def set_time(self, timeline: str, *, sequence: int | None = None, duration: float | None = None) -> None:
        pass

    def set_sample(self, index: int) -> None:
        pass

    def set_control_step(self, step: int, sim_time: float | None = None) -> None:
        pass

    def disable_timeline(self, timeline: str) -> None:
        pass

    def log(self, path: str, *archetypes: rr.AsComponents, static: bool = False) -> None:
        pass

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass

    def __enter__(self) -> NullRecorder:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        pass


class Recorder:
    """A rerun recording written to an .rrd file (headless) and/or streamed to a spawned viewer.

    The recorder owns a private `rr.RecordingStream`, never the global one, so several recorders
    (or a library that uses rerun's global stream) cannot mix their data.

    Args:
        save: path of the .rrd file to write; its parent folders are created. None writes no file.
        spawn: start a rerun viewer process and stream to it. Without a display (Linux with
            neither DISPLAY nor WAYLAND_DISPLAY) the viewer is skipped with a warning when a file
            is being written, and is an error otherwise.
        application_id: groups recordings in the viewer; the blueprint is stored per application.
        recording_id: fixed id (for reproducible files); a fresh random one when None.
        name: human-readable recording name shown in the viewer.
        kind: which layout the viewer opens with (`recording.blueprint`): generate, evaluate,
            episode or benchmark.
        blueprint: a layout of your own instead of the kind's.
        port: the viewer's gRPC port when `spawn` is true.

    Raises:
        ValueError: neither `save` nor `spawn` was asked for (use `NullRecorder` for that).
        OSError: the .rrd file cannot be created.
        RuntimeError: `spawn` without `save` where there is no display.
    """

    enabled: bool = True

    def __init__(
        self,
        save: str | Path | None = None,
        *,
        spawn: bool = False,
        application_id: str = APPLICATION_ID,
        recording_id: str | None = None,
        name: str | None = None,
        kind: RecordingKind = "evaluate",
        blueprint: rrb.Blueprint | None = None,
        port: int = DEFAULT_PORT,
    ) -> None:
        layout = blueprint if blueprint is not None else layout_of(kind)  # an unknown kind fails before any file
        if save is None and not spawn:
            raise ValueError("Recorder needs a save path or spawn=True; use NullRecorder to record nothing.")
        if spawn and not has_display():
            if save is None:
                raise RuntimeError("cannot spawn a rerun viewer: no display (DISPLAY/WAYLAND_DISPLAY unset); "
                                   "write a file with --record FILE.rrd instead.")
            # A viewer that cannot start would stall startup and then fail every flush.
            _logger.warning("no display: not spawning a rerun viewer; writing %s only.", save)
            spawn = False
        self.spawned = spawn
        self.path = Path(save) if save is not None else None
        self.stream = rr.RecordingStream(application_id, recording_id=recording_id or uuid.uuid4().hex)
        self._closed = False
        # RERUN=off in the environment disables the stream: then this recorder behaves like a
        # NullRecorder (rerun would otherwise warn on every call).
        self.enabled = bool(self.stream.is_enabled())
        if not self.enabled:
            _logger.warning("rerun is disabled (RERUN=off): recording nothing.")
            self.spawned = False
            return

        sinks: list[rr.FileSink | rr.GrpcSink] = []
        if spawn:
            # Start the viewer without connecting, then attach it next to the file sink: `save`
            # and `connect_grpc` each replace the stream's sinks, so only set_sinks gives both.
            self.stream.spawn(port=port, connect=False)
            sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{port}/proxy"))
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(self.path))
        try:
            self.stream.set_sinks(*sinks, default_blueprint=layout)
        except RuntimeError as e:  # rerun reports an unwritable file as a RuntimeError
            raise OSError(f"cannot write recording {self.path}: {e}") from e
        if name is not None:
            self.stream.send_recording_name(name)

    # --- time ------------------------------------------------------------------------------
    def set_time(self, timeline: str, *, sequence: int | None = None, duration: float | None = None) -> None:
        """Set the current time on one timeline for everything logged afterwards.

        Args:
            timeline: a timeline name from `recording.paths`.
            sequence: an integer index (sample, control step, flow step).
            duration: seconds (simulated time).
        """
        if (sequence is None) == (duration is None):
            raise ValueError(f"give exactly one of sequence or duration for timeline {timeline!r}.")
        if not self.enabled:
            return
        if sequence is not None:
            self.stream.set_time(timeline, sequence=int(sequence))
        else:
            self.stream.set_time(timeline, duration=float(duration))

    def set_sample(self, index: int) -> None:
        """Dataset sample `index` on the `sample` timeline."""
        self.set_time(paths.SAMPLE, sequence=index)

    def set_control_step(self, step: int, sim_time: float | None = None) -> None:
        """Controller step on `control_step` and, when given, simulated seconds on `sim_time`."""
        self.set_time(paths.CONTROL_STEP, sequence=step)
        if sim_time is not None:
            self.set_time(paths.SIM_TIME, duration=sim_time)

    def disable_timeline(self, timeline: str) -> None:
        """Stop stamping later logs with `timeline` (e.g. after the per-step flow logs)."""
        if self.enabled:
            self.stream.disable_timeline(timeline)

    # --- data ------------------------------------------------------------------------------
    def log(self, path: str, *archetypes: rr.AsComponents, static: bool = False) -> None:
        """Log rerun archetypes at `path`; only this package's logging functions call it.

        Raises:
            RuntimeError: the recorder was closed (the data would go nowhere).
        """
        if self._closed:
            raise RuntimeError(f"recorder is closed; cannot log {path!r}.")
        if self.enabled:
            self.stream.log(path, *archetypes, static=static)

    def flush(self) -> None:
        """Block until everything logged so far has reached the sinks."""
        if self.enabled and not self._closed:
            self.stream.flush()

    def close(self) -> None:
        """Flush and detach the sinks; the .rrd file is complete (footer written) afterwards."""
        if self._closed:
            return
        self._closed = True
        if not self.enabled:
            return
        error: RuntimeError | None = None
        try:
            self.stream.flush()
        except RuntimeError as e:  # e.g. the viewer is gone or never came up
            error = e
        # Dropping the sinks finalizes the file sink, so the file is readable without waiting
        # for the stream to be garbage-collected; done even after a failed flush.
        self.stream.disconnect()
        if error is not None:
            if not self.spawned:
                raise error
            # A lost viewer must not fail a run whose file was written.
            _logger.warning("rerun viewer stream failed: %s", error)

    def __enter__(self) -> Recorder:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        # Close on errors too: a recording of a run that crashed is the one most worth reading.
        self.close()


def has_display() -> bool:
    """Whether a viewer window can open: always off Linux, else when X11 or Wayland is set up."""
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def open_recorder(
    save: str | Path | None = None,
    *,
    spawn: bool = False,
    name: str | None = None,
    kind: RecordingKind,
) -> Recorder | NullRecorder:
    """The recorder a command asked for: a `Recorder` for `--record`/`--spawn`, else a `NullRecorder`.

    Args:
        save: the `--record FILE.rrd` value, or None.
        spawn: the `--spawn` flag.
        name: recording name shown in the viewer.
        kind: the recording's kind, which picks its layout (`recording.blueprint`).
    """
    if save is None and not spawn:
        return NullRecorder()
    return Recorder(save, spawn=spawn, name=name, kind=kind)
