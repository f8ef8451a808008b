"""Wheel brakes (DESIGN §3.10): each wheel's brake on the single-track model, its yaw moment,
each wheel's own friction circle; ESC in the feedback and brake kinds; off, the runs are those
without it."""

import math

import numpy as np
import pytest

from postcrash import models
from postcrash.errors import InputError
from postcrash.runner import model_takeover
from postcrash.scenario import validate
from postcrash.vehicle import FRICTION, LF, LR, PRESETS, TRACK, G, M

NO_BRAKES = (0.0, 0.0, 0.0, 0.0)
P = PRESETS["paper"].as_tuple()
MODELS = [models.model_id(body, tyres) for body in models.MODEL_IDS for tyres in models.TYRE_IDS]


def states(n=50, seed=3):
    """Moving cars: forwards at 5-40 m/s, sliding and turning, steered and pushed."""
    rng = np.random.default_rng(seed)
    return zip(rng.uniform(5, 40, n), rng.uniform(-3, 3, n), rng.uniform(-1, 1, n),
               rng.uniform(-0.3, 0.3, n), rng.uniform(-2000, 2000, n), strict=True)


@pytest.mark.parametrize("model", MODELS)
def test_without_brakes_the_braked_model_is_the_model(model):
    for vx, vy, wz, d, f in states():
        plain = models.dynamic(model, vx, vy, wz, d, f, P)
        braked = models.braked(model, vx, vy, wz, d, f, NO_BRAKES, P)
        assert braked == pytest.approx(plain, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("model", MODELS)
def test_the_split_yaws_the_car_toward_the_braked_side_by_its_moment(model):
    brake = 1500.0
    for vx, vy, wz, d, _ in states(20):
        sd, cd = models.sin_cos(d)
        body, tyres = model % 2, model // 2
        left = models.braked_axle_forces(tyres, body == 1, vx, vy, wz, d, sd, cd, 0.0,
                                         (brake, 0.0, brake, 0.0), P)
        right = models.braked_axle_forces(tyres, body == 1, vx, vy, wz, d, sd, cd, 0.0,
                                          (0.0, brake, 0.0, brake), P)
        # Rolling forward well above the brakes' fade, within the friction: the moment is
        # (track/2)·((B_fl − B_fr)·cos δ + (B_rl − B_rr)).
        half = 0.5 * P[TRACK]
        assert left[4] == pytest.approx(half * brake * (cd + 1.0), rel=1e-12)
        assert right[4] == pytest.approx(-half * brake * (cd + 1.0), rel=1e-12)
        free = models.braked_axle_forces(tyres, body == 1, vx, vy, wz, d, sd, cd, 0.0,
                                         NO_BRAKES, P)
        # The axles' longitudinal forces: their rolling resistance and the brakes.
        assert left[0] - free[0] == pytest.approx(-brake, rel=1e-9)
        assert left[2] - free[2] == pytest.approx(-brake, rel=1e-9)
        yaw_left = models.braked(model, vx, vy, wz, d, 0.0, (brake, 0.0, brake, 0.0), P)[2]
        yaw_right = models.braked(model, vx, vy, wz, d, 0.0, (0.0, brake, 0.0, brake), P)[2]
        assert yaw_left > yaw_right


def test_each_wheel_keeps_its_own_friction_circle():
    """A front wheel braked to its whole circle leaves its axle the other wheel's half of the
    lateral force; a brake beyond the circle gives no more than the circle."""
    fiala = models.TYRE_IDS["fiala"]
    fz = P[M] * P[G] * P[LR] / (P[LF] + P[LR])
    wheel = 0.5 * P[FRICTION] * fz
    sliding = (30.0, 10.0, 0.0, 0.0, 0.0, 1.0)  # vx, vy, wz, d, sin d, cos d: the axle slides
    # The 3DOF body: no rolling resistance in the wheels' forces.
    free = models.braked_axle_forces(fiala, True, *sliding, 0.0, NO_BRAKES, P)
    full = models.braked_axle_forces(fiala, True, *sliding, 0.0, (wheel, 0.0, 0.0, 0.0), P)
    over = models.braked_axle_forces(fiala, True, *sliding, 0.0, (5 * wheel, 0.0, 0.0, 0.0), P)
    assert abs(free[1]) == pytest.approx(2 * wheel, rel=1e-12)
    assert abs(full[1]) == pytest.approx(wheel, rel=1e-12) and full[0] == pytest.approx(-wheel)
    assert over[:2] == full[:2]


def test_a_brake_never_pushes_a_wheel_that_has_stopped():
    for tyres in (models.TYRE_IDS["fiala"], models.TYRE_IDS["pacejka"]):
        at_rest = models.braked_axle_forces(tyres, False, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0,
                                            (3000.0,) * 4, P)
        assert at_rest[0] == 0.0 and at_rest[2] == 0.0 and at_rest[4] == 0.0


def side_impact(kind, wheel_brakes, **collision):
    return validate({"model": {"tyres": "fiala"}, "duration": 6.0,
                     "vehicle": {"length": 4.5, "width": 1.8},
                     "collision": {"vx0": 30.0, "striker": {
                         "mass": 1500.0, "speed": 12.0, "heading_deg": -90.0, "face": "left",
                         "offset_m": -1.0}, **collision},
                     "control": {"kind": kind, "wheel_brakes": wheel_brakes}}, "t")


def test_esc_stops_the_spin_sooner():
    """A side impact behind the CG spins the car: the multi-collision brake's ESC takes the yaw
    rate down faster than the tyres alone."""
    tr = {}
    for wb in (False, True):
        takeover = model_takeover(side_impact("brake", wb))
        takeover.advance(1.0)
        tr[wb] = takeover.trajectory()
    t = np.asarray(tr[True]["t"])
    at = np.searchsorted(t, 0.5)
    wz = {wb: abs(np.asarray(tr[wb]["wz"])[at]) for wb in tr}
    assert abs(np.asarray(tr[True]["wz"])[0]) > 1.0  # it is a spin
    assert wz[True] < wz[False]


def test_feedback_brakes_a_spinning_cars_slide_near_its_friction_bound():
    """The same spin (4 rad/s, beyond what the brakes stop within 17° of the path's heading)
    under feedback: with wheel brakes it keeps its rotation and every wheel's force turned
    against the slide, which stops within 1.3 times vy0²/2μg (1.01 m against 0.84 m); without
    them, 5.7 m."""
    peak = {}
    for wb in (False, True):
        takeover = model_takeover(side_impact("feedback", wb))
        takeover.advance(6.0)
        m = takeover.metrics()
        peak[wb], bound = m["peak_lateral_deviation_m"], m["lateral_slide_bound_m"]
        assert m["peak_yaw_rate_rad_s"] > 4.0
    assert bound <= peak[True] < 1.3 * bound
    assert peak[False] > 4.0 * peak[True]


def test_the_default_is_on_for_the_kinds_that_brake_wheels_and_bad_input_says_so():
    from postcrash.control import ControlSpec

    assert ControlSpec(kind="feedback").brakes_wheels()
    assert ControlSpec(kind="brake").brakes_wheels()
    assert not ControlSpec(kind="heuristic").brakes_wheels()
    assert not ControlSpec(kind="feedback", wheel_brakes=False).brakes_wheels()
    with pytest.raises(InputError, match="control.wheel_brakes") as e:
        validate({"control": {"kind": "heuristic", "preset": "paper-case1-generalized",
                              "wheel_brakes": True}}, "t.toml")
    assert "feedback" in str(e.value)


def test_the_presets_bring_their_track():
    assert PRESETS["paper"].track_m == 1.5
    bmw = PRESETS["commonroad_bmw_320i"].track_m
    assert 1.3 < bmw < 1.5 and not math.isclose(bmw, 1.5)


def test_esc_aims_a_sliding_body_back_at_the_paths_heading():
    """esc.hold: the path's yaw rate less 3/s per radian of heading error, within 3·μg/v and
    no faster than the yaw deceleration stops at the path's heading; a spin coming round
    toward it from beyond 90° slowed so that it stops there; none (nan) for a car turned more
    than 90° from its path and turning away."""
    from postcrash.control import esc

    mu_g, fast = 9.8, 1e6  # a yaw deceleration that never binds
    assert esc.hold(0.1, 0.1, 0.2, 25.0, mu_g, fast) == pytest.approx(0.1 - esc.HOLD_GAIN * 0.2)
    assert esc.hold(0.0, 0.0, -0.2, 25.0, mu_g, fast) == pytest.approx(esc.HOLD_GAIN * 0.2)
    bound = esc.HOLD_BOUND * mu_g / 30.0
    assert esc.hold(0.0, 0.0, 1.2, 30.0, mu_g, fast) == pytest.approx(-bound)
    # at 1 rad/s², from 0.5 rad: sqrt(2·1·0.5) = 1 rad/s, below 3/s·0.5 and the bound at 5 m/s
    assert esc.hold(0.0, 0.0, 0.5, 5.0, mu_g, 1.0) == pytest.approx(-1.0)
    # coming round at 5 rad/s from 2 rad: slowed to sqrt(2·2·2); turning away: none
    assert esc.hold(0.0, -5.0, 2.0, 20.0, mu_g, 2.0) == pytest.approx(-math.sqrt(8.0))
    assert esc.hold(0.0, -1.0, 2.0, 20.0, mu_g, 2.0) == pytest.approx(-1.0)
    assert math.isnan(esc.hold(0.0, 1.0, 2.0, 25.0, mu_g, fast))
    assert math.isnan(esc.hold(0.0, 0.0, 0.6 * math.pi, 25.0, mu_g, fast))


def test_braking_turns_a_sliding_cars_whole_friction_against_its_slide():
    """esc.against on the model's own wheel forces: a car at 30° to its path, moving along it
    at 20 m/s and sliding off it to the right at 5 m/s, has its four wheels' forces turned
    along the path's normal, back toward it: the whole μ·m·g (the generalized body's rolling
    resistance aside), where its tyres' lateral forces alone give cos 30° of it, at 30° off."""
    from postcrash.control import esc
    from postcrash.control import layout as L

    p = PRESETS["paper"].as_tuple()
    heading = math.radians(30.0)
    n_x, n_y = math.sin(heading), math.cos(heading)  # the path's left normal, body frame
    vx = 20.0 * math.cos(heading) - 5.0 * math.sin(heading)
    vy = -20.0 * math.sin(heading) - 5.0 * math.cos(heading)
    cs = np.zeros(L.N_CSTATE)
    f = esc.against(cs, n_x, n_y, 0.0, vx, vy, 0.0, 0.0, p, False)
    brakes = np.array(cs[L.B_FL:L.B_RR + 1])
    weight = p[M] * p[G]
    for b, force in ((brakes, f), (np.zeros(4), 0.0)):
        fxf, fyf, fxr, fyr, mz, _, _ = models.braked_axle_forces(
            models.FIALA, False, vx, vy, 0.0, 0.0, 0.0, 1.0, force, b, p)
        fx, fy = fxf + fxr, fyf + fyr
        along = (fx * n_x + fy * n_y) / (p[FRICTION] * weight)
        off = (fy * n_x - fx * n_y) / (p[FRICTION] * weight)
        if force == f:
            assert along > 0.98 and abs(off) < 0.03 and abs(mz) < 1.0, (along, off, mz)
        else:
            assert along == pytest.approx(math.cos(heading), abs=0.02)


def test_a_side_impact_the_heading_hold_keeps_within_a_lane():
    """One of side_impacts.toml's 2000 (index 329, at the CG, a 1834 kg striker at 7 m/s and
    69°, the ego at 31 m/s): the spin's heading, left to turn toward the car's course, slid it
    10.8 m off its path before the heading hold; turned back to the path's heading, 1.0 m."""
    scenario = validate({
        "name": "side-impact-329", "backend": "model", "duration": 20.0, "substep": 0.001,
        "log_interval": 0.01, "vehicle": {"preset": "paper", "length": 4.5, "width": 1.8},
        "model": {"name": "generalized", "tyres": "fiala"},
        "collision": {"vx0": 31.188, "striker": {
            "mass": 1834.039, "speed": 7.121, "heading_deg": -69.395, "face": "left",
            "offset_m": -0.102, "restitution": 0.1, "contact_friction": 0.5}},
        "control": {"kind": "feedback", "preset": "paper-case2-generalized"}}, "t")
    takeover = model_takeover(scenario)
    takeover.advance(scenario.duration)
    m = takeover.metrics()
    assert m["peak_yaw_rate_rad_s"] > 1.0  # it is a spin
    assert m["recovered"] and m["peak_lateral_deviation_m"] < 1.75, m


def _side_impact(name, vx0, speed, heading_deg, mass, offset_m, wheel_brakes=True):
    """One of side_impacts.toml's 2000 impacts on the left side, as that file runs it."""
    return validate({
        "name": name, "backend": "model", "duration": 20.0, "substep": 0.001,
        "log_interval": 0.01, "vehicle": {"preset": "paper", "length": 4.5, "width": 1.8},
        "model": {"name": "generalized", "tyres": "fiala"},
        "collision": {"vx0": vx0, "striker": {
            "mass": mass, "speed": speed, "heading_deg": heading_deg, "face": "left",
            "offset_m": offset_m, "restitution": 0.1, "contact_friction": 0.5}},
        "control": {"kind": "feedback", "preset": "paper-case2-generalized",
                    "wheel_brakes": wheel_brakes}}, "t")


def _side_impact_56(wheel_brakes=True):
    """Index 56: a 1218 kg striker at 14.5 m/s and 67°, 1.3 m behind the CG, the ego at
    23.6 m/s: it spins the car at 5 rad/s."""
    return _side_impact("side-impact-56", 23.633972473454214, 14.461490580909835,
                        -66.91673024620218, 1218.2993496576996, -1.2980731529257001,
                        wheel_brakes)


def test_a_spin_beyond_catching_is_slowed_to_stop_at_the_paths_heading_next_time_round():
    """The spin of side impact 56 (5 rad/s) cannot be stopped before the body has turned
    past the path's heading; braked as forward-rolling wheels are braked, its moment
    (the wrong way round while the body moves backwards) did not slow it, the car came to
    rest facing backwards and its U-turn back took it 10.3 m off its path. Slowed through
    its turn on the wheels' own forces (esc.next_pass, esc.against), it stops at the path's
    heading a turn later, still moving, within 1.1 m (the optimum: 0.69 m)."""
    takeover = model_takeover(_side_impact_56())
    takeover.advance(20.0)
    m, tr = takeover.metrics(), takeover.trajectory()
    psi = np.unwrap(np.asarray(tr["psi"]))
    assert m["peak_yaw_rate_rad_s"] > 4.5  # the spin
    assert psi.max() - psi.min() > 1.5 * math.pi  # it goes round, not back
    assert m["recovered"] and m["peak_lateral_deviation_m"] < 1.2, m
    assert abs(psi[-1] - 2.0 * math.pi * round(psi[-1] / (2.0 * math.pi))) < 0.05
    # Without wheel brakes the same spin leaves the lane.
    bare = model_takeover(_side_impact_56(False))
    bare.advance(20.0)
    assert bare.metrics()["peak_lateral_deviation_m"] > 3.2


def test_next_pass_slows_only_a_spin_too_fast_to_stop_at_the_next_heading():
    from postcrash.control import esc

    p = PRESETS["paper"].as_tuple()
    # Coming round toward the path's heading, 3 rad to go: 4.24 rad/s stops there at 3 rad/s².
    assert esc.next_pass(5.0, -3.0, 3.0, p) < 0.0  # slowed, clockwise moment
    assert esc.next_pass(-5.0, 3.0, 3.0, p) > 0.0
    assert esc.next_pass(4.0, -3.0, 3.0, p) == 0.0
    # Turning away from it, the next time round is 2π − 0.5 rad ahead: 5.9 rad/s stops there.
    assert esc.next_pass(5.5, 0.5, 3.0, p) == 0.0
    assert esc.next_pass(6.5, 0.5, 3.0, p) < 0.0


def test_a_body_turned_with_its_velocity_off_the_path_is_braked_against_it():
    """Side impact 167 (a 1595 kg striker at 17.8 m/s from 140°, the ego at 23.0 m/s): the
    impact turns the body with its velocity, 15° off the path and 4 m/s across it, its
    sideslip within 3-5° (gripping, not sliding). Steered back alone it went 3.8 m off its
    path; braked against the velocity across the path as a slide is (feedback.AWAY_MPS),
    2.95 m."""
    takeover = model_takeover(_side_impact("side-impact-167", 22.983335660415584,
                                           17.752538206566946, -139.94954032068625,
                                           1595.3077671790697, 0.8746876359935036))
    takeover.advance(20.0)
    m, tr = takeover.metrics(), takeover.trajectory()
    t = np.asarray(tr["t"])
    at = int(np.searchsorted(t, 0.2))
    beta = math.atan2(tr["vy"][at], tr["vx"][at])
    assert abs(beta) < 0.1 and abs(tr["heading_error"][at]) > 0.25  # gripping, turned away
    assert m["recovered"] and m["peak_lateral_deviation_m"] < 3.2, m


def test_esc_follows_the_steering_of_a_car_turning_back_from_across_its_path():
    """Side impact 1446 (a 2683 kg striker at 17.0 m/s from 65° at the CG, the ego at
    24.9 m/s) leaves the car at rest facing backwards, 5.9 m off its path. With the path's yaw
    rate as its target, ESC braked against the steering's turn back and held the tractive
    force: the car crept at 2 m/s to the end of the run, not recovered. Aimed at the yaw rate
    the steering asks (as production ESC is), the car turns back and is on its path again."""
    takeover = model_takeover(_side_impact("side-impact-1446", 24.856773144488773,
                                           17.040356041448575, -65.43572205272964,
                                           2682.872403402289, 0.12847017578320985))
    takeover.advance(20.0)
    m, tr = takeover.metrics(), takeover.trajectory()
    assert m["recovered"], m
    assert np.asarray(tr["vx"])[-1] > 15.0  # back at speed
