"""The impulse-momentum impact (DESIGN §3.7): conservation, dissipation, the contact's rules,
and a case worked out by hand."""

import json
import math

import numpy as np
import pyarrow.parquet as pq
import pytest

from postcrash.impact import FACES, Body, NoApproach, contact, solve, striker_body
from postcrash.vehicle import PRESETS

from .conftest import SCENARIOS, run_cli


def _perp(r):
    return np.array([-r[1], r[0]])


def _momenta(bodies):
    """Linear momentum, and angular momentum about A's CG (the origin)."""
    linear = sum(b.mass * b.velocity for b in bodies)
    angular = sum(b.mass * (b.x * b.vy - b.y * b.vx) + b.iz * b.wz for b in bodies)
    return linear, angular


def _point_velocity(body, p):
    return body.velocity + body.wz * _perp(p - np.array([body.x, body.y]))


def random_impacts(count, seed=0):
    """Random impacts that approach: cars to light trucks, any face, offset, heading, speeds,
    yaw rates, restitution and contact friction."""
    rng = np.random.default_rng(seed)
    found = []
    while len(found) < count:
        ma, mb = rng.uniform(800, 3000), rng.uniform(800, 8000)
        la, wa = rng.uniform(3.5, 6.0), rng.uniform(1.5, 2.2)
        lb, wb = rng.uniform(3.5, 12.0), rng.uniform(1.5, 2.6)
        a = Body(ma, ma * (la**2 + wa**2) / 12 * rng.uniform(0.7, 1.3), 0.0, 0.0,
                 rng.uniform(0, 40), rng.uniform(-3, 3), rng.uniform(-1, 1))
        face = FACES[rng.integers(4)]
        half = 0.5 * (la if face in ("left", "right") else wa)
        where = contact(face, rng.uniform(-half, half), la, wa)
        b = striker_body(where, mb, mb * (lb**2 + wb**2) / 12, lb, rng.uniform(0, 40),
                         rng.uniform(-180, 180), rng.uniform(-1, 1))
        e, mu = rng.uniform(0, 1), rng.uniform(0, 1.2)
        try:
            found.append((a, b, where, e, mu, solve(a, b, where, e, mu)))
        except NoApproach:
            continue
    return found


@pytest.fixture(scope="module")
def impacts():
    return random_impacts(10_000)


def test_momentum_is_conserved(impacts):
    for a, b, _, _, _, r in impacts:
        (l0, h0), (l1, h1) = _momenta([a, b]), _momenta([r.ego, r.striker])
        scale = np.hypot(*l0) + a.mass * 1.0  # N·s; 1 m/s of A's momentum keeps it relative
        assert np.hypot(*(l1 - l0)) <= 1e-9 * scale
        assert abs(h1 - h0) <= 1e-9 * (abs(h0) + scale * 10.0)


def test_kinetic_energy_is_never_gained(impacts):
    for a, b, _, _, _, r in impacts:
        before = a.energy() + b.energy()
        after = r.ego.energy() + r.striker.energy()
        assert after <= before * (1.0 + 1e-12), (after - before) / before
        assert r.energy_loss_j == pytest.approx(before - after, rel=1e-9, abs=1e-6)


def test_restitution_and_the_sticking_and_sliding_rule_hold_at_the_contact(impacts):
    kinds = {"sticking": 0, "sliding": 0, "bounded": 0}
    for a, b, where, e, mu, r in impacts:
        n, p = where.normal, where.point
        t = np.array([-n[1], n[0]])
        u = _point_velocity(a, p) - _point_velocity(b, p)
        u_after = _point_velocity(r.ego, p) - _point_velocity(r.striker, p)
        scale = np.hypot(*u)
        # Newton's restitution along the normal, always; the normal impulse pushes apart.
        assert u_after @ n == pytest.approx(-e * (u @ n), abs=1e-9 * scale)
        jn, jt = r.impulse @ n, r.impulse @ t
        assert jn > 0.0
        assert r.approach_mps == pytest.approx(-(u @ n))
        if r.sliding:  # the friction's full share, against the slip
            kinds["sliding"] += 1
            assert abs(jt) == pytest.approx(mu * jn, rel=1e-9)
            assert jt * (u @ t) <= 0.0
        elif r.energy_bounded:  # less than the friction's share, and no energy made
            kinds["bounded"] += 1
            assert abs(jt) <= mu * jn * (1 + 1e-9)
            assert abs(r.energy_loss_j) <= 1e-9 * (a.energy() + b.energy())
        else:  # stuck: no tangential slip after, within the friction cone
            kinds["sticking"] += 1
            assert u_after @ t == pytest.approx(0.0, abs=1e-9 * scale)
            assert abs(jt) <= mu * jn * (1 + 1e-9)
    # All three happen among random impacts.
    assert kinds["sticking"] > 1000 and kinds["sliding"] > 1000 and kinds["bounded"] > 0, kinds


def test_a_car_struck_on_its_left_side_at_the_cg_by_hand():
    # A: 1500 kg at 30 m/s, 4.5 m x 1.8 m, Iz = m(L² + W²)/12 = 1500·23.49/12 = 2936.25 kg·m².
    # B: the same car at 15 m/s moving at 90° to A, to A's right (heading -90°), its front
    # bumper at A's left side at the CG: P = (0, 0.9), n = (0, -1), t = (1, 0).
    # B's CG = P - 2.25·(0, -1) = (0, 3.15); rA = (0, 0.9), rB = (0, -2.25);
    # rA⊥ = (-0.9, 0), rB⊥ = (2.25, 0).
    # u = vA - vB = (30, 0) - (0, -15) = (30, 15): u·n = -15 (it approaches), u·t = 30.
    # K = (2/1500)·I + diag(0.81/2936.25 + 5.0625/2936.25, 0) = diag(1/750 + 1/500, 1/750)
    #   = diag(1/300, 1/750).
    # e = 0, sticking: Δu = -(1 + 0)(-15)·n - 30·t = (-30, -15);
    # J = K⁻¹·Δu = (-30·300, -15·750) = (-9000, -11250) N·s (|Jt|/|Jn| = 0.8 ≤ μc = 1).
    # vA' = (30, 0) + J/1500 = (24, -7.5) m/s;
    # ωA' = (rA × J)/IA = (0·(-11250) - 0.9·(-9000))/2936.25 = 8100/2936.25 = 2.758621 rad/s;
    # delta-V = |J|/1500 = sqrt(9000² + 11250²)/1500 = 9.604686 m/s;
    # PDOF: -J = (9000, 11250) points at where the force comes from, atan2(11250, 9000) =
    # 51.34° CCW from A's forward axis, i.e. 360 - 51.34 = 308.66° clockwise: from the left
    # and ahead (the striker's bumper, stuck to A's side, drags it back).
    iz = 1500 * (4.5**2 + 1.8**2) / 12
    assert iz == pytest.approx(2936.25)
    where = contact("left", 0.0, 4.5, 1.8)
    a = Body(1500.0, iz, 0.0, 0.0, 30.0, 0.0, 0.0)
    b = striker_body(where, 1500.0, iz, 4.5, 15.0, -90.0, 0.0)
    assert (b.x, b.y, b.vx, b.vy) == pytest.approx((0.0, 3.15, 0.0, -15.0))
    r = solve(a, b, where, restitution=0.0, contact_friction=1.0)
    assert not r.sliding and not r.energy_bounded
    assert r.impulse == pytest.approx([-9000.0, -11250.0])
    assert (r.ego.vx, r.ego.vy) == pytest.approx((24.0, -7.5))
    assert r.ego.wz == pytest.approx(8100.0 / 2936.25) and r.ego.wz == pytest.approx(2.758621)
    assert r.delta_v_mps == pytest.approx(math.hypot(9000.0, 11250.0) / 1500.0)
    assert r.delta_v_mps == pytest.approx(9.604686)
    assert r.pdof_deg == pytest.approx(360.0 - math.degrees(math.atan2(11250.0, 9000.0)))
    assert r.pdof_deg == pytest.approx(308.659808)
    # B: vB' = (0, -15) - J/1500 = (6, -7.5); ωB' = -(rB × J)/IB = -(0 - (-2.25)(-9000))/IB.
    assert (r.striker.vx, r.striker.vy) == pytest.approx((6.0, -7.5))
    assert r.striker.wz == pytest.approx(2.25 * 9000.0 / 2936.25)


@pytest.mark.parametrize(("face", "heading", "pdof"), [
    ("left", -90.0, 270.0), ("right", 90.0, 90.0), ("front", 180.0, 0.0), ("rear", 0.0, 180.0),
])
def test_pdof_names_the_face_hit_head_on(face, heading, pdof):
    # A at rest, B square on at its face's centre: the impulse is along the normal only.
    where = contact(face, 0.0, 4.5, 1.8)
    a = Body(1500.0, 2500.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    b = striker_body(where, 1500.0, 2500.0, 4.5, 15.0, heading, 0.0)
    r = solve(a, b, where, restitution=0.1, contact_friction=0.5)
    assert r.pdof_deg == pytest.approx(pdof, abs=1e-9) or (pdof == 0.0 and r.pdof_deg
                                                            == pytest.approx(360.0))


def test_a_striker_that_does_not_approach_is_refused():
    where = contact("left", 0.0, 4.5, 1.8)
    a = Body(1500.0, 2500.0, 0.0, 0.0, 30.0, 0.0, 0.0)
    away = striker_body(where, 1500.0, 2500.0, 4.5, 15.0, 90.0, 0.0)  # moving to A's left
    with pytest.raises(NoApproach, match="does not approach the ego at the contact point"):
        solve(a, away, where, 0.1, 0.5)


# --- the scenario's [collision.striker] ---------------------------------------------------------

SIDE = SCENARIOS / "side_impact.toml"


def test_a_model_run_starts_from_the_impact_and_records_it(tmp_path):
    r = run_cli("run", SIDE, "-o", tmp_path / "out", "--set", "duration=2.0")
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    paper = PRESETS["paper"]
    where = contact("left", 0.0, 4.5, 1.8)
    expected = solve(Body(paper.m, paper.iz, 0.0, 0.0, 30.0, 0.0, 0.0),
                     striker_body(where, 1500.0, 1500.0 * (4.5**2 + 1.8**2) / 12, 4.5, 15.0,
                                  -90.0, 0.0), where, 0.1, 0.5)
    assert m["impact"] == pytest.approx(expected.record())
    tr = pq.read_table(tmp_path / "out" / "trajectory.parquet").to_pydict()
    assert (tr["vx"][0], tr["vy"][0], tr["wz"][0]) == (expected.ego.vx, expected.ego.vy,
                                                       expected.ego.wz)


@pytest.mark.parametrize(("sets", "needle"), [
    (["collision.vy0=5.0"], "collision.vy0 = 5.0 beside collision.striker: expected either vy0 "
                            "and wz0 (the state after the impact) or a [collision.striker]"),
    (["collision.striker.heading_deg=90.0"], "expected a striker that approaches the ego: the "
                                             "striker does not approach"),
    (["collision.striker.offset_m=2.5"], "collision.striker.offset_m = 2.5: expected a point "
                                         "on the ego's left face, within ±2.25 m"),
    (["collision.striker.vehicle=car"], "collision.striker.vehicle = 'car': expected no striker "
                                        "vehicle in the model backend"),
    (["collision.striker.restitution=1.5"], "collision.striker.restitution = 1.5: expected"),
    (["collision.striker.face=top"], "collision.striker.face = 'top': expected one of"),
])
def test_a_bad_striker_exits_2_naming_its_keys(tmp_path, sets, needle):
    args = [a for s in sets for a in ("--set", s)]
    r = run_cli("run", SIDE, "-o", tmp_path / "out", *args)
    assert r.returncode == 2, r.stderr
    assert needle in r.stderr, r.stderr
    assert not (tmp_path / "out").exists()


def test_a_striker_without_a_speed_is_refused(tmp_path):
    scenario = tmp_path / "s.toml"
    scenario.write_text('[collision.striker]\nmass = 1500.0\n')
    r = run_cli("check", scenario)
    assert r.returncode == 2
    assert "collision.striker.speed = missing: expected the striker's speed" in r.stderr


def _approach(face: str, **striker) -> dict:
    import tomllib

    data = tomllib.loads((SCENARIOS / "side_impact_either_side.toml").read_text())
    data["duration"] = 2.0
    data["collision"]["striker"].update(face=face, approach_deg=70.0, offset_m=0.5, **striker)
    return data


def test_an_approach_angle_strikes_either_side_as_each_others_mirror(tmp_path):
    """``approach_deg`` is the direction of travel toward the face struck: the same value on
    the left face and the right gives mirrored impacts and recoveries, bit for bit (a
    heading of −70° on the left, +70° on the right)."""
    from postcrash.runner import run_scenario
    from postcrash.scenario import validate

    left, right = (run_scenario(validate(_approach(face), "t", base=SCENARIOS),
                                tmp_path / face, "t", plot=False) for face in ("left", "right"))
    for name in ("vy", "wz", "lateral_error", "heading_error", "steer"):
        assert np.array_equal(left.trajectory[name], -right.trajectory[name]), name
    assert left.trajectory["wz"][0] < 0.0 < right.trajectory["wz"][0]
    assert left.metrics["peak_lateral_deviation_m"] == right.metrics["peak_lateral_deviation_m"]
    by_heading = _approach("left")
    del by_heading["collision"]["striker"]["approach_deg"]
    by_heading["collision"]["striker"]["heading_deg"] = -70.0
    same = run_scenario(validate(by_heading, "t", base=SCENARIOS), tmp_path / "h", "t",
                        plot=False)
    assert np.array_equal(same.trajectory["vy"], left.trajectory["vy"])


@pytest.mark.parametrize(("edit", "needle"), [
    (("approach_deg = 90.0", "approach_deg = 90.0\nheading_deg = -90.0"),
     "either approach_deg or heading_deg, not both"),
    (('face = "left"', 'face = "front"'), "a side face (left or right), not face = 'front'"),
])
def test_an_approach_angle_with_a_heading_or_off_a_side_is_refused(tmp_path, edit, needle):
    text = (SCENARIOS / "side_impact_either_side.toml").read_text()
    assert edit[0] in text
    scenario = tmp_path / "s.toml"
    scenario.write_text(text.replace(edit[0], edit[1]))
    result = run_cli("check", scenario)
    assert result.returncode == 2
    assert "collision.striker.approach_deg = 90.0" in result.stderr and needle in result.stderr
