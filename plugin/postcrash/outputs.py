"""Writing a run folder: all or nothing, and never a NaN or an inf."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import stat
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from postcrash.errors import InputError

# The file that says a folder is postcrash's output: which command wrote it and what it wrote.
# postcrash deletes or replaces only what such a file lists (never a file it did not write).
MARKER = ".postcrash.json"
# An MP4 postcrash wrote carries this in its metadata (an MP4 has no room for a marker file).
VIDEO_TAG = "written by postcrash video"


def marker(folder: Path) -> dict | None:
    """The marker of a postcrash output folder, or None where there is none (or it is not
    postcrash's: a file of that name that does not read as one)."""
    try:
        data = json.loads((Path(folder) / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("written_by") != "postcrash" \
            or not isinstance(data.get("files"), list):
        return None
    return data


def write_marker(folder: Path, command: str, files: list[str] | None = None) -> None:
    """Mark ``folder`` as ``command``'s output of ``files`` (default: all it holds now)."""
    folder = Path(folder)
    names = sorted(p.name for p in folder.iterdir() if p.name != MARKER) \
        if files is None else sorted(set(files))
    tmp = folder / f"{MARKER}.tmp"
    tmp.write_text(json.dumps({"written_by": "postcrash", "command": command, "files": names},
                              indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, folder / MARKER)


def _listing(names: list[str], most: int = 5) -> str:
    shown = ", ".join(names[:most])
    return shown + (f" and {len(names) - most} more" if len(names) > most else "")


def claim(target: Path, command: str, overwrite: bool = False) -> dict | None:
    """Check that ``command`` may write its output folder at ``target``, before anything runs.

    postcrash writes into a folder that does not exist, an empty one, or one that holds only
    a previous output of the same command (its marker lists every entry); ``overwrite``
    also replaces another command's output. Anything else is an InputError naming the folder
    and what is in it: postcrash never deletes what it did not write. Returns the folder's
    marker, if it has one.
    """
    target = Path(target)
    if not target.exists():
        if target.is_symlink():
            raise InputError(f"-o {target}: a broken symbolic link; expected a folder to write")
        return None
    if not target.is_dir():
        raise InputError(f"-o {target}: is a file; expected a folder to write (postcrash "
                         f"{command} writes a folder of outputs there)")
    try:
        entries = sorted(p.name for p in target.iterdir())
    except OSError as e:
        raise InputError(f"-o {target}: cannot be read ({e.strerror})") from e
    if not _writable(target):
        raise InputError(f"-o {target}: the folder is read-only; expected a folder postcrash "
                         "may write")
    if not entries:
        return None
    found = marker(target)
    if found is None:
        raise InputError(f"-o {target}: the folder holds files postcrash did not write "
                         f"({_listing(entries)}); expected a new or empty folder, or a "
                         "previous postcrash output (postcrash never deletes what it did "
                         "not write)")
    foreign = [e for e in entries if e != MARKER and e not in found["files"]]
    if foreign:
        raise InputError(f"-o {target}: a previous `postcrash {found['command']}` output with "
                         f"files postcrash did not write in it ({_listing(foreign)}); move "
                         "them out or choose another folder (postcrash never deletes what it "
                         "did not write)")
    if found["command"] != command and not overwrite:
        raise InputError(f"-o {target}: holds a previous `postcrash {found['command']}` "
                         f"output; --overwrite replaces it with this `postcrash {command}`'s, "
                         "or choose another folder")
    return found


def _writable_parent(target: Path) -> Path:
    parent = target.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError(f"-o {target}: cannot create its folder {parent} ({e.strerror})") from e
    if not _writable(parent):
        raise InputError(f"-o {target}: its folder {parent} is not writable")
    return parent


def _writable(path: Path) -> bool:
    """Writable, and not marked read-only: root may write anywhere, yet a folder its user made
    read-only is not postcrash's to write into."""
    return os.access(path, os.W_OK | os.X_OK) and bool(path.stat().st_mode & stat.S_IWUSR)


@contextlib.contextmanager
def output_dir(target: Path, command: str = "run", overwrite: bool = False) -> Iterator[Path]:
    """Yield a fresh folder beside ``target`` to write into; on success it replaces ``target``
    whole (see ``claim`` for what it may replace), marked as ``command``'s output; on failure
    it is removed, so a reader never sees a half-written run."""
    target = Path(target)
    claim(target, command, overwrite)
    _writable_parent(target)
    partial = target.with_name(f".{target.name}.partial-{os.getpid()}")
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir()
    try:
        yield partial
        write_marker(partial, command)
        # Again at the end: a file the user put there during the run is not deleted either.
        claim(target, command, overwrite)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    old = target.with_name(f".{target.name}.old-{os.getpid()}")
    if target.exists():
        target.rename(old)
    partial.rename(target)
    shutil.rmtree(old, ignore_errors=True)


def claim_video(target: Path, overwrite: bool = False) -> None:
    """Check that ``postcrash video`` may write the MP4 ``target``: a new file, or one it
    wrote (its metadata says so)."""
    target = Path(target)
    if target.suffix != ".mp4":
        raise InputError(f"-o {target}: expected a file name ending in .mp4")
    if target.is_dir():
        raise InputError(f"-o {target}: is a folder; expected the .mp4 file to write")
    if target.exists() and not is_postcrash_video(target):
        raise InputError(f"-o {target}: a file postcrash did not write; choose another name "
                         "(postcrash never overwrites what it did not write)")
    _writable_parent(target)


def is_postcrash_video(path: Path) -> bool:
    """Whether an MP4 carries postcrash's tag in its metadata."""
    tag = VIDEO_TAG.encode()
    try:
        with open(path, "rb") as f:
            tail = b""
            while chunk := f.read(1 << 20):
                if tag in tail + chunk:
                    return True
                tail = chunk[-len(tag):]
    except OSError:
        return False
    return False


@contextlib.contextmanager
def output_video(target: Path, overwrite: bool = False) -> Iterator[Path]:
    """Yield a path beside ``target`` to record the MP4 into; on success it is tagged as
    postcrash's (its metadata, copied without re-encoding) and replaces ``target``."""
    import subprocess

    import imageio_ffmpeg

    target = Path(target)
    claim_video(target, overwrite)
    partial = target.with_name(f".{target.stem}.partial-{os.getpid()}.mp4")
    tagged = target.with_name(f".{target.stem}.tagged-{os.getpid()}.mp4")
    try:
        yield partial
        subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-loglevel", "error",
                        "-i", str(partial), "-c", "copy", "-map_metadata", "0",
                        "-metadata", f"comment={VIDEO_TAG}", str(tagged)],
                       check=True, capture_output=True)
        claim_video(target, overwrite)
        os.replace(tagged, target)
    finally:
        partial.unlink(missing_ok=True)
        tagged.unlink(missing_ok=True)


def write_json(path: Path, obj: object) -> None:
    """JSON with NaN and inf refused (``allow_nan=False`` raises instead of writing them)."""
    path.write_text(json.dumps(obj, indent=2, allow_nan=False) + "\n", encoding="utf-8")


def write_table(path: Path, columns: dict[str, np.ndarray]) -> None:
    for name, values in columns.items():
        if not np.all(np.isfinite(values)):
            raise ValueError(f"column {name!r} of {path.name} holds a non-finite value")
    pq.write_table(pa.table({k: _array(np.asarray(v)) for k, v in columns.items()}), path)


def write_records(path: Path, records: list[dict[str, object]]) -> None:
    """One row a record (the same keys in each); numbers must be finite."""
    for record in records:
        for key, value in record.items():
            if isinstance(value, float) and not np.isfinite(value):
                raise ValueError(f"{key!r} of {path.name} holds a non-finite value")
    pq.write_table(_records_table(records), path)


# The tables are built from their columns' buffers: pa.array, and so pa.table of numpy arrays
# and Table.from_pylist, import pandas to look for its types (0.15 s of a SUMO run's outputs).

def _records_table(records: list[dict[str, object]]) -> pa.Table:
    """``pa.Table.from_pylist(records)``: the first record's keys, a column each, typed as
    from_pylist types them."""
    keys = list(records[0]) if records else []
    columns = {key: [record.get(key) for record in records] for key in keys}
    for key, values in columns.items():
        kinds = {type(v) for v in values}
        if kinds == {str}:
            columns[key] = _strings(values)
        elif all(isinstance(v, float) for v in values):  # numpy's float64 is one too
            columns[key] = _array(np.array(values, dtype=np.float64))
        elif kinds == {int}:
            columns[key] = _array(np.array(values, dtype=np.int64))
        else:  # None, bool, a mix: rare, and pyarrow's to type
            columns[key] = pa.array(values)
    return pa.table(columns)


def _array(values: np.ndarray) -> pa.Array:
    """A 1-D numeric numpy array as Arrow's, as pa.array makes it (pyarrow's own otherwise)."""
    if values.ndim != 1 or values.dtype.kind not in "iuf":
        return pa.array(values)
    values = np.ascontiguousarray(values)
    return pa.Array.from_buffers(pa.from_numpy_dtype(values.dtype), len(values),
                                 [None, pa.py_buffer(values)])


def _strings(values: list[str]) -> pa.Array:
    data = [v.encode("utf-8") for v in values]
    offsets = np.zeros(len(data) + 1, dtype=np.int32)
    np.cumsum([len(d) for d in data], out=offsets[1:])
    return pa.Array.from_buffers(pa.string(), len(data),
                                 [None, pa.py_buffer(offsets), pa.py_buffer(b"".join(data))])
