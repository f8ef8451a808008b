import json
import os
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

from .conftest import SCENARIOS

CASE1 = SCENARIOS / "paper_case1_generalized.toml"
COLUMNS = ["t", "x", "y", "psi", "vx", "vy", "wz", "steer", "force", "lateral_error",
           "heading_error"]


def test_run_writes_the_run_folder(cli, tmp_path):
    out = tmp_path / "run"
    r = cli("run", CASE1, "-o", out)
    assert r.returncode == 0, r.stderr
    assert "recovered after" in r.stdout and "not recovered" not in r.stdout
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["recovered"] is True and metrics["status"] == "ok"
    table = pq.read_table(out / "trajectory.parquet")
    assert table.column_names == COLUMNS
    assert table.num_rows == 2001
    t = table.column("t").to_numpy()
    assert t[0] == 0.0 and t[-1] == pytest.approx(20.0)
    assert json.loads((out / "scenario.json").read_text())["resolved"]["vehicle"]["lf"] == 1.34
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_run_replaces_its_own_previous_output_whole(cli, tmp_path):
    out = tmp_path / "run"
    assert cli("run", CASE1, "-o", out, "--set", "duration=3").returncode == 0
    # A file of the earlier run's that this one does not write goes with it: postcrash wrote it.
    (out / "trajectory_striker.parquet").write_bytes((out / "trajectory.parquet").read_bytes())
    marker = json.loads((out / ".postcrash.json").read_text())
    marker["files"].append("trajectory_striker.parquet")
    (out / ".postcrash.json").write_text(json.dumps(marker))
    r = cli("run", CASE1, "-o", out, "--set", "control.kind=none")
    assert r.returncode == 0, r.stderr
    assert not (out / "trajectory_striker.parquet").exists()
    assert json.loads((out / "metrics.json").read_text())["recovered"] is False


def test_check_validates_without_writing(cli, tmp_path):
    r = cli("check", CASE1, cwd=tmp_path)
    assert r.returncode == 0 and "ok" in r.stdout
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(("content", "sets", "needles"), [
    ("[vehicle]\nm = -1750.0\n", [], ["vehicle.m", "-1750.0", "> 0"]),
    ("[collision]\nvelocity = 3\n", [], ["collision.velocity", "unknown key"]),
    ('[model]\nname = "bycicle"\n', [], ["model.name", "'bycicle'", "'generalized'"]),
    ("", ["collision.vx0=0"], ["collision.vx0", "> 0", "--set"]),
    ("[collision\nvx0 = 3\n", [], ["not valid TOML", "line 1"]),
    ('[control]\nkind = "feedback"\ngain = 2.0\n', [], ["control.gain", "unknown key",
                                                        "max_steer_rad"]),
    ('[control]\nkind = "feedback"\n', ["control.max_steer_rad=0"],
     ["control.max_steer_rad", "> 0"]),
    ('[control]\nkind = "feedback"\nmax_steer_rate_rad_s = -0.6\n', [],
     ["control.max_steer_rate_rad_s", "> 0"]),
    ('[control]\nkind = "feedback"\nrate_hz = 300.0\n', [],
     ["control.rate_hz", "300.0", "whole number of substeps"]),
    ('[control]\nkind = "tuned"\ntune_budget = 0\n', [], ["control.tune_budget", "> 0"]),
    ('[control]\nkind = "pid"\n', [], ["control.kind", "'pid'", "'feedback'"]),
    ("", ["duration=1e12"], ["duration", "fits in memory", "GiB"]),
    ('[model]\ntyres = "slick"\n', [], ["model.tyres", "'fiala'"]),
    ("[vehicle]\nfriction = 0.0\n", [], ["vehicle.friction", "> 0"]),
])
def test_bad_input_exits_2_with_one_message_and_writes_nothing(cli, tmp_path, content, sets,
                                                               needles):
    scenario = tmp_path / "bad.toml"
    scenario.write_text(content)
    out = tmp_path / "out"
    args = [a for s in sets for a in ("--set", s)]
    r = cli("run", scenario, "-o", out, *args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert str(scenario) in lines[0]
    for needle in needles:
        assert needle in lines[0], lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


def test_missing_scenario_file_exits_2(cli, tmp_path):
    r = cli("run", tmp_path / "absent.toml", "-o", tmp_path / "out")
    assert r.returncode == 2
    assert "absent.toml: no such file" in r.stderr
    assert list(tmp_path.iterdir()) == []


def test_slow_run_with_strong_steering_stays_finite(cli, tmp_path):
    out = tmp_path / "slow"
    r = cli("run", CASE1, "-o", out, "--set", "collision.vx0=1.5", "--set", "control.a1_deg=25",
            "--set", "control.k_dir=1.0", "--set", "control.a_c=-300")
    assert r.returncode == 0, r.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "low_speed" and metrics["kinematic_from_s"] >= 0.0
    table = pq.read_table(out / "trajectory.parquet")
    for name in table.column_names:
        assert np.all(np.isfinite(table.column(name).to_numpy())), name
    assert metrics["max_steer_rad"] > 0.3


def test_usage_errors_exit_2(cli):
    assert cli("run").returncode == 2
    assert cli("fly").returncode == 2
    assert cli("--help").returncode == 0


def test_a_diverging_run_completes_with_its_status_and_message(cli, tmp_path):
    out = tmp_path / "tiny"
    r = cli("run", CASE1, "-o", out, "--set", "vehicle.m=1e-9")
    assert r.returncode == 0, r.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "diverged" and "needs a substep below" in metrics["message"]
    table = pq.read_table(out / "trajectory.parquet")
    for name in table.column_names:
        assert np.all(np.isfinite(table.column(name).to_numpy())), name


def test_a_run_of_billions_of_substeps_is_refused_with_the_reason(cli, tmp_path):
    r = cli("run", CASE1, "-o", tmp_path / "out", "--set", "substep=1e-9")
    assert r.returncode == 2
    message = r.stderr.strip().splitlines()[-1]
    assert "substep = 1e-09: expected a run of at most 1e+09 sub-steps" in message
    assert "is 2e+10, about" in message and "min of RK4" in message
    assert not (tmp_path / "out").exists()


def test_a_long_run_reports_progress_and_runs_the_same(monkeypatch):
    from postcrash import runner
    from postcrash.scenario import load_scenario

    scenario = load_scenario(CASE1)
    whole = runner.run_scenario(scenario)
    heard = []
    monkeypatch.setattr(runner, "PROGRESS_SUBSTEPS", 0)
    chunked = runner.run_scenario(scenario, progress=lambda *a: heard.append(a))
    assert len(heard) == 20 and heard[-1][:2] == (pytest.approx(20.0), 20.0)
    assert all(left >= 0.0 for _, _, left in heard)
    assert [t for t, _, _ in heard] == sorted(t for t, _, _ in heard)
    for name, column in whole.trajectory.items():
        assert np.array_equal(column, chunked.trajectory[name]), name


def test_the_first_run_says_it_compiles_and_a_cached_one_does_not(tmp_path):
    """Real processes on an empty numba cache: the first run of a kernel says it compiles,
    the second loads the cache and says nothing of it."""
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "cache")}
    env.pop("NUMBA_CACHE_DIR", None)
    args = [sys.executable, "-m", "postcrash", "run",
            str(SCENARIOS / "paper_case1_generalized.toml"), "--set", "duration=1", "-o"]
    first = subprocess.run([*args, str(tmp_path / "a")], env=env, capture_output=True,
                           text=True, check=True)
    assert "postcrash: compiling the kernels of this run's" in first.stderr
    second = subprocess.run([*args, str(tmp_path / "b")], env=env, capture_output=True,
                            text=True, check=True)
    assert "compiling" not in second.stderr
