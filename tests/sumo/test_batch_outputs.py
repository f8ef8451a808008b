"""A batch's SUMO run writes what the study reads: its metrics and collisions as a full run's,
its FCD only from the impact on and near the vehicles postcrash drives, and its cost."""

from __future__ import annotations

import json
import math

import numpy as np
import pyarrow.parquet as pq
import pytest

from postcrash.batch.experiment import load_experiment
from postcrash.batch.runs import run_host_item
from postcrash.runner import run_scenario
from postcrash.scenario import load_scenario

from ..conftest import REPO

SCENARIO = REPO / "scenarios" / "sumo_multi_event.toml"
EXPERIMENT = REPO / "scenarios" / "experiments" / "multi_event.toml"


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The base of multi_event.toml run with SUMO's full outputs, and as a batch runs it."""
    scenario = load_scenario(SCENARIO)
    folders = {}
    for near in (False, True):
        folder = tmp_path_factory.mktemp("near" if near else "full")
        folders[near] = (run_scenario(scenario, folder, "test", plot=False,
                                      near_outputs=near), folder)
    return scenario, folders


def test_a_batch_run_measures_what_a_full_run_does(runs):
    _, folders = runs
    (full, _), (near, _) = folders[False], folders[True]
    assert json.dumps(near.metrics, sort_keys=True) == json.dumps(full.metrics, sort_keys=True)
    assert near.collisions == full.collisions
    assert len(near.collisions) > 1  # a vehicle struck at a contact, taken over


def test_its_fcd_is_the_impact_on_near_a_driven_vehicle(runs):
    scenario, folders = runs
    full = pq.read_table(folders[False][1] / "fcd.parquet").to_pandas()
    near = pq.read_table(folders[True][1] / "fcd.parquet").to_pandas()
    assert list(near.columns) == list(full.columns)
    assert near.timestep_time.min() == pytest.approx(scenario.collision.time)
    assert len(near) < 0.05 * len(full)
    # Each row is the full run's row, bit for bit.
    both = near.merge(full, on=["timestep_time", "vehicle_id"], suffixes=("", "_full"))
    assert len(both) == len(near)
    assert (both.vehicle_x == both.vehicle_x_full).all()
    # Within the radius of the ego or of a vehicle it struck, at the same step.
    driven = {"ego"} | {c["vehicle_b"] for c in folders[True][0].collisions} - {"striker"}
    poses = full[full.vehicle_id.isin(driven)]
    pairs = near.merge(poses, on="timestep_time", suffixes=("", "_driven"))
    pairs["d"] = np.hypot(pairs.vehicle_x - pairs.vehicle_x_driven,
                          pairs.vehicle_y - pairs.vehicle_y_driven)
    nearest = pairs.groupby(["timestep_time", "vehicle_id"]).d.min()
    assert len(nearest) == len(near)
    assert nearest.max() <= scenario.sumo.outputs_radius_m + 1e-6
    assert (near.vehicle_id == "ego").sum() == round(
        (scenario.sumo.end_s - scenario.collision.time) / scenario.sumo.step)


def test_a_batch_row_says_where_its_wall_time_went(tmp_path):
    experiment = load_experiment(EXPERIMENT)
    item = experiment.item(experiment.plan()[0])
    row = run_host_item(item, str(EXPERIMENT), str(experiment.base_path.parent), keep=None)
    assert row["status"] != "error", row["error"]
    costs = [row[k] for k in ("sumo_s", "kernel_s", "contacts_s", "adapter_s")]
    assert all(math.isfinite(c) and c >= 0.0 for c in costs)
    assert row["sumo_s"] > 0.0 and row["kernel_s"] > 0.0
    assert sum(costs) <= row["wall_s"]
