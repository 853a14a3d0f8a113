"""Where logged data goes: a `Recorder` owning its own rerun stream, or a `NullRecorder` that drops it.

Every logging function in this package takes either one as its first argument and returns at once
when `rec.enabled` is false, so code paths with recording off do no rerun or numpy work at all.
"""
from __future__ import annotations

import uuid
from pathlib import Path
from types import TracebackType
from typing import Protocol

import rerun as rr
import rerun.blueprint as rrb

from recording import paths
from recording.blueprint import default_blueprint

APPLICATION_ID = "flow6d-grasp"
DEFAULT_PORT = 9876


class RecorderLike(Protocol):
    """What the logging functions need from a recorder; `Recorder` and `NullRecorder` both fit."""

    enabled: bool

    def set_time(self, timeline: str, *, sequence: int | None = None, duration: float | None = None) -> None: ...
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
        spawn: start a rerun viewer process and stream to it (needs a display).
        application_id: groups recordings in the viewer; the blueprint is stored per application.
        recording_id: fixed id (for reproducible files); a fresh random one when None.
        name: human-readable recording name shown in the viewer.
        blueprint: the layout; `default_blueprint()` when None.
        port: the viewer's gRPC port when `spawn` is true.

    Raises:
        ValueError: neither `save` nor `spawn` was asked for (use `NullRecorder` for that).
        OSError: the .rrd file cannot be created.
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
        blueprint: rrb.Blueprint | None = None,
        port: int = DEFAULT_PORT,
    ) -> None:
        if save is None and not spawn:
            raise ValueError("Recorder needs a save path or spawn=True; use NullRecorder to record nothing.")
        self.path = Path(save) if save is not None else None
        self.stream = rr.RecordingStream(application_id, recording_id=recording_id or uuid.uuid4().hex)
        self._closed = False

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
            self.stream.set_sinks(*sinks, default_blueprint=blueprint or default_blueprint())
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
        self.stream.disable_timeline(timeline)

    # --- data ------------------------------------------------------------------------------
    def log(self, path: str, *archetypes: rr.AsComponents, static: bool = False) -> None:
        """Log rerun archetypes at `path`; only this package's logging functions call it.

        Raises:
            RuntimeError: the recorder was closed (the data would go nowhere).
        """
        if self._closed:
            raise RuntimeError(f"recorder is closed; cannot log {path!r}.")
        self.stream.log(path, *archetypes, static=static)

    def flush(self) -> None:
        """Block until everything logged so far has reached the sinks."""
        self.stream.flush()

    def close(self) -> None:
        """Flush and detach the sinks; the .rrd file is complete (footer written) afterwards."""
        if self._closed:
            return
        self.stream.flush()
        # Dropping the sinks finalizes the file sink, so the file is readable without waiting
        # for the stream to be garbage-collected.
        self.stream.disconnect()
        self._closed = True

    def __enter__(self) -> Recorder:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        # Close on errors too: a recording of a run that crashed is the one most worth reading.
        self.close()


def open_recorder(
    save: str | Path | None = None,
    *,
    spawn: bool = False,
    name: str | None = None,
    timeline: str = paths.SAMPLE,
) -> Recorder | NullRecorder:
    """The recorder a command asked for: a `Recorder` for `--record`/`--spawn`, else a `NullRecorder`.

    Args:
        save: the `--record FILE.rrd` value, or None.
        spawn: the `--spawn` flag.
        name: recording name shown in the viewer.
        timeline: the timeline the viewer's time panel starts on.
    """
    if save is None and not spawn:
        return NullRecorder()
    return Recorder(save, spawn=spawn, name=name, blueprint=default_blueprint(timeline))
