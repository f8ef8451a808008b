"""Every contact in highway-env is an impact too (DESIGN §3.9): the ego of highway_case1,
left without control after the paper's Case 1 impact, runs into a car of the traffic; the car
is taken over at the contact and driven by postcrash (highway-env would freeze it)."""

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from postcrash.scene import check, momentum

from ..conftest import SCENARIOS, run_cli


@pytest.fixture(scope="module")
def case1(tmp_path_factory):
    out = tmp_path_factory.mktemp("hw") / "out"
    r = run_cli("run", SCENARIOS / "highway_case1.toml", "-o", out, "--set", "control.kind=none")
    assert r.returncode == 0, r.stderr
    return out, json.loads((out / "metrics.json").read_text())


def test_the_contact_is_an_impact_and_the_car_struck_is_taken_over(case1):
    out, m = case1
    assert m["secondary_impacts"] >= 1 and m["secondary_collisions"] >= 1
    rows = pq.read_table(out / "collisions.parquet").to_pylist()
    assert len(rows) == m["impacts"]
    first = rows[0]
    other = first["vehicle_b"] if first["vehicle_a"] == "vehicle_0" else first["vehicle_a"]
    assert "vehicle_0" in (first["vehicle_a"], first["vehicle_b"])
    assert first["closing_speed_mps"] > 1.0 and check(first) <= 1e-9
    total = first["a_mass_kg"] + first["b_mass_kg"]
    for before, after in list(zip(momentum(first), momentum(first, after=True), strict=True))[:2]:
        assert abs(after - before) <= 1e-9 * total * max(1.0, abs(before) / total)
    # The struck car is postcrash's from its contact: it moves on, it is not frozen.
    (struck,) = m["vehicles"]
    assert struck["vehicle_id"] == other and struck["impact_time_s"] == pytest.approx(
        first["time_s"])
    tr = pq.read_table(out / f"trajectory_{other}.parquet").to_pydict()
    moved = np.hypot(tr["x"][-1] - tr["x"][0], tr["y"][-1] - tr["y"][0])
    assert moved > 10.0 and tr["vx"][0] > 0.0
    assert m["max_penetration_m"] <= 0.15


def test_without_contacts_the_vehicles_pass_through_as_before(tmp_path):
    r = run_cli("run", SCENARIOS / "highway_case1.toml", "-o", tmp_path / "out", "--set",
                "control.kind=none", "--set", "contacts.enabled=false")
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert "impacts" not in m and m["secondary_collisions"] >= 1
    assert not (tmp_path / "out" / "collisions.parquet").exists()
