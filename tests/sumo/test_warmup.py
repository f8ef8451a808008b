"""Batch runs that start at their impact: forked from a warm process (``sumo.warmup =
"fork"``, batch/warm.py, the default) or from SUMO's saved state (``"state"``, sumo/warmup.py).

The first 20 runs of scenarios/experiments/multi_event.toml (five impacts a controller), as
scripts/bench_warmup.py cuts it, from SUMO's start and forked: every results row, every
collisions.parquet row and every FCD row from the impact on the same. SUMO 1.28's saved state
does not hold the sublane model's lateral state, so a run from it is not the cold run
(docs/sumo.md#warm-up-once): its test checks what it does promise.
"""

import importlib.util
import tempfile
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from postcrash.batch import run_batch
from postcrash.scenario import load_scenario
from postcrash.sumo import forked, warmup

REPO = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("bench_warmup",
                                               REPO / "scripts" / "bench_warmup.py")
bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench)

RUNS = 20


@pytest.fixture(scope="module")
def cold_and_forked(tmp_path_factory):
    """The 20 runs from SUMO's start and forked, their run folders kept; the warm processes'
    folders in a temporary folder of the test's own."""
    folder = tmp_path_factory.mktemp("fork")
    sockets = folder / "tmp"
    sockets.mkdir()
    old, tempfile.tempdir = tempfile.tempdir, str(sockets)
    try:
        for mode in ("cold", "fork"):
            run_batch(bench.cut_experiment(folder, RUNS, mode, keep=True), folder / mode,
                      workers=2)
    finally:
        tempfile.tempdir = old
    return folder


def test_a_forked_run_is_the_cold_run(cold_and_forked):
    """Every metric and impact record of the results row, every collisions.parquet row and
    every FCD row from the impact on: the same, for every controller."""
    folder = cold_and_forked
    table = pq.read_table(folder / "fork" / "results.parquet")
    assert table.num_rows == RUNS
    assert set(table.column("status").to_pylist()) <= {"ok", "left_road", "stopped_off_road"}
    assert sorted(set(table.column("control.kind").to_pylist())) == [
        "brake", "feedback", "heuristic", "none"]
    assert sum(table.column("impacts").to_pylist()) > RUNS  # secondary impacts among them
    run = table.column("run_id")[0].as_py()
    fcd = pq.read_table(folder / "fork" / "runs" / run / "fcd.parquet")
    assert fcd.num_rows > 1000
    for path in (folder / "fork" / "runs").glob("*/fcd.parquet"):  # no wreck's stand-ins
        ids = pq.read_table(path, columns=["vehicle_id"]).column("vehicle_id").to_pylist()
        assert not [i for i in ids if i and i.startswith("postcrash.blocker.")], path
    result = bench.compare(folder / "cold", folder / "fork")
    assert result["runs"] == RUNS
    assert result["differing_runs"] == [], result
    assert result["largest_difference"] == 0.0


def test_the_warm_processes_end_with_the_batch(cold_and_forked):
    """Nothing of them is left: no folder of sockets, no SUMO outputs of their own."""
    assert list((cold_and_forked / "tmp").iterdir()) == []


def test_a_key_is_what_the_traffic_depends_on(tmp_path):
    """The key changes with the seed and the impact's time, not with the impact or the
    controller; a batch's order brings the runs of one key together."""
    def key(*sets):
        return forked.key_of(load_scenario(REPO / "scenarios" / "sumo_multi_event.toml",
                                           list(sets)))

    base = key()
    assert key("control.kind=brake", "collision.striker.speed=19.0") == base
    assert key("sumo.seed=7") != base
    assert key("collision.time=130.0") != base
    assert key("collision.enabled=false") is None


@pytest.fixture(scope="module")
def from_states(tmp_path_factory):
    """Four runs from SUMO's saved states, then again in another folder from the first one's
    states."""
    folder = tmp_path_factory.mktemp("state")
    experiment = bench.cut_experiment(folder, 4, "state", keep=False)
    run_batch(experiment, folder / "first", workers=2)
    again = experiment.read_text().replace(
        "[vary]", f'[vary]\n"sumo.warmup_cache" = {{choice = ["{folder / "first" / "warmup"}"]}}')
    experiment.with_name("again.toml").write_text(again)
    run_batch(experiment.with_name("again.toml"), folder / "again", workers=2)
    return folder


def test_saved_states_are_made_once_a_key(from_states):
    """One state a traffic seed drawn, none half-written; the second batch, given the first
    one's folder, makes none."""
    seeds = set(pq.read_table(from_states / "first" / "results.parquet")
                .column("sumo.seed").to_pylist())
    states = sorted((from_states / "first" / "warmup").glob("*.xml.gz"))
    assert len(states) == len(seeds)
    assert not [p for p in states if p.name.startswith(".")]
    assert not list((from_states / "again" / "warmup").glob("*.xml.gz"))
    first = pq.read_table(from_states / "first" / "results.parquet").column("status")
    assert "error" not in first.to_pylist()


def test_a_state_is_named_by_what_the_traffic_depends_on(tmp_path):
    def key(*sets):
        scenario = load_scenario(REPO / "scenarios" / "sumo_multi_event.toml", list(sets))
        command, _ = warmup.host.command(scenario, tmp_path, ["ego"], gui=False)
        return warmup.state_key(scenario, command, tmp_path, warmup.warmup_time(scenario))

    base = key()
    assert key("control.kind=brake", "collision.striker.speed=19.0") == base
    assert key("sumo.seed=7") != base
    assert key("collision.time=130.0") != base


def test_two_workers_warm_two_keys_up_side_by_side():
    """A batch's runs by key, two keys at a time a run of each in turn: the first two runs
    start two warm processes, no worker waits for the other's."""
    from postcrash.batch.warm import in_turn

    seeds = [1, 1, 2, 2, 2, 3, 1, 4]
    items = [(i, f"r{i}", {"sumo": {"seed": s}}, {}) for i, s in enumerate(seeds)]
    order = [(i, seeds[i]) for i, *_ in in_turn(items, 2)]
    assert order == [(0, 1), (2, 2), (1, 1), (3, 2), (6, 1), (4, 2), (5, 3), (7, 4)]
    assert sorted(in_turn(items, 3)) == sorted(items)


def _parent(pid: int) -> int:
    status = Path(f"/proc/{pid}/status").read_text()
    return int(status.split("PPid:")[1].split()[0])


def _state(pid: int) -> str | None:
    try:
        return Path(f"/proc/{pid}/status").read_text().split("State:")[1].split()[0]
    except OSError:
        return None


def test_one_zygote_forks_every_key_and_another_takes_over_if_it_dies(tmp_path):
    """Two keys' warm processes are children of one zygote; after a SIGKILL of it, the next
    key's comes from a new one; every run is still the cold run's."""
    import os
    import signal
    import time

    from postcrash.batch import warm
    from postcrash.batch.experiment import load_experiment
    from postcrash.batch.runs import run_host_item
    from postcrash.batch.store import TIMING_COLUMNS

    path = bench.cut_experiment(tmp_path, 40, "fork", keep=False)
    experiment = load_experiment(path)
    items, seeds = [], []
    for run in experiment.plan():
        item = experiment.item(run)
        seed = item[2]["sumo"]["seed"]
        if seed not in seeds and item[2]["control"]["kind"] == "feedback":
            items.append(item)
            seeds.append(seed)
    items = items[:3]
    base = str(experiment.base_path.parent)
    folder = tmp_path / "warm"
    zygotes, parents, rows = [], [], []
    try:
        for i, item in enumerate(items):
            if i == 2:
                os.kill(zygotes[-1], signal.SIGKILL)
                while _state(zygotes[-1]) not in ("Z", None):  # a zombie: it is gone
                    time.sleep(0.01)
            rows.append(warm.run_item(item, str(path), base, None, None, str(folder)))
            zygotes.append(int((folder / "zygote.pid").read_text()))
            key = warm._key(item, str(path), base)
            parents.append(_parent(int((folder / f"{key}.pid").read_text())))
    finally:
        warm.end_all(str(folder))
    assert parents[:2] == [zygotes[0]] * 2
    assert zygotes[2] != zygotes[0] and parents[2] == zygotes[2]
    for item, row in zip(items, rows, strict=True):
        cold = run_host_item((*item[:2], {**item[2], "sumo": {**item[2]["sumo"],
                                                             "warmup": "cold"}}, item[3]),
                             str(path), base, None)
        same = [k for k in row if k not in TIMING_COLUMNS and k != "sumo.warmup"]
        assert {k: row[k] for k in same} == {k: cold.get(k) for k in same}
    assert not folder.exists()


def test_a_batch_killed_before_its_end_leaves_nothing_behind(tmp_path, monkeypatch):
    """No end_all (the batch was SIGKILLed): the warm processes and the zygote end when idle
    (here after 1 s) and their folder goes with them."""
    import time

    from postcrash.batch import warm
    from postcrash.batch.experiment import load_experiment

    monkeypatch.setenv("POSTCRASH_WARM_IDLE_S", "1")
    path = bench.cut_experiment(tmp_path, 4, "fork", keep=False)
    experiment = load_experiment(path)
    item = experiment.item(experiment.plan()[0])
    folder = tmp_path / "warm"
    row = warm.run_item(item, str(path), str(experiment.base_path.parent), None, None,
                        str(folder))
    assert row["status"] != "error"
    pids = [int(p.read_text()) for p in folder.glob("*.pid")]
    assert len(pids) == 2  # the zygote and the key's warm process
    warm.close_connections()  # as the worker's death closes them
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (
            folder.exists() or any(_state(pid) not in ("Z", None) for pid in pids)):
        time.sleep(0.1)
    assert not folder.exists()
    assert all(_state(pid) in ("Z", None) for pid in pids)  # ended (a zombie: ended)


def test_a_batch_run_not_kept_stops_where_its_results_are_final(tmp_path, monkeypatch):
    """A batch run whose folder is not kept (``whole=False``) stops SUMO once nothing of its
    results can change (sumo.run.settled: no recovery listening, no SSM device left), here
    seconds before SUMO's end; its metrics and impact records are those of the run stepped to
    the end."""
    import json

    import postcrash.sumo.run as sumo_run
    from postcrash.batch.experiment import load_experiment
    from postcrash.runner import run_scenario
    from postcrash.scenario import validate

    path = bench.cut_experiment(tmp_path, 40, "cold", keep=False)
    experiment = load_experiment(path)
    item = next(experiment.item(r) for r in experiment.plan() if r.run_id == "16-000005")
    scenario = validate(item[2], str(path), base=experiment.base_path.parent)
    stopped = []
    original = sumo_run.settled

    def settled(sim, recoveries, watched):
        if original(sim, recoveries, watched):
            stopped.append(sim.simulation.getTime())
            return True
        return False

    monkeypatch.setattr(sumo_run, "settled", settled)
    results = {}
    for whole in (True, False):
        folder = tmp_path / f"whole_{whole}"
        folder.mkdir()
        result = run_scenario(scenario, folder, str(path), plot=False, near_outputs=True,
                              whole=whole)
        results[whole] = (json.dumps(result.metrics, sort_keys=True),
                          json.dumps(result.collisions, sort_keys=True))
    assert results[True] == results[False]
    assert len(stopped) == 1 and stopped[0] < scenario.sumo.end_s - 1.0, stopped
