"""Recovery where the road bends: the curved motorway in SUMO under the feedback controller."""

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from ..conftest import SCENARIOS, run_cli

OUTPUTS = {"metrics.json", "trajectory.parquet", "scenario.json", "fcd.parquet",
           "collisions.xml", "ssm.xml", "sumo.log", "run.png"}


@pytest.mark.parametrize("case", [1, 2])
def test_feedback_follows_the_curve_without_an_impact(case, tmp_path):
    out = tmp_path / "run"
    r = run_cli("run", SCENARIOS / f"sumo_curve_case{case}.toml", "-o", out,
                "--set", "collision.vy0=0.0", "--set", "collision.wz0=0.0")
    assert r.returncode == 0, r.stderr
    tr = pq.read_table(out / "trajectory.parquet")
    assert tr["t"].to_numpy()[-1] == pytest.approx(20.0)
    assert np.abs(tr["lateral_error"].to_numpy()).max() <= 0.2
    # The road really bends where it drives: the heading turns by more than 0.1 rad.
    psi = tr["psi"].to_numpy()
    assert np.ptp(np.unwrap(psi)) > 0.1


@pytest.mark.parametrize("case", [1, 2])
def test_feedback_recovers_the_impacts_in_the_traffic(case, tmp_path):
    out = tmp_path / "run"
    r = run_cli("run", SCENARIOS / f"sumo_curve_case{case}.toml", "-o", out)
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["recovered"] and m["time_to_recovery_s"] <= 4.0
    assert m["status"] == "ok" and m["back_in_original_lane"]
    assert m["peak_lateral_deviation_m"] > 0.9  # the impact did push it out of its lane
    assert OUTPUTS <= {p.name for p in out.iterdir()}
