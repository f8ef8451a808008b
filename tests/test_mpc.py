"""The model-predictive controller (DESIGN §3.12, ``control.kind = "mpc"``): a planner
outside the kernel, its updates cut into the run at its rate; the same run twice bit for bit;
its inputs within the actuators' limits; the same in a batch as alone, and on Dask."""

import tomllib
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from postcrash.batch import run_batch
from postcrash.batch.store import TIMING_COLUMNS
from postcrash.runner import run_scenario
from postcrash.scenario import validate

from .conftest import run_cli

REPO = Path(__file__).resolve().parents[1]
SIDE = REPO / "scenarios" / "side_impact.toml"


def _side(duration: float = 3.0, **control) -> dict:
    data = tomllib.loads(SIDE.read_text())
    data["duration"] = duration
    data["control"] = {"kind": "mpc", **control}
    return data


def _run(data: dict, tmp_path: Path):
    return run_scenario(validate(data, "test", base=REPO / "scenarios"), tmp_path, "test",
                        plot=False)


def test_an_mpc_run_is_the_same_twice_and_within_its_limits(tmp_path):
    first, second = _run(_side(), tmp_path / "a"), _run(_side(), tmp_path / "b")
    for name, column in first.trajectory.items():
        assert np.array_equal(column, second.trajectory[name]), name
    timing = {k for k in first.metrics
              if k.startswith("mpc_") and k.endswith(("p50", "p99", "search_ms"))}
    assert {k: v for k, v in first.metrics.items() if k not in timing} == \
        {k: v for k, v in second.metrics.items() if k not in timing}
    m = first.metrics
    assert m["mpc_updates"] == 30  # 3 s at 10 Hz
    assert m["mpc_fallbacks"] == 0
    assert m["mpc_qp_ms_p50"] > 0.0
    tr = first.trajectory
    assert np.abs(tr["steer"]).max() <= 0.5 + 1e-9
    rate = np.abs(np.diff(tr["steer"]) / np.diff(tr["t"]))
    assert rate.max() <= 0.6 + 1e-6
    assert np.abs(tr["steer"]).max() > 0.05  # it steers


def test_mpc_brakes_single_wheels_only_with_wheel_brakes(tmp_path):
    off = _run(_side(wheel_brakes=False), tmp_path / "off")
    on = _run(_side(), tmp_path / "on")
    assert not np.array_equal(off.trajectory["wz"], on.trajectory["wz"])
    assert off.metrics["mpc_fallbacks"] == 0


def test_a_batch_runs_mpc_alone_as_a_single_run(tmp_path):
    """In a model-backend batch the mpc runs are single runs (the kernel cannot call the QP
    solver): their rows hold the single run's metrics; the feedback's go through the
    kernel as before."""
    experiment = tmp_path / "experiment.toml"
    experiment.write_text(f'''base = "{SIDE}"
runs = 2
seed = 3

[vary]
"collision.striker.speed" = {{uniform = [8.0, 14.0]}}
"control.kind" = {{grid = ["feedback", "mpc"]}}
''')
    short = tmp_path / "side.toml"
    short.write_text(SIDE.read_text().replace("duration = 20.0", "duration = 3.0"))
    experiment.write_text(experiment.read_text().replace(str(SIDE), str(short)))
    run_batch(experiment, tmp_path / "out", workers=1)
    table = pq.read_table(tmp_path / "out" / "results.parquet")
    rows = table.drop(list(TIMING_COLUMNS)).to_pylist()
    mpc = [r for r in rows if r["control.kind"] == "mpc"]
    assert len(mpc) == 2 and all(r["error"] is None for r in rows)
    for row in mpc:
        data = tomllib.loads(short.read_text())
        data["collision"]["striker"]["speed"] = row["collision.striker.speed"]
        data["control"] = {**data["control"], "kind": "mpc"}
        single = _run(data, tmp_path / row["run_id"]).metrics
        assert row["peak_lateral_deviation_m"] == single["peak_lateral_deviation_m"]
        assert row["mpc_updates"] == single["mpc_updates"] == 30
        assert row["mpc_fallbacks"] == single["mpc_fallbacks"]
    assert all(r["mpc_updates"] is None for r in rows if r["control.kind"] == "feedback")
    # On two processes (the mpc's runs in a pool after the kernel's) and on a local Dask
    # cluster (a real scheduler and two workers): the same rows.
    for name, dask in (("pool", None), ("dask", "local")):
        run_batch(experiment, tmp_path / name, workers=2, dask=dask)
        again = pq.read_table(tmp_path / name / "results.parquet").drop(list(TIMING_COLUMNS))
        assert again.equals(table.drop(list(TIMING_COLUMNS))), name


def test_an_mpc_interval_not_a_whole_number_of_updates_is_refused(tmp_path):
    scenario = tmp_path / "s.toml"
    scenario.write_text(SIDE.read_text().replace('kind = "feedback"', 'kind = "mpc"')
                        + "\n[control.mpc]\ndt_s = 0.07\n")
    result = run_cli("run", scenario, "-o", tmp_path / "out")
    assert result.returncode == 2
    assert "mpc.dt_s" in result.stderr and "0.07" in result.stderr
    assert "whole number of update periods" in result.stderr
    assert not (tmp_path / "out").exists()


def test_the_qp_bounds_the_peak_on_both_sides_of_the_path():
    """The epigraph P of a QP is at least |ē_y + δe_y| at every interval, a slide to the
    right (e_y < 0, the striker from the left) included."""
    from postcrash.runner import model_takeover

    takeover = model_takeover(validate(_side(), "test", base=REPO / "scenarios"))
    takeover.advance_steps(400)
    planner = takeover.planner
    state = takeover.state
    e_y, e_psi, _ = planner.reference.along(np.array([state.x]), np.array([state.y]),
                                            np.array([state.psi]))
    assert e_y[0] < -0.5
    x0 = np.array([e_y[0], e_psi[0], state.vx, state.vy, state.wz, 0.0])
    u = planner._shifted(takeover.t)
    xs, a, b, _ = planner._linearised(x0, u, np.zeros(planner.n))
    assert planner._solve(xs, u, a, b) is not None
    z = np.array(planner.solver.result.x)
    lay = planner.layout
    e_y_plan = xs[1:, 0] + z[lay.x0:lay.u0].reshape(planner.n, 6)[:, 0]
    assert z[lay.p] >= np.abs(e_y_plan).max() - 1e-6
    assert z[lay.p] <= np.abs(e_y_plan).max() + 1e-3 or z[lay.p] <= planner.peak + 1e-3


def test_mpc_does_no_worse_than_its_base_the_feedback_law(tmp_path):
    """Each update holds the plan only where its prediction, with the feedback law after it,
    does better than the law from now (a rollout policy on the law): on the side impact its
    peak is at most the feedback's, and some periods are the law's, some the plan's. Without
    the law as its base (``guide = "none"``) none are handed over."""
    data = _side()
    data["control"] = {"kind": "feedback"}
    feedback = _run(data, tmp_path / "feedback").metrics
    mpc = _run(_side(), tmp_path / "mpc").metrics
    assert mpc["peak_lateral_deviation_m"] <= feedback["peak_lateral_deviation_m"] + 1e-3
    assert 0 < mpc["mpc_handed"] < mpc["mpc_updates"]
    alone = _run(_side(mpc={"guide": "none"}), tmp_path / "alone").metrics
    assert alone["mpc_handed"] == 0
    assert alone["peak_lateral_deviation_m"] != mpc["peak_lateral_deviation_m"]


def test_a_period_handed_over_is_the_feedback_laws_own_bit_for_bit(tmp_path):
    """Below ``base_below_mps`` the feedback law drives, unplanned: above every speed the
    run is the feedback's run, bit for bit (the law at its own rate, from its own record)."""
    data = _side()
    data["control"] = {"kind": "feedback"}
    feedback = _run(data, tmp_path / "feedback")
    handed = _run(_side(mpc={"base_below_mps": 1000.0}), tmp_path / "handed")
    m = handed.metrics
    assert m["mpc_handed"] + m["mpc_terminal"] == m["mpc_updates"] == 30
    for name, column in feedback.trajectory.items():
        assert np.array_equal(column, handed.trajectory[name]), name


def test_inside_the_terminal_band_the_law_drives_unplanned(tmp_path):
    """Back within the band around the path (``terminal_lateral_m``, dual-mode MPC) the
    feedback law drives and nothing is planned: on the side impact some updates are such,
    none without the band, and the peak, reached before the car is back, is the same."""
    band = _run(_side(8.0), tmp_path / "band").metrics
    everywhere = _run(_side(8.0, mpc={"terminal_lateral_m": 0.0}),
                      tmp_path / "everywhere").metrics
    assert band["mpc_terminal"] > 0 and everywhere["mpc_terminal"] == 0
    assert band["mpc_updates"] == everywhere["mpc_updates"]
    assert band["peak_lateral_deviation_m"] == everywhere["peak_lateral_deviation_m"]
    assert band["status"] == everywhere["status"]


def test_vehicles_of_other_frictions_share_the_planners_functions(tmp_path):
    """The rollout and its linearisation take the vehicle's parameters as an input: building
    them takes seconds, so an experiment that varies the friction builds them once, and the
    friction still counts."""
    from postcrash.control import mpc

    dry = _side(1.0)
    dry["vehicle"]["friction"] = 0.95
    first = _run(dry, tmp_path / "dry").metrics
    built = mpc._nominal.cache_info().misses
    wet = _side(1.0)
    wet["vehicle"]["friction"] = 0.8
    second = _run(wet, tmp_path / "wet").metrics
    assert mpc._nominal.cache_info().misses == built
    assert second["peak_lateral_deviation_m"] != first["peak_lateral_deviation_m"]


def test_a_car_sliding_across_its_path_is_planned_for(tmp_path):
    """The paper's impacts leave the car on its path and aligned with it, sliding across it:
    inside the band by e_y, e_ψ and wz, but not by e_y'. So the band leaves the paper's Case 1
    to the planner and its peak is the one without the band; a band blind to e_y' hands it
    to the law and peaks higher."""
    from postcrash.paper import paper_scenario

    data = paper_scenario(1, "generalized", True).model_dump(mode="json", exclude_unset=True)

    def peak(**mpc):
        data["control"] = {"kind": "mpc", "mpc": mpc}
        return _run(data, tmp_path / str(len(mpc))).metrics["peak_lateral_deviation_m"]

    planned, everywhere = peak(), peak(terminal_lateral_m=0.0)
    blind = peak(terminal_lateral_m=0.5, terminal_lateral_speed_mps=1000.0)
    assert planned == everywhere
    assert blind > planned + 0.05


def test_a_diverged_rollout_costs_infinitely_much():
    """A rollout that diverged (a secondary impact in SUMO can throw the prediction far off)
    ranks last: its cost and its score are infinite, not NaN, which compares false with
    everything and would keep a diverged plan as the start."""
    from postcrash.control.mpc import Planner

    xs = np.zeros((4, 6))
    xs[2, 2] = np.nan
    assert Planner._cost(None, xs, np.zeros((3, 6))) == np.inf
    xs[2, 2] = np.inf
    assert Planner._score(None, xs) == np.inf
