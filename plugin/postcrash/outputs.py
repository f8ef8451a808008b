"""Writing a run folder: all or nothing, and never a NaN or an inf."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq


@contextlib.contextmanager
def output_dir(target: Path) -> Iterator[Path]:
    """Yield a fresh folder beside ``target`` to write into; on success it replaces ``target``
    whole, on failure it is removed, so a reader never sees a half-written run."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    partial = target.with_name(f".{target.name}.partial-{os.getpid()}")
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir()
    try:
        yield partial
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    old = target.with_name(f".{target.name}.old-{os.getpid()}")
    if target.exists():
        target.rename(old)
    partial.rename(target)
    shutil.rmtree(old, ignore_errors=True)


def write_json(path: Path, obj: object) -> None:
    """JSON with NaN and inf refused (``allow_nan=False`` raises instead of writing them)."""
    path.write_text(json.dumps(obj, indent=2, allow_nan=False) + "\n", encoding="utf-8")


def write_table(path: Path, columns: dict[str, np.ndarray]) -> None:
    for name, values in columns.items():
        if not np.all(np.isfinite(values)):
            raise ValueError(f"column {name!r} of {path.name} holds a non-finite value")
    pq.write_table(pa.table({k: np.asarray(v) for k, v in columns.items()}), path)


def write_records(path: Path, records: list[dict[str, object]]) -> None:
    """One row a record (the same keys in each); numbers must be finite."""
    for record in records:
        for key, value in record.items():
            if isinstance(value, float) and not np.isfinite(value):
                raise ValueError(f"{key!r} of {path.name} holds a non-finite value")
    pq.write_table(pa.Table.from_pylist(records), path)
