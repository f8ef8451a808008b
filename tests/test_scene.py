"""Every contact is an impact (DESIGN §3.9): found when it happens, resolved by impulse and
momentum, a struck host vehicle taken over."""

import math

import pytest

from postcrash.control import ControlSpec
from postcrash.geometry import corners, penetration
from postcrash.path import ReferencePath
from postcrash.scene import Driven, HostBody, Scene, check, momentum
from postcrash.takeover import EgoState, Takeover
from postcrash.vehicle import PRESETS

H = 1e-3  # s, sub-step
STEP = 0.1  # s, host step
L_CAR, W_CAR = 4.5, 1.8


def driven(vid, x, y, psi, speed, tyres="fiala"):
    """A car postcrash drives straight on at ``speed`` (no control, F_i holding it)."""
    vehicle = PRESETS["paper"].with_overrides(friction=1.0)
    t = Takeover(vehicle=vehicle, model="generalized", control=ControlSpec(kind="none"),
                 start=EgoState(speed, 0.0, 0.0, x, y, psi), substep=H, log_interval=0.01,
                 duration=5.0, reference=ReferencePath.straight(), tyres=tyres)
    return Driven(vid, t, L_CAR, W_CAR)


def host_taker(made):
    def take_over(body, t, state):
        d = Driven(body.vid, Takeover(
            vehicle=PRESETS["paper"].with_overrides(friction=1.0, m=body.mass, iz=body.iz),
            model="generalized", control=ControlSpec(kind="none"), start=state, substep=H,
            log_interval=0.01, duration=5.0, reference=ReferencePath.straight(),
            tyres="fiala"), body.length, body.width)
        made.append((body.vid, t, state))
        return d
    return take_over


def run(scene, steps, hosts=lambda t: [], take_over=None):
    t = 0.0
    for i in range(steps):
        scene.step(t, round(STEP / H), hosts(t), take_over or host_taker([]))
        t = round((i + 1) * STEP, 9)


def test_penetration_finds_the_corner_and_the_face_of_least_penetration():
    a = corners(0.0, 0.0, 0.0, 4.0, 2.0)
    b = corners(2.9, 0.0, math.radians(45.0), 2.0, 2.0)  # a corner 0.486 m into a's front
    depth, point, normal = penetration(a, b)
    assert depth == pytest.approx(2.0 - (2.9 - math.sqrt(2.0)), abs=1e-12)
    assert normal == pytest.approx((-1.0, 0.0))  # the impulse on a pushes it back
    assert point[0] == pytest.approx(2.0 - 0.5 * depth) and point[1] == pytest.approx(0.0)
    assert penetration(a, corners(5.0, 0.0, 0.0, 4.0, 2.0)) is None


def test_a_crossing_course_is_found_in_contact_within_10_ms_of_its_analytic_moment():
    # A eastwards at 20 m/s; B northwards at 10 m/s, its front reaching A's right face
    # (y = -0.9) at t = 1 s, where A's body spans x in [17.75, 22.25] and B's [19.1, 20.9].
    scene = Scene(substep=H)
    scene.add(driven("a", 0.0, 0.0, 0.0, 20.0))
    scene.add(driven("b", 20.0, -13.15, 0.5 * math.pi, 10.0))
    run(scene, 15)
    assert len(scene.records) >= 1
    first = scene.records[0]
    assert 1.0 <= first["time_s"] <= 1.0 + 0.010
    assert {first["vehicle_a"], first["vehicle_b"]} == {"a", "b"}
    assert first["depth_m"] <= 10.0 * H + 1e-9  # found within a sub-step of the moment
    assert max(scene.max_depth_m) <= 0.15


def test_every_impact_conserves_momentum_gains_no_energy_and_is_solve_on_its_states():
    scene = Scene(restitution=0.2, friction=0.6, substep=H)
    scene.add(driven("a", 0.0, 0.0, 0.0, 25.0))
    scene.add(driven("b", 20.0, -13.15, math.radians(70.0), 12.0))
    scene.add(driven("c", 40.0, 1.0, math.pi, 8.0))
    run(scene, 40)
    assert len(scene.records) >= 2
    for r in scene.records:
        ma, mb = r["a_mass_kg"], r["b_mass_kg"]
        (px0, py0, l0), (px1, py1, l1) = momentum(r), momentum(r, after=True)
        for before, after in ((px0, px1), (py0, py1)):
            assert after == pytest.approx(before, rel=1e-9, abs=1e-9 * (ma + mb))
        assert l1 == pytest.approx(l0, rel=1e-9, abs=1e-6)
        assert r["energy_loss_j"] >= -1e-9 * (ma + mb)
        assert check(r) <= 1e-9
        assert 0.0 <= r["a_mais3_risk"] <= 1.0 and r["a_delta_v_mps"] > 0.0


def test_a_struck_host_vehicle_is_taken_over_at_its_contact():
    # A host car standing in the lane ahead of a driven car at 15 m/s: contact at
    # (10 - 4.5) / 15 s, then the host's car is postcrash's.
    scene = Scene(substep=H)
    scene.add(driven("ego", 0.0, 0.0, 0.0, 15.0))
    standing = HostBody("car", 10.0, 0.0, 0.0, 0.0, 0.0, 0.0, L_CAR, W_CAR, 1500.0, 2900.0)
    made = []
    run(scene, 10, hosts=lambda t: [] if "car" in scene.driven else [standing],
        take_over=host_taker(made))
    assert [m[0] for m in made] == ["car"]
    assert made[0][1] == pytest.approx(5.5 / 15.0, abs=0.010)
    assert made[0][2].vx > 5.0  # pushed forwards
    assert scene.driven["car"].takeover.state.x > 10.0
    assert scene.driven["ego"].takeover.state.vx < 15.0
    assert max(scene.max_depth_m) <= 0.15


def test_no_contact_possible_goes_in_whole_steps_bit_for_bit():
    alone, split = driven("a", 0.0, 0.0, 0.0, 20.0), driven("a", 0.0, 0.0, 0.0, 20.0)
    scene = Scene(substep=H)
    scene.add(alone)
    run(scene, 5)
    for _ in range(50):
        split.takeover.advance_steps(10)
    assert (alone.takeover.save()[0] == split.takeover.save()[0]).all()


def test_the_model_backend_records_its_one_impact_as_every_host_does(tmp_path):
    import json

    import pyarrow.parquet as pq

    from .conftest import SCENARIOS, run_cli

    r = run_cli("run", SCENARIOS / "side_impact.toml", "-o", tmp_path / "out", "--set",
                "duration=1.0")
    assert r.returncode == 0, r.stderr
    (row,) = pq.read_table(tmp_path / "out" / "collisions.parquet").to_pylist()
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert row["impact"] == "primary" and (row["vehicle_a"], row["vehicle_b"]) == ("ego",
                                                                                  "striker")
    assert row["a_delta_v_mps"] == pytest.approx(m["impact"]["delta_v_mps"], rel=1e-12)
    assert row["a_pdof_deg"] == pytest.approx(m["impact"]["pdof_deg"], rel=1e-12)
    assert check(row) <= 1e-9
