"""postcrash batch with real processes: plans, identical results on every executor, faults."""

import json
import os
import re
import signal
import socket
import subprocess
import sys

import pyarrow.parquet as pq
import pytest

from postcrash.batch.experiment import load_experiment
from postcrash.batch.store import TIMING_COLUMNS
from postcrash.paper import paper_scenario
from postcrash.runner import run_scenario

from ..conftest import REPO, run_cli, snapshot
from .conftest import (
    SCENARIOS,
    children,
    cmdline,
    rows,
    start_batch,
    wait_for_parts,
    write_experiment,
)

IMPACTS = SCENARIOS / "experiments" / "impacts_case2.toml"


def without_wall(folder):
    return pq.read_table(folder / "results.parquet").drop(list(TIMING_COLUMNS))


@pytest.fixture(scope="module")
def impacts(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("impacts")
    for name, extra in (("A", []), ("B", []), ("C", ["--dask", "local"])):
        r = run_cli("batch", IMPACTS, "-o", tmp / name, "--workers", "2", *extra)
        assert r.returncode == 0, r.stderr
    return tmp


def test_impacts_experiment_runs_2000_unique_runs(impacts):
    table = without_wall(impacts / "A")
    assert table.num_rows == 2000
    assert len(set(table.column("run_id").to_pylist())) == 2000
    assert set(table.column("status").to_pylist()) == {"ok"}
    vy0 = table.column("collision.vy0").to_pylist()
    wz0 = table.column("collision.wz0").to_pylist()
    assert 0.0 <= min(vy0) and max(vy0) <= 20.0 and -0.4 <= min(wz0) and max(wz0) <= 0.4
    summary = json.loads((impacts / "A" / "summary.json").read_text())
    assert summary["runs"] == 2000 and 0.0 < summary["recovered_fraction"] < 0.1
    for png in ("recovery_map.png", "histograms.png"):
        assert (impacts / "A" / png).read_bytes().startswith(b"\x89PNG")


def test_the_same_results_again_and_on_dask(impacts):
    a = without_wall(impacts / "A")
    assert a.equals(without_wall(impacts / "B"))
    assert a.equals(without_wall(impacts / "C"))


def test_a_batch_row_is_the_single_run_of_its_scenario(impacts):
    row = rows(impacts / "A")[17]
    scenario = paper_scenario(2, "generalized", controlled=True)
    data = scenario.model_dump(exclude_none=True)
    data["collision"].update(vy0=row["collision.vy0"], wz0=row["collision.wz0"])
    single = run_scenario(type(scenario).model_validate(data)).metrics
    for key, value in single.items():
        assert row[key] == value, key


def test_a_window_too_short_to_hold_is_unknown_in_a_row_as_in_a_single_run(tmp_path):
    """duration 1.5 s < hold_s 2 s: recovered null with its reason, in the batch kernel's rows
    as in Takeover.metrics, and out of the recovered share."""
    exp = write_experiment(tmp_path, 'runs = 4\nseed = 3\n[vary]\n"collision.vy0" = '
                           '{uniform = [0.0, 1.0]}\n', base=str(tmp_path / "short.toml"))
    (tmp_path / "short.toml").write_text(
        (SCENARIOS / "paper_case1_generalized.toml").read_text() + "\n", encoding="utf-8")
    text = (tmp_path / "short.toml").read_text().replace("duration = 20.0", "duration = 1.5")
    (tmp_path / "short.toml").write_text(text)
    r = run_cli("batch", exp, "-o", tmp_path / "out")
    assert r.returncode == 0, r.stderr
    for row in rows(tmp_path / "out"):
        scenario = load_experiment(exp).base.model_copy(deep=True)
        data = scenario.model_dump(exclude_none=True)
        data["collision"]["vy0"] = row["collision.vy0"]
        single = run_scenario(type(scenario).model_validate(data)).metrics
        assert row["recovered"] is None and single["recovered"] is None
        assert row["recovered_reason"] == single["recovered_reason"]
        assert "shorter than hold_s" in row["recovered_reason"]
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["recovery_unknown"] == 4 and summary["recovered_fraction"] is None


@pytest.mark.parametrize(("name", "runs", "keys"), [
    ("impacts_case2", 2000, ["collision.vy0", "collision.wz0"]),
    ("vehicles", 200, ["vehicle.preset", "vehicle.mass_scale"]),
    ("sumo_density", 40, ["sumo.scale", "sumo.seed"]),
    ("multi_event", 1040, ["sumo.seed", "collision.striker.speed", "collision.striker.heading_deg",
                          "collision.striker.mass", "collision.striker.offset_m",
                          "control.kind"]),
    ("controllers", 12000, ["collision.vy0", "collision.wz0", "control.kind"]),
    ("model_mismatch", 2000, ["collision.vy0", "collision.wz0", "control.kind",
                              "control.design_model", "model.name"]),
])
def test_the_shipped_experiments_plan_their_runs(name, runs, keys):
    experiment = load_experiment(SCENARIOS / "experiments" / f"{name}.toml")
    plan = experiment.plan()
    assert len(plan) == runs and experiment.keys == keys
    assert len({r.run_id for r in plan}) == runs
    # The same run draws the same values whatever else is in the plan.
    assert experiment.values(plan[7]) == experiment.values(plan[7])
    if name == "vehicles":
        masses = [experiment.values(r)["vehicle.mass_scale"] for r in plan]
        assert 0.8 <= min(masses) and max(masses) <= 1.2
        assert {experiment.values(r)["vehicle.preset"] for r in plan} == {
            "paper", "commonroad_ford_escort", "commonroad_bmw_320i", "commonroad_vw_vanagon"}
    if name == "controllers":
        # Every kind is run on the same 2000 impacts (common random numbers).
        by_kind: dict[str, list] = {}
        for r in plan:
            v = experiment.values(r)
            by_kind.setdefault(v["control.kind"], []).append((v["collision.vy0"],
                                                               v["collision.wz0"]))
        impacts = list(by_kind.values())
        assert len(impacts) == 6 and all(i == impacts[0] for i in impacts)
        assert len(set(impacts[0])) == 2000


def test_a_run_that_raises_is_an_error_row_and_the_batch_goes_on(tmp_path):
    exp = write_experiment(tmp_path, 'runs = 40\nseed = 1\n[vary]\n'
                           '"collision.vx0" = {uniform = [-10.0, 30.0]}\n',
                           base=str(SCENARIOS / "paper_case1_generalized.toml"))
    r = run_cli("batch", exp, "-o", tmp_path / "out")
    assert r.returncode == 0, r.stderr
    result = rows(tmp_path / "out")
    bad = [x for x in result if x["collision.vx0"] <= 0.0]
    good = [x for x in result if x["collision.vx0"] > 0.0]
    assert bad and good and len(result) == 40
    assert all(x["status"] == "error" and "collision.vx0" in x["error"] for x in bad)
    assert all(x["status"] in ("ok", "low_speed") and x["error"] is None for x in good)


@pytest.mark.parametrize(("body", "needle"), [
    ('runs = 5\nseed = 1\n[vary]\n"collision.vyy0" = {uniform = [0.0, 1.0]}\n',
     "vary.collision.vyy0"),
    ('runs = 5\nseed = 1\n[vary]\n"collision.vy0" = {uniform = [5.0, 1.0]}\n', "a <= b"),
    ('runs = 5\nseed = 1\n[vary]\n"collision.vy0" = {normal = [0.0, 1.0], clip = [2.0, 1.0]}\n',
     "lo <= hi"),
    ('runs = 5\nseed = 1\n[vary]\n"vehicle.preset" = {choice = ["paper", "tank"]}\n', "'tank'"),
    ('runs = 0\nseed = 1\n', "runs"),
])
def test_a_bad_experiment_exits_2_and_writes_nothing(tmp_path, body, needle):
    exp = write_experiment(tmp_path, body, base=str(SCENARIOS / "paper_case1_generalized.toml"))
    r = run_cli("batch", exp, "-o", tmp_path / "out")
    assert r.returncode == 2, r.stderr
    assert needle in r.stderr and str(exp) in r.stderr
    assert not (tmp_path / "out").exists()


def test_a_missing_base_exits_2(tmp_path):
    exp = write_experiment(tmp_path, "runs = 5\nseed = 1\n", base="nowhere.toml")
    r = run_cli("batch", exp, "-o", tmp_path / "out")
    assert r.returncode == 2 and "base = 'nowhere.toml'" in r.stderr
    assert not (tmp_path / "out").exists()


HOST_RUNS = 8
HOST_BODY = f'runs = {HOST_RUNS}\nseed = 5\n[vary]\n"collision.vy0" = {{uniform = [5.0, 20.0]}}\n'


def assert_every_run_once(folder, count=HOST_RUNS):
    result = rows(folder)
    ids = [x["run_id"] for x in result]
    assert len(ids) == count and len(set(ids)) == count
    assert {x["status"] for x in result} == {"ok"}


def test_a_killed_pool_worker_loses_no_run(tmp_path):
    exp = write_experiment(tmp_path, HOST_BODY)
    out = tmp_path / "out"
    batch = start_batch(exp, "-o", out, "--workers", "2")
    wait_for_parts(out, 1)
    workers = [p for p in children(batch.pid) if "spawn_main" in cmdline(p)]
    assert workers
    os.kill(workers[0], signal.SIGKILL)
    _, stderr = batch.communicate(timeout=300)
    assert batch.returncode == 0, stderr
    assert_every_run_once(out)


def test_sigint_keeps_finished_runs_and_resume_completes(tmp_path):
    exp = write_experiment(tmp_path, HOST_BODY)
    out = tmp_path / "out"
    batch = start_batch(exp, "-o", out, "--workers", "2")
    wait_for_parts(out, 2)
    batch.send_signal(signal.SIGINT)
    _, stderr = batch.communicate(timeout=120)
    assert batch.returncode == 130, stderr
    assert f"postcrash batch {exp} -o {out} --workers 2 --resume` continues" in stderr
    kept = len(list((out / "parts").glob("part-*.parquet")))
    assert 2 <= kept < HOST_RUNS
    # Again without --resume: refused, the finished runs untouched.
    before = snapshot(out)
    r = run_cli("batch", exp, "-o", out, "--workers", "2")
    assert r.returncode == 2
    assert (f"{out}: {kept} of {HOST_RUNS} runs done here: --resume continues, --overwrite "
            "starts again") in r.stderr
    assert snapshot(out) == before
    r = run_cli("batch", exp, "-o", out, "--workers", "2", "--resume")
    assert r.returncode == 0, r.stderr
    assert f"resuming: {kept} of {HOST_RUNS} runs done, {HOST_RUNS - kept} to run" in r.stderr
    assert_every_run_once(out)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_killed_dask_worker_loses_no_run(tmp_path):
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    # The `dask` command line of this environment, as a user starts a cluster.
    dask = os.path.join(os.path.dirname(sys.executable), "dask")
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    scheduler = subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                  "--no-dashboard"], **quiet)
    worker = None
    try:
        worker = subprocess.Popen([dask, "worker", address, "--nworkers", "2", "--nthreads", "1",
                                   "--no-dashboard"], **quiet)
        exp = write_experiment(tmp_path, HOST_BODY)
        out = tmp_path / "out"
        batch = start_batch(exp, "-o", out, "--dask", address)
        wait_for_parts(out, 1, timeout_s=180)
        # The nannies live in the `dask worker` process; the workers are its spawned children.
        processes = [p for p in children(worker.pid) if "spawn_main" in cmdline(p)]
        assert len(processes) == 2
        os.kill(processes[0], signal.SIGKILL)
        _, stderr = batch.communicate(timeout=300)
        assert batch.returncode == 0, stderr
        assert_every_run_once(out)
    finally:
        for process in (worker, scheduler):
            if process is not None:
                process.terminate()
                process.wait(timeout=30)


def shrunk(path, name: str, runs: int):
    """A shipped experiment at ``path`` with ``runs`` runs a grid point, its base by absolute
    path, and two of its four controllers (none, feedback)."""
    text = (SCENARIOS / "experiments" / f"{name}.toml").read_text()
    text = re.sub(r"^runs = \d+$", f"runs = {runs}", text, flags=re.M)
    text = re.sub(r'^base = "\.\./(.*)"$',
                  lambda m: f'base = "{SCENARIOS / m[1]}"', text, flags=re.M)
    text, n = re.subn(r'^"control\.kind" = \{grid = \[.*\]\}$',
                      '"control.kind" = {grid = ["none", "feedback"]}', text, flags=re.M)
    assert n == 1
    path.write_text(text)
    return path


def test_side_impacts_vary_the_striker_per_run_and_report_against_delta_v(tmp_path):
    """Keys of a sub-section (collision.striker.*) vary run by run: each row's delta-V is its
    own impact's; the summary and a figure give recovery against delta-V per controller."""
    from postcrash.runner import model_impact_of
    from postcrash.scenario import validate

    experiment = shrunk(tmp_path / "side.toml", "side_impacts", 40)
    r = run_cli("batch", experiment, "-o", tmp_path / "out", "--workers", "2")
    assert r.returncode == 0, r.stderr
    rows = pq.read_table(tmp_path / "out" / "results.parquet").to_pylist()
    assert len(rows) == 80 and not [row for row in rows if row["error"]]
    base = load_experiment(experiment).base_data
    for row in rows[::7]:
        data = json.loads(json.dumps(base))
        for key in ("collision.vx0", "collision.striker.speed", "collision.striker.heading_deg",
                    "collision.striker.mass", "collision.striker.offset_m"):
            *sections, name = key.split(".")
            table = data
            for section in sections:
                table = table.setdefault(section, {})
            table[name] = row[key]
        expected = model_impact_of(validate(data, "side", base=REPO / "scenarios"))
        assert row["delta_v_mps"] == pytest.approx(expected.delta_v_mps, rel=1e-12)
        assert row["pdof_deg"] == pytest.approx(expected.pdof_deg, rel=1e-12)
    assert len({round(row["delta_v_mps"], 9) for row in rows}) == 40  # one impact a run
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    for group in summary["groups"]:
        assert sum(b["runs"] for b in group["by_delta_v"]) == 40
    assert (tmp_path / "out" / "recovery_by_delta_v.png").exists()


def test_the_multi_event_experiment_records_every_impact_of_every_run(tmp_path):
    """multi_event.toml, 3 runs a controller for two of them, on 2 worker processes (several
    SUMO runs in each: libsumo must survive a run ending with vehicles postcrash moves): each
    row carries its impacts' records, which conserve momentum and are impact.solve's; the
    summary and a figure compare the controllers' multiple-event crashes."""
    from postcrash.scene import check, momentum

    experiment = shrunk(tmp_path / "multi.toml", "multi_event", 3)
    r = run_cli("batch", experiment, "-o", tmp_path / "out", "--workers", "2")
    assert r.returncode == 0, r.stderr
    rows = pq.read_table(tmp_path / "out" / "results.parquet").to_pylist()
    assert len(rows) == 6 and not [row for row in rows if row["error"]]
    for row in rows:
        records = json.loads(row["collisions_json"])
        assert len(records) == row["impacts"] >= 1 and records[0]["impact"] == "primary"
        assert row["max_penetration_m"] <= 0.15
        for rec in records:
            assert check(rec) <= 1e-9
            total = rec["a_mass_kg"] + rec["b_mass_kg"]
            pairs = zip(momentum(rec), momentum(rec, after=True), strict=True)
            for before, after in list(pairs)[:2]:
                assert abs(after - before) <= 1e-9 * total * max(1.0, abs(before) / total)
            assert rec["total_energy_loss_j"] >= 0.0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    for group in summary["groups"]:
        assert 0.0 <= group["followed_by_secondary_impact_fraction"] <= 1.0
        assert group["vehicles_involved_mean"] >= 2.0  # the ego and its striker at least
        assert group["expected_mais3_occupants_per_impact"] > 0.0
    assert (tmp_path / "out" / "multiple_events.png").exists()
