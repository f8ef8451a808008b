"""The optimal-control oracle (DESIGN §3.11): its equations are the kernel's, it converges on a
paper case no worse than the warm start, and `postcrash optimal` writes its files."""

import json

import casadi as ca
import numpy as np
import pyarrow.parquet as pq
import pytest

from postcrash import models
from postcrash.cli import main
from postcrash.optimal import solve
from postcrash.optimal_model import body_rates
from postcrash.paper import paper_scenario
from postcrash.takeover import TRAJECTORY_COLUMNS
from postcrash.vehicle import PRESETS

from .conftest import REPO

COMBINATIONS = [(m, t) for m in ("generalized", "reference_3dof")
                for t in ("linear", "fiala", "pacejka")]


def _casadi_rates(model, tyres, p, brakes=False, **kw):
    x = ca.SX.sym("x", 9)
    b = [x[5 + i] for i in range(4)] if brakes else None
    out = ca.vertcat(*body_rates(model, tyres, x[0], x[1], x[2], x[3], x[4], p, b, **kw))
    return ca.Function("rates", [x], [out])


def _random_states(rng, tyres, n=300):
    """Body velocities of a spinning, sliding car (backwards too on saturating tyres), steering
    and a force either way."""
    low = 1.0 if tyres == "linear" else -15.0
    return np.column_stack([rng.uniform(low, 40.0, n), rng.uniform(-20.0, 20.0, n),
                            rng.uniform(-3.0, 3.0, n), rng.uniform(-0.5, 0.5, n),
                            rng.uniform(-8000.0, 8000.0, n)])


@pytest.mark.parametrize("preset", ["paper", "commonroad_bmw_320i"])
@pytest.mark.parametrize(("model", "tyres"), COMBINATIONS)
def test_the_equations_are_the_kernels(preset, model, tyres):
    p = PRESETS[preset].with_overrides(friction=0.8).as_tuple()
    rates = _casadi_rates(model, tyres, p)
    rng = np.random.default_rng(17)
    for vx, vy, wz, d, f in _random_states(rng, tyres):
        state = np.array([vx, vy, wz, 0.0, 0.0, 0.3])
        kernel = np.array(models.derivative(models.model_id(model, tyres), state, d, f, p)[:3])
        oracle = np.array(rates([vx, vy, wz, d, f, 0, 0, 0, 0])).ravel()
        assert np.abs(oracle - kernel).max() <= 1e-9 * max(1.0, np.abs(kernel).max())


@pytest.mark.parametrize(("model", "tyres"), COMBINATIONS)
def test_wheel_brakes_off_are_no_brakes_and_the_left_ones_yaw_left(model, tyres):
    p = PRESETS["paper"].as_tuple()
    plain, braked = _casadi_rates(model, tyres, p), _casadi_rates(model, tyres, p, brakes=True)
    state = [25.0, -3.0, 0.4, 0.05, 300.0]
    assert np.allclose(np.array(braked([*state, 0, 0, 0, 0])),
                       np.array(plain([*state, 0, 0, 0, 0])), rtol=1e-12, atol=1e-12)
    left = float(braked([*state, 800.0, 0.0, 800.0, 0.0])[2])
    right = float(braked([*state, 0.0, 800.0, 0.0, 800.0])[2])
    assert left > float(plain([*state, 0, 0, 0, 0])[2]) > right


def test_the_smoothing_moves_the_saturating_tyres_little_away_from_rest():
    """The NLP's |u| smoothed (0.05 m/s) and the brakes' fade left out: at a wheel speed of
    1 m/s or more and a tractive force, within 0.3 % of the kernel."""
    p = PRESETS["paper"].as_tuple()
    for tyres in ("fiala", "pacejka"):
        exact = _casadi_rates("generalized", tyres, p)
        smooth = _casadi_rates("generalized", tyres, p, smooth_mps=0.05, fade=False)
        for state in ([20.0, -5.0, 1.0, 0.1, 500.0], [2.0, 8.0, 2.0, -0.3, 0.0]):
            a, b = np.array(exact([*state, 0, 0, 0, 0])), np.array(smooth([*state, 0, 0, 0, 0]))
            assert np.abs(a - b).max() <= 3e-3 * np.abs(a).max()


@pytest.fixture(scope="module")
def case2():
    return solve(paper_scenario(2, "generalized", True))


def test_the_oracle_converges_on_case2_no_worse_than_the_paper_law(case2):
    r = case2.record
    assert r["converged"] and r["status"] == "Solve_Succeeded"
    assert r["source"] == "oracle"
    assert r["peak_lateral_deviation_m"] <= r["warm_start"]["peak_lateral_deviation_m"]
    assert r["recoverable"] is True
    assert r["time_to_recovery_s"] <= r["warm_start"]["time_to_recovery_s"]
    # Its inputs through the kernel give the same peak, to a few centimetres.
    assert abs(r["replay"]["peak_lateral_deviation_m"] - r["peak_lateral_deviation_m"]) < 0.05
    steer = case2.trajectory["steer"]
    assert np.abs(steer).max() <= r["limits"]["max_steer_rad"] + 1e-6
    rate = np.abs(np.diff(steer) / np.diff(case2.trajectory["t"]))
    assert rate.max() <= r["limits"]["max_steer_rate_rad_s"] + 1e-6


def test_postcrash_optimal_writes_its_files(tmp_path, capsys):
    out = tmp_path / "opt"
    rc = main(["optimal", str(REPO / "scenarios" / "paper_case1_generalized.toml"), "-o",
               str(out), "--set", "duration=10.0"])
    assert rc == 0, capsys.readouterr().err
    assert {p.name for p in out.iterdir()} == {"trajectory.parquet", "optimal.json",
                                               "optimal.png", ".postcrash.json"}
    assert json.loads((out / ".postcrash.json").read_text())["files"] == [
        "optimal.json", "optimal.png", "trajectory.parquet"]
    record = json.loads((out / "optimal.json").read_text())
    for key in ("peak_lateral_deviation_m", "recoverable", "time_to_recovery_s", "status",
                "solve_s"):
        assert key in record
    table = pq.read_table(out / "trajectory.parquet")
    assert table.column_names == list(TRAJECTORY_COLUMNS)
    assert table.num_rows == 1001
    assert "oracle" in capsys.readouterr().out


def test_a_host_scenario_is_refused_naming_backend(capsys):
    rc = main(["optimal", str(REPO / "scenarios" / "sumo_case1.toml"), "-o", "/nonexistent/x"])
    assert rc == 2
    assert "backend = 'sumo'" in capsys.readouterr().err


def test_a_bad_key_is_refused_naming_it(capsys):
    rc = main(["optimal", str(REPO / "scenarios" / "paper_case1_generalized.toml"), "-o",
               "/nonexistent/x", "--set", "control.max_steer_rad=-1"])
    assert rc == 2
    assert "max_steer_rad" in capsys.readouterr().err


def test_a_batch_adds_the_oracles_columns_to_the_runs_that_failed(tmp_path):
    from postcrash.batch import run_batch

    experiment = tmp_path / "oracle.toml"
    experiment.write_text(
        f'base = "{REPO / "scenarios" / "paper_case2_generalized.toml"}"\n'
        'runs = 1\nseed = 3\noracle = "failed"\n[vary]\n'
        '"collision.vy0" = {uniform = [9.0, 11.0]}\n'
        '"control.kind" = {grid = ["heuristic", "none"]}\n')
    result = run_batch(experiment, tmp_path / "out")
    table = pq.read_table(tmp_path / "out" / "results.parquet").to_pydict()
    for recovered, converged in zip(table["recovered"], table["oracle_converged"],
                                    strict=True):
        # The paper's law recovers these impacts: the oracle is solved for the failures alone.
        assert (converged is None) == recovered
    none = [g for g in result["groups"] if g["point"]["control.kind"] == "none"][0]["oracle"]
    assert none["oracle_converged"] == 1 and none["recoverable"] == 1
    assert none["recovered_of_recoverable"] == 0.0
    assert none["peak_minus_oracle_m"]["p50"] > 0.0


def test_the_oracle_warm_starts_from_an_mpc_run(tmp_path, capsys):
    """``postcrash optimal`` of a scenario under mpc: its warm start is the mpc's run, and
    its peak no worse than that run's."""
    out = tmp_path / "opt"
    rc = main(["optimal", str(REPO / "scenarios" / "paper_case1_generalized.toml"), "-o",
               str(out), "--set", "duration=10.0", "--set", "control.kind=mpc"])
    assert rc == 0, capsys.readouterr().err
    record = json.loads((out / "optimal.json").read_text())
    warm = record["warm_start"]
    assert warm["control"] == "mpc" and warm["recovered"] is True
    assert record["peak_lateral_deviation_m"] <= warm["peak_lateral_deviation_m"]
