"""postcrash in the user's own SUMO: their .sumocfg, and ``attach`` in their own TraCI loop,
with real SUMO (libsumo and TraCI)."""

import json
import math
import os
import re
import subprocess
import sys

import numpy as np
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

import postcrash.sumo
import sumo
from postcrash.errors import InputError
from postcrash.sumo.host import binary

from ..conftest import REPO, SCENARIOS, run_cli
from ..docs_blocks import TRACI_EXAMPLE, section_block

CONFIG = REPO / "networks" / "highway_3lane.sumocfg"
IMPACT = 140.0


def readme_example() -> str:
    """The README's TraCI-loop example, as printed (docs/sumo.md has the same)."""
    return section_block(*TRACI_EXAMPLE)[1]


def run_example(tmp_path, code: str) -> dict:
    """Run the example in a child process from the repository's root, as a user would; the
    metrics it ends with, dumped by a line added after it."""
    out = tmp_path / "metrics.json"
    script = tmp_path / "example.py"
    script.write_text(code + f"\nimport json\njson.dump(m, open({str(out)!r}, 'w'))\n")
    r = subprocess.run([sys.executable, str(script)], cwd=REPO, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    assert re.search(r"recovered: True after \d+\.\d\d s, peak lateral deviation \d+\.\d\d m",
                     r.stdout), r.stdout
    return json.loads(out.read_text())


@pytest.fixture(scope="module")
def config_run(tmp_path_factory):
    """``postcrash run`` on the scenario with [sumo] config, and plain ``sumo -c`` on it."""
    tmp = tmp_path_factory.mktemp("config")
    r = run_cli("run", SCENARIOS / "sumo_config.toml", "-o", tmp / "run")
    assert r.returncode == 0, r.stderr
    plain = tmp / "plain.parquet"
    subprocess.run([binary("sumo"), "-c", str(CONFIG), "--fcd-output", str(plain),
                    "--fcd-output.acceleration", "true"], check=True, capture_output=True,
                   env={**os.environ, "SUMO_HOME": sumo.SUMO_HOME})
    return tmp / "run", plain


def test_a_config_of_its_own_runs_and_recovers(config_run):
    run, _ = config_run
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["recovered"] is True and metrics["status"] == "ok"
    assert metrics["peak_lateral_deviation_m"] > 1.0  # pushed out, then back
    assert metrics["back_in_original_lane"] is True
    log = (run / "sumo.log").read_text()
    # The configuration's own files were loaded, and the log says what postcrash added.
    assert "highway_3lane.add.xml" in log
    assert f"postcrash: configuration {CONFIG}" in log
    assert "postcrash: added --collision.action warn" in log and "--fcd-output fcd.parquet" in log
    # Its options are in effect: 0.05 s steps from 100 s.
    t = pq.read_table(run / "fcd.parquet", columns=["timestep_time"])["timestep_time"]
    assert pc.min(t).as_py() == pytest.approx(100.0)
    times = sorted(set(t.to_pylist()))
    assert times[1] - times[0] == pytest.approx(0.05)


def test_its_fcd_before_the_impact_is_plain_sumo_s(config_run):
    run, plain = config_run
    ours, theirs = pq.read_table(run / "fcd.parquet"), pq.read_table(plain)

    def until(table, t):
        return table.filter(pc.less_equal(table["timestep_time"], t + 1e-9))

    assert until(ours, IMPACT).num_rows > 10_000
    assert until(ours, IMPACT).equals(until(theirs, IMPACT))
    # And after it the ego is postcrash's.
    assert not until(ours, IMPACT + 0.05).equals(until(theirs, IMPACT + 0.05))


def test_scenario_keys_and_args_override_the_config(tmp_path):
    scenario = tmp_path / "s.toml"
    scenario.write_text(f"""
backend = "sumo"
duration = 2.0
[sumo]
config = "{CONFIG}"
step_length = 0.1
end = 143.0
args = ["--time-to-teleport", "300"]
[collision]
time = {IMPACT}
vy0 = 2.0
""")
    r = run_cli("run", scenario, "-o", tmp_path / "out")
    assert r.returncode == 0, r.stderr
    log = (tmp_path / "out" / "sumo.log").read_text()
    assert "override: --step-length 0.1 --end 143.0" in log
    assert "postcrash: sumo.args: --time-to-teleport 300" in log
    t = pq.read_table(tmp_path / "out" / "fcd.parquet")["timestep_time"].to_pylist()
    assert max(t) == pytest.approx(142.9) and sorted(set(t))[1] - min(t) == pytest.approx(0.1)


@pytest.mark.parametrize(("text", "needle"), [
    ('config = "nowhere.sumocfg"', "sumo.config = 'nowhere.sumocfg': expected an existing file"),
    ('config = "{bad}"', "expected a SUMO configuration (XML)"),
    ('config = "{routes}"', "expected a SUMO configuration (<configuration>), not <routes>"),
    ('routes = "{routes}"', "sumo.network = missing: expected a network"),
])
def test_bad_configs_exit_2_naming_the_key(tmp_path, text, needle):
    bad = tmp_path / "bad.sumocfg"
    bad.write_text("<configuration><input>")
    routes = REPO / "networks" / "highway_3lane.rou.xml"
    scenario = tmp_path / "s.toml"
    scenario.write_text(f'backend = "sumo"\n[sumo]\n{text.format(bad=bad, routes=routes)}\n')
    r = run_cli("run", scenario, "-o", tmp_path / "out")
    assert r.returncode == 2, r.stderr
    assert str(scenario) in r.stderr and needle in r.stderr, r.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("interface", ["libsumo", "traci"])
def test_the_readme_example_gives_postcrash_run_s_metrics(tmp_path, config_run, interface):
    code = readme_example()
    assert code.startswith("import libsumo as sim  # or: import traci as sim\n")
    if interface == "traci":
        code = code.replace("import libsumo as sim  # or: import traci as sim",
                            "import traci as sim")
    theirs = run_example(tmp_path, code)
    run, _ = config_run
    ours = json.loads((run / "metrics.json").read_text())
    # The same record but the SSM's TTC, which needs the SSM output postcrash run configures.
    assert set(theirs) == set(ours)
    assert theirs.pop("min_ttc_s") is None
    ours.pop("min_ttc_s")
    assert theirs["recovered"] is True and theirs["secondary_collisions"] == 0
    for key, value in ours.items():
        if isinstance(value, float):
            assert math.isclose(theirs[key], value, rel_tol=1e-9, abs_tol=1e-12), key
        else:
            assert theirs[key] == value, key


def small_command(nets, end: float = 40.0) -> list[str]:
    return [binary("sumo"), "--net-file", str(nets / "small.net.xml"), "--route-files",
            str(nets / "small.rou.xml"), "--step-length", "0.1", "--end", str(end),
            "--lateral-resolution", "0.8", "--collision.action", "warn", "--no-step-log"]


@pytest.fixture
def libsumo_sim(side_by_side):
    import libsumo

    libsumo.start(small_command(side_by_side))
    yield libsumo
    libsumo.close()


def step_until(sim, recoveries, limit: int = 1000) -> None:
    for _ in range(limit):
        if all(r.finished for r in recoveries):
            return
        sim.simulationStep()
    raise AssertionError("the recoveries did not finish")


def test_two_recoveries_on_a_labelled_traci_connection(side_by_side):
    import traci

    traci.start(small_command(side_by_side), label="mine")
    conn = traci.getConnection("mine")
    try:
        ego = postcrash.sumo.attach(conn, "ego", 5.0, duration=3.0,
                                    collision={"vy0": -2.0}, control={"kind": "feedback"})
        buddy = postcrash.sumo.attach(conn, "buddy", 6.0, duration=3.0,
                                      collision={"vy0": 1.0, "wz0": -0.1},
                                      control={"kind": "feedback"})
        assert isinstance(ego, traci.StepListener) and not ego.finished
        step_until(conn, [ego, buddy])
        # Handed back to SUMO, which drives them again.
        assert conn.vehicle.getSpeedMode("ego") == 31
        speeds = [conn.vehicle.getSpeed("buddy")]
        conn.simulationStep()
        speeds.append(conn.vehicle.getSpeed("buddy"))
    finally:
        conn.close()
    for recovery, t0 in ((ego, 5.0), (buddy, 6.0)):
        m = recovery.metrics()
        assert m["impact_time_s"] == t0 and recovery.end_time == pytest.approx(t0 + 3.0)
        tr = recovery.trajectory()
        assert tr["t"][-1] == pytest.approx(3.0) and len(tr["t"]) == 301
        assert m["status"] == "ok" and m["back_in_original_lane"] is True
    assert ego.trajectory()["lateral_error"].min() < -0.05  # pushed right, buddy left
    assert buddy.trajectory()["lateral_error"].max() > 0.02
    assert abs(speeds[1] - speeds[0]) < 0.5


def test_attach_checks_its_keywords(libsumo_sim):
    sim = libsumo_sim
    sim.simulationStep()  # the next step's state is labelled 0.1 s
    cases = [
        (dict(time=-1.0), "time = -1: expected a time not in the past"),
        (dict(time=0.0), "time = 0: expected a time not in the past (the simulation is at 0.1"),
        (dict(time=5.05), "time = 5.05: expected a time on the simulation's steps"),
        (dict(substep=0.003, log_interval=0.03, duration=3.0,
              control={"kind": "feedback", "rate_hz": 100 / 3}),
         "substep = 0.003: expected a step that divides the simulation's "
                             "step length (0.1 s)"),
        (dict(collision={"vy0": "fast"}), "collision.vy0 = 'fast': expected a number"),
        (dict(control={"kind": "warp"}), "control.kind = 'warp': expected one of"),
        (dict(duration=-2.0), "duration = -2.0: expected a number > 0"),
        (dict(colision={}), "colision: unknown key"),
        (dict(collision={"time": 3.0}), "collision.time = 3.0: given as attach's time argument"),
        (dict(sumo={"network": "x.net.xml"}), "sumo.network = 'x.net.xml': expected no network "
                                              "here: the simulation postcrash attaches to"),
        (dict(sumo={"step_length": 0.2}), "sumo.step_length = 0.2: expected no step_length"),
        (dict(backend="model"), "backend = 'model': not a keyword of attach"),
    ]
    for keywords, needle in cases:
        keywords = {"time": 5.0, **keywords}
        with pytest.raises(InputError) as e:
            postcrash.sumo.attach(sim, "ego", keywords.pop("time"), **keywords)
        assert str(e.value).startswith("postcrash.sumo.attach: "), str(e.value)
        assert needle in str(e.value), str(e.value)


@pytest.mark.parametrize(("vehicle", "time", "needle"), [
    ("eg0", 5.0, "expected a vehicle driving at 5 s; there is no such vehicle in the "
                 "simulation; did you mean 'ego'?"),
    ("early", 5.0, "it arrived at 2."),
])
def test_a_vehicle_not_there_at_the_impact_raises_from_that_step(libsumo_sim, vehicle, time,
                                                                 needle):
    recovery = postcrash.sumo.attach(libsumo_sim, vehicle, time, duration=1.0)
    steps = 0
    with pytest.raises(InputError) as e:
        for steps in range(1, 100):  # noqa: B007
            libsumo_sim.simulationStep()
    assert steps == round(time / 0.1) + 1  # the step whose state is labelled `time`
    assert needle in str(e.value) and "collision.vehicle" in str(e.value), str(e.value)
    assert not recovery.started
    with pytest.raises(RuntimeError, match="has not started"):
        recovery.metrics()
    libsumo_sim.removeStepListener(recovery.getID())


def test_stepping_past_a_running_recovery_is_refused(libsumo_sim):
    recovery = postcrash.sumo.attach(libsumo_sim, "ego", 3.0, duration=2.0)
    libsumo_sim.simulationStep(3.1)  # to the impact, in one call: fine
    assert recovery.started
    with pytest.raises(RuntimeError, match="without a target time while a recovery runs"):
        libsumo_sim.simulationStep(4.0)
    recovery.close()


@pytest.mark.parametrize(("step", "control", "substep"), [
    (0.05, {"kind": "feedback"}, 0.001),  # 1 ms, the float 0.001 bit for bit, as before
    (0.1, {"kind": "feedback", "rate_hz": 30.0}, 1 / 1200),  # 1 ms is not 1/30 s in whole
])
def test_with_no_substep_attach_takes_the_longest_that_fits_the_step(side_by_side, step,
                                                                      control, substep):
    import libsumo

    command = small_command(side_by_side)
    command[command.index("--step-length") + 1] = str(step)
    libsumo.start(command)
    try:
        recovery = postcrash.sumo.attach(libsumo, "ego", 5.0, duration=2.0,
                                         collision={"vy0": -1.0}, control=control)
        assert recovery.scenario.substep == substep
        step_until(libsumo, [recovery])
    finally:
        libsumo.close()
    m = recovery.metrics()
    assert m["substep_s"] == substep and m["status"] == "ok"
    assert recovery.trajectory()["t"][-1] == pytest.approx(2.0)


def test_attach_drives_the_mpc_kind(libsumo_sim):
    """``control.kind = "mpc"`` on a user's own loop: the planner updates at its rate (10 Hz,
    3 s: 30), within the steering's limits, and drives otherwise than the feedback law."""
    mpc = postcrash.sumo.attach(libsumo_sim, "ego", 5.0, duration=3.0,
                                collision={"vy0": -2.0, "wz0": 0.3}, control={"kind": "mpc"})
    step_until(libsumo_sim, [mpc])
    m = mpc.metrics()
    assert m["mpc_updates"] == 30 and m["mpc_fallbacks"] == 0
    assert 0 <= m["mpc_handed"] < 30  # some periods the plan's
    tr = mpc.trajectory()
    assert np.abs(tr["steer"]).max() <= 0.5 + 1e-9
    assert np.all(np.isfinite(tr["lateral_error"]))
    assert m["peak_lateral_deviation_m"] < 3.2
