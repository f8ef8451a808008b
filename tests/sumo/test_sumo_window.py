"""A recovery window that does not fit in the SUMO simulation is an error before anything
runs, not a score; asked for (``metrics.allow_truncated``), it runs and is marked."""

import json
import subprocess
import sys

import pyarrow.parquet as pq
import pytest

from ..conftest import REPO, SCENARIOS, run_cli
from .conftest import write_scenario

CASE1 = SCENARIOS / "sumo_case1.toml"  # sumo.end 180 s, duration 20 s


def test_a_window_past_sumo_s_end_is_refused_before_anything_runs(tmp_path):
    out = tmp_path / "run"
    r = run_cli("run", CASE1, "-o", out, "--set", "collision.time=175")
    assert r.returncode == 2, r.stderr
    assert "collision.time = 175: " in r.stderr and "SUMO's end (180 s, sumo.end)" in r.stderr
    assert "at most 160 s; only 5 s of it would run" in r.stderr
    assert "metrics.allow_truncated = true" in r.stderr
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(("time", "truncated", "last"), [
    (180, "false", "160"), (185, "false", "160"), (180, "true", "179.9")])
def test_an_impact_at_or_after_sumo_s_end_names_the_last_time(tmp_path, time, truncated, last):
    out = tmp_path / "run"
    r = run_cli("run", CASE1, "-o", out, "--set", f"collision.time={time}",
                "--set", f"metrics.allow_truncated={truncated}")
    assert r.returncode == 2, r.stderr
    assert (f"collision.time = {time}.0: expected an impact before SUMO's end (180 s): at most "
            f"{last} s") in r.stderr
    assert not out.exists()


def test_a_window_cut_short_asked_for_is_run_and_marked(tmp_path, side_by_side):
    """The small network ended at 20 s, an impact at 15 s with a 10 s window: 5 s run."""
    scenario = write_scenario(tmp_path, side_by_side, name="cut", time=15.0, vy0=0.5,
                              kind="feedback")
    out = tmp_path / "run"
    r = run_cli("run", scenario, "-o", out, "--set", "sumo.end=20")
    assert r.returncode == 2 and "only 5 s of it would run" in r.stderr, r.stderr
    r = run_cli("run", scenario, "-o", out, "--set", "sumo.end=20",
                "--set", "metrics.allow_truncated=true")
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "truncated" and m["recovered"] is None
    assert m["time_to_recovery_s"] is None and "5 s into the 10 s window" in m["recovered_reason"]
    assert (m["duration_s"], m["window_s"]) == (10.0, 5.0)
    t = pq.read_table(out / "trajectory.parquet", columns=["t"])["t"].to_pylist()
    assert t[-1] == pytest.approx(5.0)
    assert "status truncated" in r.stdout


ATTACHED = """
import json, sys
import libsumo
import postcrash.sumo
from postcrash.errors import InputError
from postcrash.sumo.host import binary

net = sys.argv[1]
libsumo.start([binary("sumo"), "-n", f"{net}/small.net.xml", "-r", f"{net}/small.rou.xml",
               "--collision.action", "warn", "--no-step-log", "true", "--end", "20"])
said = {}
for time in (15.0, 20.0):
    try:
        postcrash.sumo.attach(libsumo, "ego", time, duration=10.0, collision={"vy0": 0.5})
    except InputError as e:
        said[time] = str(e)
recovery = postcrash.sumo.attach(libsumo, "ego", 15.0, duration=10.0, collision={"vy0": 0.5},
                                 control={"kind": "feedback"},
                                 metrics={"allow_truncated": True})
while libsumo.simulation.getTime() < 20.0 - 1e-9:
    libsumo.simulationStep()
recovery.close()
m = recovery.metrics()
libsumo.close()
print(json.dumps({"said": said, "status": m["status"], "window_s": m["window_s"]}))
"""


def test_attach_knows_the_simulation_s_end(tmp_path, side_by_side):
    script = tmp_path / "attached.py"
    script.write_text(ATTACHED)
    r = subprocess.run([sys.executable, str(script), str(side_by_side)], cwd=REPO,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    seen = json.loads(r.stdout.splitlines()[-1])
    assert "attach: time = 15: " in seen["said"]["15.0"]
    assert "at most 10 s; only 5 s of it would run" in seen["said"]["15.0"]
    assert "attach: time = 20: expected an impact before SUMO's end (20 s, the " \
           "simulation's --end): at most 10 s" in seen["said"]["20.0"]
    assert seen["status"] == "truncated" and seen["window_s"] == pytest.approx(5.0)
