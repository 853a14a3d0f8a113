"""Read a saved .rrd back with rerun's own reader: which entities, how many rows and instances.

Uses `rerun.chunk.RrdReader` (rerun 0.41): `RrdReader(path).recordings()` / `.blueprints()` list
the stores in the file, `.stream(store=...).to_chunks()` yields every chunk, and each chunk's
`to_record_batch()` is an Arrow batch whose columns are tagged `rerun:kind` = control (row id),
index (one column per timeline) or data (one list column per component, one list per row).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
from rerun.chunk import Chunk, RrdReader

# Entities rerun writes on its own (recording properties); not part of what we logged.
_INTERNAL_PREFIX = "__"


@dataclass(frozen=True)
class Row:
    """One logged row of an entity.

    Attributes:
        row_id: rerun's row id (16 bytes, increasing in logging order).
        times: timeline name -> value (sequence index, or nanoseconds for durations/timestamps);
            empty for static rows.
        instances: component ("Points3D:positions") -> number of instances in this row, for the
            components the row carries.
    """

    row_id: bytes
    times: dict[str, int]
    instances: dict[str, int]


@dataclass
class EntitySummary:
    """All rows logged to one entity path, static and temporal, each in logging order."""

    path: str
    rows: list[Row] = field(default_factory=list)
    static_rows: list[Row] = field(default_factory=list)

    @property
    def num_rows(self) -> int:
        """Temporal rows (one per log call on a timeline)."""
        return len(self.rows)

    @property
    def components(self) -> set[str]:
        return {c for r in self.rows + self.static_rows for c in r.instances}

    @property
    def timelines(self) -> set[str]:
        return {t for r in self.rows for t in r.times}

    def times(self, timeline: str) -> list[int]:
        """The `timeline` values of the temporal rows that carry it, in logging order."""
        return [r.times[timeline] for r in self.rows if timeline in r.times]

    def instances(self, component: str) -> list[int]:
        """Instance count of `component` per temporal row that carries it, in logging order."""
        return [r.instances[component] for r in self.rows if component in r.instances]


@dataclass
class RecordingSummary:
    """What an .rrd file holds.

    Attributes:
        application_id, recording_id: of the (first) recording store.
        entities: entity path without leading slash -> its rows.
        views: (view class, space origin) for every view of the blueprint stores, e.g.
            ("3D", "world"); empty when the file has no blueprint.
    """

    application_id: str
    recording_id: str
    entities: dict[str, EntitySummary]
    views: list[tuple[str, str]]

    def __contains__(self, path: str) -> bool:
        return path in self.entities

    def __getitem__(self, path: str) -> EntitySummary:
        return self.entities[path]


def read_recording(path: str | Path) -> RecordingSummary:
    """Summarise the first recording store of an .rrd file and its blueprint views.

    Raises:
        FileNotFoundError: there is no file at `path`.
        ValueError: the file holds no recording store.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no recording at {path}")
    reader = RrdReader(path)
    recordings = reader.recordings()
    if not recordings:
        raise ValueError(f"{path} holds no recording store.")
    store = recordings[0]

    entities: dict[str, EntitySummary] = {}
    for chunk in reader.stream(store=store).to_chunks():
        entity = _entity(chunk)
        if entity.startswith(_INTERNAL_PREFIX):
            continue
        summary = entities.setdefault(entity, EntitySummary(entity))
        (summary.static_rows if chunk.is_static else summary.rows).extend(_rows(chunk.to_record_batch()))
    for summary in entities.values():
        # Chunks may be split or merged by the batcher; the row id restores logging order.
        summary.rows.sort(key=lambda r: r.row_id)
        summary.static_rows.sort(key=lambda r: r.row_id)

    views: list[tuple[str, str]] = []
    for blueprint in reader.blueprints():
        for chunk in reader.stream(store=blueprint).to_chunks():
            batch = chunk.to_record_batch()
            if "ViewBlueprint:class_identifier" in batch.schema.names:
                kinds = batch.column("ViewBlueprint:class_identifier").to_pylist()
                origins = batch.column("ViewBlueprint:space_origin").to_pylist()
                views += [(k[0], o[0]) for k, o in zip(kinds, origins) if k and o]
    return RecordingSummary(store.application_id, store.recording_id, dict(sorted(entities.items())), views)


def read_entities(path: str | Path) -> dict[str, int]:
    """Entity path -> number of logged rows (static and temporal) in an .rrd file."""
    summary = read_recording(path)
    return {p: len(e.rows) + len(e.static_rows) for p, e in summary.entities.items()}


def read_component(path: str | Path, entity: str, component: str, *, static: bool = False) -> list[Any]:
    """The values of one component per temporal row, in logging order, e.g. Points3D:positions.

    Numeric values come back as numpy arrays ((N, 3) for positions), others as Python objects.
    With `static=True` the static rows are read instead (meshes, the table).

    Raises:
        KeyError: the entity or the component is not in the recording.
    """
    reader = RrdReader(Path(path))
    found: list[tuple[bytes, Any]] = []
    for chunk in reader.stream().to_chunks():
        if _entity(chunk) != entity or chunk.is_static != static:
            continue
        batch = chunk.to_record_batch()
        if component not in batch.schema.names:
            continue
        row_ids = _row_ids(batch)
        for row_id, value in zip(row_ids, batch.column(component).to_pylist()):
            if value is not None:
                found.append((row_id, _to_numpy(value)))
    if not found:
        raise KeyError(f"no {'static ' if static else ''}{component!r} logged at {entity!r} in {path}")
    return [value for _, value in sorted(found, key=lambda x: x[0])]


def _entity(chunk: Chunk) -> str:
    return chunk.entity_path.lstrip("/")


def _kind(f: pa.Field) -> str:
    return (f.metadata or {}).get(b"rerun:kind", b"").decode()


def _row_ids(batch: pa.RecordBatch) -> list[bytes]:
    column = next(i for i, f in enumerate(batch.schema) if _kind(f) == "control")
    return batch.column(column).to_pylist()


def _rows(batch: pa.RecordBatch) -> list[Row]:
    row_ids = _row_ids(batch)
    times: dict[str, list[int | None]] = {}
    counts: dict[str, list[int | None]] = {}
    for i, f in enumerate(batch.schema):
        kind = _kind(f)
        column = batch.column(i)
        if kind == "index":
            # Durations and timestamps as integer nanoseconds, sequences as they are.
            times[f.name] = column.cast(pa.int64()).to_pylist()
        elif kind == "data":
            # A null cell means the row did not carry this component; an empty list is 0 instances.
            counts[f.name] = pc.list_value_length(column).to_pylist()
    return [
        Row(
            row_id=row_ids[r],
            times={t: v[r] for t, v in times.items() if v[r] is not None},
            instances={c: v[r] for c, v in counts.items() if v[r] is not None},
        )
        for r in range(batch.num_rows)
    ]


def _to_numpy(value: Any) -> Any:
    try:
        array = np.asarray(value)
    except (ValueError, TypeError):
        return value
    return array if array.dtype != object else value
