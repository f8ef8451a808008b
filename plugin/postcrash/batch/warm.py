"""Batch SUMO runs forked from a warm process (sumo/forked.py): the workers' side and the warm
process's own.

A warm process holds one key of traffic (network, routes, options, seed, impact time): it
starts SUMO as the key's runs start it, steps it to the impact, and then forks a child for
every run a worker asks for, children of several workers side by side; each child runs its
run as ``run_host_item`` does and leaves the row in a file the worker named. The workers of
one machine share it: it listens on a Unix socket named by the key in the batch's folder of
sockets (``warm_dir``), the first worker to need it starts it (a lock on the key makes the
others wait), and it ends when it has been idle for ``IDLE_S`` or the batch ends.

Each is forked from the machine's *zygote*: a fresh interpreter, one thread (its numeric
libraries told so), with postcrash, libsumo and pyarrow imported and the runs' numba kernels
loaded, started by the first worker to need a warm process. ``fork()`` in it is sound even
where the worker is a Dask worker with threads of its own, and a key's warm process costs only
its SUMO's start and steps to the impact. Where a warm process
cannot be had (it fails to start, or dies), the run goes cold, from SUMO's start: the same
result, later. A run whose own process dies (a crash in libsumo, say) is a row with its error:
from SUMO's start it would kill the worker the same way.
"""

from __future__ import annotations

import fcntl
import json
import os
import pickle
import selectors
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
import traceback
import uuid
from pathlib import Path

from postcrash.batch.runs import Item, error_row, run_host_item
from postcrash.runner import run_scenario
from postcrash.scenario import validate
from postcrash.sumo import forked

# fork() copies one thread: the numeric libraries must not start pools of their own, nor
# pyarrow's allocator its background thread.
ONE_THREAD = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "NUMBA_NUM_THREADS": "1", "JE_ARROW_MALLOC_CONF": "background_thread:false"}
# A batch's runs go in the order of their keys: a key's warm process is idle once they are done.
IDLE_S = float(os.environ.get("POSTCRASH_WARM_IDLE_S", "60"))
START_TIMEOUT_S = 600.0


def new_dir() -> str:
    """A batch's folder of warm processes' sockets (on the machine of each worker)."""
    return str(Path(tempfile.gettempdir()) / f"postcrash-warm-{uuid.uuid4().hex[:12]}")


def prestart(warm_dir: str, items: list[Item], base: str) -> None:
    """Start this machine's zygote now, in the background, while the batch gets ready (a
    batch whose runs fork here): it loads the numba kernels of ``items``' controllers before it
    forks the first warm process, so that none of them loads its own."""
    folder = Path(warm_dir)
    folder.mkdir(parents=True, exist_ok=True)
    kinds = {}
    for item in items:
        data = item[2]
        kinds.setdefault(_preload_key(_preload_models(data)), data)
    part = folder / ".preload.pickle"
    part.write_bytes(pickle.dumps((list(kinds.values()), str(Path(base).resolve()))))
    os.replace(part, folder / "preload.pickle")

    def start() -> None:
        conn = _zygote(folder)
        if conn is not None:
            conn.close()

    threading.Thread(target=start, name="postcrash-zygote", daemon=True).start()


def end_all(warm_dir: str) -> None:
    """The batch is over: its zygote and warm processes on this machine end, their folder
    goes."""
    folder = Path(warm_dir)
    for pid_file in folder.glob("*.pid"):
        try:
            os.kill(int(pid_file.read_text()), signal.SIGTERM)
        except (OSError, ValueError):
            pass
    shutil.rmtree(folder, ignore_errors=True)


def _message(conn: socket.socket) -> object | None:
    """One length-prefixed pickle from ``conn``; None at its end."""
    head = _exactly(conn, 8)
    if head is None:
        return None
    body = _exactly(conn, struct.unpack("!Q", head)[0])
    return None if body is None else pickle.loads(body)


def _exactly(conn: socket.socket, n: int) -> bytes | None:
    data = bytearray()
    while len(data) < n:
        chunk = conn.recv(n - len(data))
        if not chunk:
            return None
        data += chunk
    return bytes(data)


def _send(conn: socket.socket, message: object) -> None:
    body = pickle.dumps(message)
    conn.sendall(struct.pack("!Q", len(body)) + body)


# The worker's side ------------------------------------------------------------------------

# By thread and the warm process's socket (a connection carries one request at a time): a
# Dask worker outlives its batch, and a warm process its key.
_connections: dict[tuple[int, Path], socket.socket] = {}


def close_connections() -> None:
    """Every connection of this process to a warm process closed (as its end closes them)."""
    for conn in list(_connections.values()):
        conn.close()
    _connections.clear()


def run_item(item: Item, source: str, base: str, keep: str | None,
             warm_cache: str | None = None, warm_dir: str | None = None) -> dict:
    """One host-backend run: a SUMO run with ``sumo.warmup = "fork"`` forked from the warm
    process of its key (with ``warm_dir``), any other as ``run_host_item`` runs it. Never
    raises."""
    row = run_forked(item, source, base, keep, warm_dir)
    return row if row is not None else run_host_item(item, source, base, keep, warm_cache)


def run_forked(item: Item, source: str, base: str, keep: str | None,
               warm_dir: str | None) -> dict | None:
    """The row of a SUMO run with ``sumo.warmup = "fork"``, forked from the warm process of
    its key; None where it is not such a run or no warm process can be had (it goes from
    SUMO's start, ``run_host_item``). It starts no simulation in this process, so threads
    of one process may call it side by side. Never raises."""
    if warm_dir is None:
        return None
    start = time.perf_counter()
    base = str(Path(base).resolve())  # a child works in the warm process's folder
    keep = None if keep is None else str(Path(keep).resolve())
    key = _key(item, source, base)
    conn = _connection(Path(warm_dir), key, item, source, base) if key is not None else None
    if conn is None:
        return None
    row, answer = _forked_run(conn, Path(warm_dir) / f"{key}.sock", item, source, base, keep)
    if answer is None:  # the warm process is gone
        return None
    if row is None:  # the run itself died (it would kill a worker the same way)
        return error_row(item, f"the run's process died ({answer[1]})",
                         time.perf_counter() - start)
    row["wall_s"] = time.perf_counter() - start
    return row


def _forked_run(conn: socket.socket, address: Path, item: Item, source: str, base: str,
                keep: str | None) -> tuple[dict | None, tuple | None]:
    """The row the warm process's child left, and the warm process's answer (None if it is
    gone)."""
    with tempfile.TemporaryDirectory(prefix="postcrash-row-") as tmp:
        path = Path(tmp) / "row.pickle"
        try:
            _send(conn, (item, source, base, keep, str(path)))
            answer = _message(conn)
        except OSError:
            answer = None
        if answer is None:
            _connections.pop((threading.get_ident(), address), None)
            conn.close()
        row = pickle.loads(path.read_bytes()) if path.exists() else None
        return row, answer


def _connection(folder: Path, key: str, item: Item, source: str,
                base: str) -> socket.socket | None:
    """This worker's connection to the key's warm process, which it starts if no worker has;
    None where it cannot be had."""
    address = folder / f"{key}.sock"
    own = (threading.get_ident(), address)
    if own in _connections:
        return _connections[own]
    folder.mkdir(parents=True, exist_ok=True)
    failed = folder / f"{key}.failed"
    conn = _connect(address)
    if conn is None and not failed.exists():
        with open(folder / f"{key}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            conn = _connect(address)
            if conn is None and not failed.exists():
                _start(folder, key, item, source, base)
                conn = _connect(address)
    if conn is not None:
        _connections[own] = conn
    return conn


def _connect(address: Path) -> socket.socket | None:
    conn = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        conn.connect(str(address))
    except OSError:
        conn.close()
        return None
    return conn


def _start(folder: Path, key: str, item: Item, source: str, base: str) -> None:
    """Have the machine's zygote fork the key's warm process, and wait until that listens or
    has failed (``.failed``)."""
    failed = folder / f"{key}.failed"
    (folder / f"{key}.first").write_bytes(pickle.dumps((item, source, base)))
    zygote = _zygote(folder)
    if zygote is None:
        failed.write_text("the zygote did not start")
        return
    with zygote:
        try:
            _send(zygote, key)
            answer = _message(zygote)
        except OSError:
            answer = None
    if answer is None:
        failed.write_text("the zygote ended before it forked")
        return
    deadline = time.monotonic() + START_TIMEOUT_S
    while not (folder / f"{key}.sock").exists():
        if failed.exists():
            return
        if time.monotonic() > deadline:
            failed.write_text(f"it did not listen within {START_TIMEOUT_S:.0f} s")
            return
        time.sleep(0.02)


def _zygote(folder: Path) -> socket.socket | None:
    """A connection to the machine's zygote, started if no worker has (under a lock); None
    where it cannot be had."""
    address = folder / "zygote.sock"
    conn = _connect(address)
    if conn is not None:
        return conn
    with open(folder / "zygote.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        conn = _connect(address)
        if conn is not None or (folder / "zygote.failed").exists():
            return conn
        address.unlink(missing_ok=True)  # a killed zygote's
        process = subprocess.Popen(
            [sys.executable, "-c", "import sys; from postcrash.batch.warm import zygote; "
             "zygote(sys.argv[1])", str(folder)],
            stdin=subprocess.DEVNULL, env={**os.environ, **ONE_THREAD})
        (folder / "zygote.pid").write_text(str(process.pid))  # end_all's, from now on
        deadline = time.monotonic() + START_TIMEOUT_S
        while not address.exists():
            if process.poll() is not None or time.monotonic() > deadline:
                (folder / "zygote.failed").write_text("it ended before it listened")
                return None
            time.sleep(0.02)
        return _connect(address)


def _key(item: Item, source: str, base: str) -> str | None:
    """The run's key of traffic, or None where it does not fork (another backend, warmup
    not "fork", nothing to warm up, or a scenario the cold run will report on)."""
    _, run_id, data, _ = item
    try:
        scenario = validate(data, f"{source} run {run_id}", base=Path(base))
        if scenario.backend != "sumo" or scenario.sumo.warmup != "fork":
            return None
        return forked.key_of(scenario)
    except Exception:
        return None


def in_flight(workers: int) -> int:
    """How many forked runs a batch on ``workers`` cores keeps going at once: one more than
    the cores, so that a key's warm-up (one process, seconds long) never leaves a core idle
    while the other runs wait for it."""
    return workers + 1


def affinity(item: Item) -> str:
    """What orders a batch's SUMO runs so that runs of one key of traffic come together (the
    SUMO section, the impacts' vehicles and times): a key's warm process then serves its runs
    in one spell."""
    data = item[2]
    events = data.get("collision") or {}
    events = events if isinstance(events, list) else [events]
    return json.dumps([data.get("sumo"), [[e.get("time"), e.get("vehicle")] for e in events
                                          if isinstance(e, dict)]], sort_keys=True, default=str)


def in_turn(items: list[Item], workers: int) -> list[Item]:
    """Runs ordered by ``affinity``, then taken ``workers`` keys at a time, a run of each in
    turn: the workers warm as many keys up side by side, rather than all wait for one."""
    groups: list[list[Item]] = []
    for item in sorted(items, key=affinity):
        if groups and affinity(groups[-1][0]) == affinity(item):
            groups[-1].append(item)
        else:
            groups.append([item])
    step = max(1, workers)
    ordered = []
    for i in range(0, len(groups), step):
        together = groups[i:i + step]
        for k in range(max(len(g) for g in together)):
            ordered.extend(g[k] for g in together if k < len(g))
    return ordered


# The zygote ------------------------------------------------------------------------------

def zygote(folder: str) -> None:
    """The machine's zygote: it forks a warm process for every key a worker names, on
    ``folder``'s ``zygote.sock``, and ends when it has had no warm process for ``IDLE_S``,
    the folder with it (a batch killed before its end leaves nothing). It never returns."""
    _exit_after(lambda: _zygote_loop(Path(folder)))


def _exit_after(work) -> None:
    """Run ``work`` and end this process (a zygote, a warm process, a forked run) with no
    interpreter shutdown: status 0, or 1 after its traceback."""
    code = 0
    try:
        work()
    except BaseException:
        traceback.print_exc()
        code = 1
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


def _zygote_loop(folder: Path) -> None:
    # Here once, not in every warm process or run (pyarrow.compute: a run's outputs).
    import pyarrow.compute  # noqa: F401

    import postcrash.sumo.run  # noqa: F401

    if not folder.is_dir():  # the batch ended meanwhile
        return
    loaded: set[str] = set()
    try:  # the batch's controllers (prestart), before the first warm process
        datas, base = pickle.loads((folder / "preload.pickle").read_bytes())
        for data in datas:
            _preload(data, base, loaded)
    except FileNotFoundError:
        pass  # a zygote a Dask worker started: each key's first run loads its own
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    part = folder / ".zygote.sock"
    listener.bind(str(part))
    listener.listen(64)
    os.replace(part, folder / "zygote.sock")
    children: dict[int, str] = {}
    idle_since = time.monotonic()
    try:
        while True:
            listener.settimeout(0.05)
            try:
                conn, _ = listener.accept()
            except TimeoutError:
                conn = None
            if conn is not None:
                with conn:
                    conn.settimeout(None)
                    key = _message(conn)
                    if isinstance(key, str):
                        pid = _fork_warm(folder, key, loaded, listener)
                        if pid is not None:
                            children[pid] = key
                        _send(conn, "forked" if pid is not None else "failed")
            _reap(folder, children)
            if children:
                idle_since = time.monotonic()
            elif time.monotonic() - idle_since > IDLE_S:
                break
    finally:
        for name in ("zygote.sock", "zygote.pid"):
            (folder / name).unlink(missing_ok=True)
    with open(folder / "zygote.lock", "w") as lock:  # no worker starts another meanwhile
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not any(folder.glob("*.sock")):  # no warm process of another zygote either
            shutil.rmtree(folder, ignore_errors=True)


def _fork_warm(folder: Path, key: str, loaded: set[str], listener: socket.socket) -> int | None:
    """Fork the key's warm process (its first run's numba kernels loaded here first, for every
    later key too); None where it cannot be forked (``.failed`` says why)."""
    try:
        item, _, base = pickle.loads((folder / f"{key}.first").read_bytes())
        _preload(item[2], base, loaded)
    except Exception:  # the warm process reports on its scenario: here it costs only time
        traceback.print_exc()
    threads = len(os.listdir("/proc/self/task"))
    if threads > 1:  # a fork would copy this thread alone
        (folder / f"{key}.failed").write_text(f"the zygote has {threads} threads")
        return None
    pid = os.fork()
    if pid == 0:
        listener.close()
        serve(str(folder), key, loaded)
    return pid


def _reap(folder: Path, children: dict[int, str]) -> None:
    """The warm processes that ended; one that ended before it listened has failed."""
    while children:
        try:
            pid, status = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            children.clear()
            return
        if pid == 0:
            return
        key = children.pop(pid, None)
        if key is not None and not (folder / f"{key}.sock").exists():
            failed = folder / f"{key}.failed"
            if not failed.exists():
                failed.write_text(f"it ended before it listened ({_status(status)})")


# The warm process ---------------------------------------------------------------------------

def serve(folder: str, key: str, loaded: set[str]) -> None:
    """The warm process of ``key`` (forked from the zygote, which loaded the kernels named in
    ``loaded``): its socket, pid and the first run in ``folder``. It never returns; SUMO is
    never closed here: its outputs are the runs', each closed by its child."""
    _exit_after(lambda: _serve(Path(folder), key, loaded))


def _serve(folder: Path, key: str, loaded: set[str]) -> None:
    (folder / f"{key}.pid").write_text(str(os.getpid()))
    item, source, base = pickle.loads((folder / f"{key}.first").read_bytes())
    work = folder / f"{key}.d"  # SUMO's own outputs: the batch's end removes them
    work.mkdir()
    os.chdir(work)
    try:
        scenario = validate(item[2], f"{source} run {item[1]}", base=Path(base))
        warm = forked.warm_up(scenario, f"{source} run {item[1]}")
        threads = len(os.listdir("/proc/self/task"))
        if threads > 1:  # a fork would copy this thread alone: the runs go cold
            (folder / f"{key}.failed").write_text(f"the warm process has {threads} threads")
            return
        listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        part = folder / f".{key}.sock"
        listener.bind(str(part))
        listener.listen(64)
        os.replace(part, folder / f"{key}.sock")  # whole: workers may connect
        _loop(listener, warm, loaded)
    finally:
        shutil.rmtree(work, ignore_errors=True)
        for suffix in (".sock", ".pid"):
            (folder / f"{key}{suffix}").unlink(missing_ok=True)


def _loop(listener: socket.socket, warm: forked.Warm, loaded: set[str]) -> None:
    """Fork a child for every run asked for; answer each worker when its child is done; end
    after ``IDLE_S`` with nothing to do."""
    selector = selectors.DefaultSelector()
    selector.register(listener, selectors.EVENT_READ)
    children: dict[int, socket.socket] = {}
    idle_since = time.monotonic()
    while True:
        for ready, _ in selector.select(timeout=0.05):
            if ready.fileobj is listener:
                conn, _ = listener.accept()
                selector.register(conn, selectors.EVENT_READ)
                continue
            conn = ready.fileobj
            request = _message(conn)
            if request is None:
                selector.unregister(conn)
                conn.close()
                continue
            item, source, base, keep, path = request
            _preload(item[2], base, loaded)
            pid = os.fork()
            if pid == 0:
                for other in list(selector.get_map().values()):
                    other.fileobj.close()
                _child(warm, item, source, base, keep, path)
            children[pid] = conn
        while children:
            pid, status = os.waitpid(-1, os.WNOHANG)
            if pid == 0:
                break
            conn = children.pop(pid)
            try:
                _send(conn, ("done", _status(status)))
            except OSError:
                pass  # the worker is gone
        if children or len(selector.get_map()) > 1:
            idle_since = time.monotonic()
        elif time.monotonic() - idle_since > IDLE_S:
            return


def _preload_models(data: dict) -> list[dict]:
    """The model-backend runs that load a run's numba kernels: 50 ms of the same vehicle,
    model and controller, for the run's control and its contacts' (DESIGN §3.9)."""
    contacts = (data.get("contacts") or {}).get("control")
    return [{"name": "preload", "backend": "model", "duration": 0.05,
             "substep": data.get("substep", 0.001), "log_interval": 0.01,
             "vehicle": data.get("vehicle") or {}, "model": data.get("model") or {},
             "control": control or {}, "collision": {"vx0": 30.0, "vy0": 2.0, "wz0": 0.5}}
            for control in (data.get("control"), contacts)]


def _preload_key(models: list[dict]) -> str:
    return repr([sorted((k, repr(v)) for k, v in model.items()) for model in models])


def _preload(data: dict, base: str, loaded: set[str]) -> None:
    """The numba kernels a run's controllers call, loaded here once (from numba's cache, or
    compiled) so that its children need not (``_preload_models``). The numbers are the same
    whoever compiles them (integrate.kernel); a failure here costs only time."""
    for model in _preload_models(data):
        key = _preload_key([model])
        if key in loaded:
            continue
        loaded.add(key)
        try:
            run_scenario(validate(model, "preload", base=Path(base)))
        except Exception:
            pass


def _child(warm: forked.Warm, item: Item, source: str, base: str, keep: str | None,
           path: str) -> None:
    """A forked child: the run from the warm process's SUMO, its row into ``path``."""

    def run() -> None:
        forked.inherit(warm)
        row = run_host_item(item, source, base, keep)
        part = f"{path}.part"
        with open(part, "wb") as f:
            pickle.dump(row, f)
        os.replace(part, path)

    _exit_after(run)


def _status(status: int) -> str:
    if os.WIFSIGNALED(status):
        return f"killed by signal {os.WTERMSIG(status)}"
    return f"exit status {os.waitstatus_to_exitcode(status)}"
