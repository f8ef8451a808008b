"""The mpc's impact search (``[control.mpc]`` ``search_s``, control/search.py): on a side impact
the law alone leaves 8.5 m off its path (impact 137 of side_impacts.toml, spun 180° and nearly
stopped facing backwards), a manoeuvre then the law keeps it within the lane; a search that
chooses nothing leaves the run as it was without one, bit for bit; a manoeuvre drives only
where it also beats the first plan (``search_against``); after it the planner drives
(``after_search``), or the law."""

import dataclasses
import itertools
from pathlib import Path

import numpy as np
import pytest

from postcrash.batch.experiment import load_experiment
from postcrash.runner import run_scenario
from postcrash.scenario import validate

REPO = Path(__file__).resolve().parents[1]
ENVELOPE = REPO / "scenarios" / "experiments" / "side_impacts.toml"
SAMPLE = 137


def _impact(kind: str, duration: float = 12.0, sample: int = SAMPLE, **mpc):
    experiment = load_experiment(ENVELOPE)
    run = next(r for r in experiment.plan()
               if r.point.get("control.kind") == kind and r.sample == sample)
    _, _, data, _ = experiment.item(run)
    data["duration"] = duration
    if mpc:
        data["control"]["mpc"] = mpc
    scenario = validate(data, str(ENVELOPE), base=experiment.base_path.parent)
    return run_scenario(scenario, None, str(ENVELOPE), plot=False)


@pytest.fixture(scope="module")
def feedback():
    return _impact("feedback").metrics


def test_the_search_drives_a_manoeuvre_that_beats_the_law_by_its_margin(feedback):
    searched = _impact("mpc", after_search="law").metrics
    assert feedback["peak_lateral_deviation_m"] > 8.0
    assert searched["mpc_search_hold_s"] > 0.0 and searched["mpc_search_ms"] > 0.0
    # The manoeuvre then the law, as predicted: at least the margin (0.3 m) below the law's.
    assert searched["peak_lateral_deviation_m"] < 3.2
    assert searched["peak_lateral_deviation_m"] <= feedback["peak_lateral_deviation_m"] - 0.3
    # Every update drove the manoeuvre or the law after it: none planned, none handed over.
    assert searched["mpc_updates"] == 12 * 10
    assert searched["mpc_handed"] == searched["mpc_terminal"] == 0
    assert searched["mpc_solve_ms_p50"] == 0.0
    # By default the planner takes over at the manoeuvre's end: the same manoeuvre, then
    # updates that plan (timed), hand over or sit in the terminal band.
    planned = _impact("mpc").metrics
    assert planned["mpc_search_hold_s"] == searched["mpc_search_hold_s"]
    assert planned["mpc_solve_ms_p50"] > 0.0
    assert planned["mpc_handed"] + planned["mpc_terminal"] > 0
    assert planned["peak_lateral_deviation_m"] < 3.2
    without = _impact("mpc", search_s=0.0).metrics
    assert without["mpc_search_ms"] == 0.0 and without["mpc_search_hold_s"] == 0.0
    assert without["peak_lateral_deviation_m"] > 8.0


def test_the_manoeuvre_must_also_beat_the_first_plan():
    """Impact 85: a manoeuvre (hold 0.3 s) beats the law's predicted peak by more than the
    margin, but the first update's plan, then the law, is predicted lower still: by default
    (``search_against = "plan"``) the planner drives from the first update, and the run peaks
    lower than the manoeuvre's (0.19 against 0.35 m, the oracle's 0.18 m)."""
    against_law = _impact("mpc", duration=6.0, sample=85, search_against="law").metrics
    against_plan = _impact("mpc", duration=6.0, sample=85).metrics
    assert against_law["mpc_search_hold_s"] > 0.0
    assert against_plan["mpc_search_hold_s"] == 0.0 and against_plan["mpc_search_ms"] > 0.0
    assert (against_plan["peak_lateral_deviation_m"]
            < against_law["peak_lateral_deviation_m"] - 0.1)


def test_a_search_that_chooses_nothing_changes_nothing():
    none = _impact("mpc", duration=3.0, search_margin_m=100.0)
    off = _impact("mpc", duration=3.0, search_s=0.0)
    assert none.metrics["mpc_search_ms"] > 0.0 and none.metrics["mpc_search_hold_s"] == 0.0
    for name, column in off.trajectory.items():
        assert np.array_equal(column, none.trajectory[name]), name


def test_search_holds_must_be_positive():
    data = {"control": {"kind": "mpc", "mpc": {"search_holds_s": [0.2, -0.1]}}}
    with pytest.raises(Exception, match="search_holds_s"):
        validate(data, "test")


def test_a_manoeuvre_holds_each_interval_and_ends_after_its_last():
    """Updated at 20 Hz with 0.1 s intervals, a manoeuvre of two intervals holds four update
    periods, setting its inputs at each interval's start, whatever its start time's float."""
    from postcrash.runner import model_takeover

    experiment = load_experiment(ENVELOPE)
    run = next(r for r in experiment.plan()
               if r.point.get("control.kind") == "mpc" and r.sample == SAMPLE)
    _, _, data, _ = experiment.item(run)
    data["control"]["rate_hz"] = 20.0
    planner = model_takeover(validate(data, str(ENVELOPE),
                                      base=experiment.base_path.parent)).planner
    rows = np.zeros((2, planner.n_u))
    rows[:, 0] = [0.1, -0.2]
    for after, t0 in itertools.product(("plan", "law"), (0.0, 0.05, 0.35, 1.15)):
        planner.spec = dataclasses.replace(planner.spec, after_search=after)
        planner.manoeuvre, planner.law_after = (t0, rows), False
        cs = np.zeros(16)
        driven = []
        for m in range(5):
            t = t0 + m * planner.period
            cs[2] = -1.0  # T_U: set at an interval's start only
            on = planner._manoeuvre_on(t)
            driven.append((planner._drive(t, 0.0, cs), cs[2] == t) if on else None)
        assert driven == [(False, True), (False, False), (False, True), (False, False),
                          None], t0
        assert planner.manoeuvre is None and planner.law_after == (after == "law")
