import math

import numpy as np
import pytest

from postcrash import models
from postcrash.vehicle import PRESETS, VehicleParams

PAPER = PRESETS["paper"]
ESCORT = PRESETS["commonroad_ford_escort"]  # lf != lr and Cαf·lf != Cαr·lr: no term cancels

# (vx, vy, wz, d, f): nonzero steering, side slip, yaw rate and force, of both signs.
STATES = [
    (30.0, 20.0, 0.0, 0.05, 441.0),
    (25.0, -3.0, 0.35, 0.05, 1200.0),
    (12.0, 1.5, -0.2, -0.12, -800.0),
    (4.0, 0.7, 0.9, 0.3, 2500.0),
]


def generalized_as_printed(vx, vy, wz, d, f, v: VehicleParams):
    """DESIGN §3.1 (paper eqs. 7-9), one printed term a line."""
    m, iz, lf, lr, caf, car = v.m, v.iz, v.lf, v.lr, v.c_af, v.c_ar
    fr = (v.mu0 + v.mu1 * vx**2) * v.g
    dvx = (f / m * (math.cos(d) + 1)
           - 2 * caf / m * d * math.sin(d)
           + 2 * caf / m * (vy / vx) * math.sin(d)
           + 2 * caf / m * lf * (wz / vx) * math.sin(d)
           - fr * (math.cos(d) - 1)
           - v.k_d / m * vx**2
           + wz * vy)
    dvy = (f / m * math.sin(d)
           + 2 * caf / m * d * math.cos(d)
           - 2 * caf / m * math.cos(d) * (vy / vx)
           - 2 * car / m * (vy / vx)
           - 2 * caf * lf / m * math.cos(d) * (wz / vx)
           + 2 * car * lr / m * (wz / vx)
           - fr * math.sin(d)
           - wz * vx)
    dwz = (lf / iz * 2 * caf * d * math.cos(d)
           - (2 * caf * lf * math.cos(d) - 2 * car * lr) / iz * (vy / vx)
           - (2 * caf * lf**2 * math.cos(d) + 2 * car * lr**2) / iz * (wz / vx)
           + lf / iz * f * math.sin(d)
           - fr * m * lf / iz * math.sin(d))
    return dvx, dvy, dwz


def reference_as_printed(vx, vy, wz, d, f, v: VehicleParams):
    """DESIGN §3.3: MATLAB Vehicle Body 3DOF Single Track, external-force mode."""
    alpha_f = math.atan2(vy + v.lf * wz, vx) - d
    alpha_r = math.atan2(vy - v.lr * wz, vx)
    fyf = -2 * v.c_af * alpha_f
    fyr = -2 * v.c_ar * alpha_r
    fxf = fxr = f
    dvx = (fxf * math.cos(d) - fyf * math.sin(d) + fxr - v.k_d * vx**2) / v.m + wz * vy
    dvy = (fxf * math.sin(d) + fyf * math.cos(d) + fyr) / v.m - wz * vx
    dwz = (v.lf * (fyf * math.cos(d) + fxf * math.sin(d)) - v.lr * fyr) / v.iz
    return dvx, dvy, dwz


# Round numbers for hand computation; lf != lr and Cαf·lf != Cαr·lr.
ROUND = VehicleParams(m=1000.0, iz=2000.0, lf=1.0, lr=2.0, c_af=1000.0, c_ar=2000.0,
                      mu0=0.01, mu1=0.0, g=10.0, k_d=1.0)


@pytest.mark.parametrize("veh", [PAPER, ESCORT], ids=["paper", "escort"])
@pytest.mark.parametrize("state", STATES)
def test_generalized_matches_printed_equations(state, veh):
    got = models.generalized(*state, veh.as_tuple())
    want = generalized_as_printed(*state, veh)
    assert got == pytest.approx(want, rel=1e-12)


@pytest.mark.parametrize("veh", [PAPER, ESCORT], ids=["paper", "escort"])
@pytest.mark.parametrize("state", STATES)
def test_reference_matches_printed_equations(state, veh):
    got = models.reference_3dof(*state, veh.as_tuple())
    want = reference_as_printed(*state, veh)
    assert got == pytest.approx(want, rel=1e-12)


def test_models_accept_the_parameter_array_as_well_as_the_tuple():
    state = STATES[1]
    assert (models.generalized(*state, ESCORT.as_array())
            == models.generalized(*state, ESCORT.as_tuple()))
    assert (models.reference_3dof(*state, ESCORT.as_array())
            == models.reference_3dof(*state, ESCORT.as_tuple()))


def test_generalized_by_hand_straight_wheels_no_yaw():
    # vx = 10, vy = 1, wz = 0, d = 0, F = 100 with ROUND:
    # vx' = 2F/m - Kd/m vx^2 = 0.2 - 0.1
    # vy' = -(2Caf + 2Car)/m vy/vx = -6 * 0.1
    # wz' = -(2Caf lf - 2Car lr)/Iz vy/vx = -(2000 - 8000)/2000 * 0.1
    dvx, dvy, dwz = models.generalized(10.0, 1.0, 0.0, 0.0, 100.0, ROUND.as_tuple())
    assert dvx == pytest.approx(0.1, rel=1e-12)
    assert dvy == pytest.approx(-0.6, rel=1e-12)
    assert dwz == pytest.approx(0.3, rel=1e-12)


def test_generalized_by_hand_yaw_only():
    # vx = 10, vy = 0, wz = 0.5, d = 0, F = 0 with ROUND:
    # vx' = -Kd/m vx^2 = -0.1
    # vy' = (-2Caf lf + 2Car lr)/m wz/vx - wz vx = (6000/1000)(0.05) - 5 = 0.3 - 5
    # wz' = -(2Caf lf^2 + 2Car lr^2)/Iz wz/vx = -(2000 + 16000)/2000 * 0.05 = -0.45
    dvx, dvy, dwz = models.generalized(10.0, 0.0, 0.5, 0.0, 0.0, ROUND.as_tuple())
    assert dvx == pytest.approx(-0.1, rel=1e-12)
    assert dvy == pytest.approx(-4.7, rel=1e-12)
    assert dwz == pytest.approx(-0.45, rel=1e-12)


def test_generalized_by_hand_steering_from_rest_of_slip():
    # vx = 10, vy = wz = 0, F = 0, d = 0.1 with ROUND (fr = 0.01 * 10 = 0.1):
    s, c = math.sin(0.1), math.cos(0.1)
    dvx, dvy, dwz = models.generalized(10.0, 0.0, 0.0, 0.1, 0.0, ROUND.as_tuple())
    assert dvx == pytest.approx(-2.0 * 0.1 * s - 0.1 * (c - 1.0) - 0.1, rel=1e-12)
    assert dvy == pytest.approx(2.0 * 0.1 * c - 0.1 * s, rel=1e-12)
    assert dwz == pytest.approx(1.0 * 0.1 * c - 0.1 * 1000.0 * 1.0 / 2000.0 * s, rel=1e-12)


def test_reference_by_hand_straight_wheels_no_yaw():
    # Both slip angles are atan(0.1): Fyf = -2000 a, Fyr = -4000 a.
    a = math.atan(0.1)
    dvx, dvy, dwz = models.reference_3dof(10.0, 1.0, 0.0, 0.0, 100.0, ROUND.as_tuple())
    assert dvx == pytest.approx((100.0 + 100.0 - 100.0) / 1000.0, rel=1e-12)
    assert dvy == pytest.approx(-6.0 * a, rel=1e-12)
    assert dwz == pytest.approx((-2000.0 * a + 2.0 * 4000.0 * a) / 2000.0, rel=1e-12)


def test_steering_left_turns_left_in_both_models():
    p = PAPER.as_tuple()
    for model in (models.generalized, models.reference_3dof):
        _, dvy, dwz = model(30.0, 0.0, 0.0, 0.02, 441.0, p)
        assert dvy > 0.0 and dwz > 0.0


def test_initial_force_holds_speed_at_zero_steer():
    # DESIGN §3.2: F_i = K_d·vx0²/2 makes vx' = 0 at d = 0, vy = wz = 0.
    for veh in (PAPER, ESCORT):
        for vx0 in (10.0, 30.0):
            f_i = veh.k_d * vx0**2 / 2.0
            dvx, dvy, dwz = models.generalized(vx0, 0.0, 0.0, 0.0, f_i, veh.as_tuple())
            assert dvx == pytest.approx(0.0, abs=1e-12)
            assert dvy == 0.0 and dwz == 0.0
            # Half of it or twice it does not hold the speed.
            assert models.generalized(vx0, 0.0, 0.0, 0.0, 0.5 * f_i, veh.as_tuple())[0] < -1e-3
            assert models.generalized(vx0, 0.0, 0.0, 0.0, 2.0 * f_i, veh.as_tuple())[0] > 1e-3


def test_kinematic_model():
    p = ESCORT.as_tuple()
    wheelbase = ESCORT.lf + ESCORT.lr
    vx, d, f = 0.8, 0.3, 500.0
    dvx, vy, wz = models.kinematic(vx, d, f, p)
    assert vy == pytest.approx(vx * ESCORT.lr * math.tan(d) / wheelbase, rel=1e-12)
    assert wz == pytest.approx(vx * math.tan(d) / wheelbase, rel=1e-12)
    fr = (ESCORT.mu0 + ESCORT.mu1 * vx**2) * ESCORT.g
    want = f / ESCORT.m * (math.cos(d) + 1) - fr * (math.cos(d) - 1) - ESCORT.k_d / ESCORT.m * vx**2
    assert dvx == pytest.approx(want, rel=1e-12)


def test_kinematic_model_is_finite_at_standstill():
    p = PAPER.as_tuple()
    dvx, vy, wz = models.kinematic(0.0, 0.4, 300.0, p)
    assert (vy, wz) == (0.0, 0.0)
    fr = PAPER.mu0 * PAPER.g
    assert dvx == pytest.approx(300.0 / PAPER.m * (math.cos(0.4) + 1) - fr * (math.cos(0.4) - 1),
                                rel=1e-12)
    assert all(math.isfinite(v) for v in (dvx, vy, wz))


def test_kinematic_drag_opposes_motion_backwards():
    # Moving backwards with no force and straight wheels, drag pushes vx towards zero.
    p = PAPER.as_tuple()
    dvx, vy, wz = models.kinematic(-2.0, 0.0, 0.0, p)
    assert dvx == pytest.approx(PAPER.k_d / PAPER.m * 4.0, rel=1e-12)
    assert dvx > 0.0
    assert models.kinematic(2.0, 0.0, 0.0, p)[0] == pytest.approx(-dvx, rel=1e-12)
    # Steering left while reversing yaws clockwise.
    assert models.kinematic(-2.0, 0.2, 0.0, p)[2] < 0.0


@pytest.mark.parametrize("psi", [0.0, 0.3, 2.0, -1.2, math.pi])
def test_planar_world_frame_velocity(psi):
    vx, vy, wz = 20.0, 3.0, 0.25
    dx, dy, dpsi = models.planar(vx, vy, wz, math.sin(psi), math.cos(psi))
    assert dx == pytest.approx(vx * math.cos(psi) - vy * math.sin(psi), rel=1e-12, abs=1e-12)
    assert dy == pytest.approx(vx * math.sin(psi) + vy * math.cos(psi), rel=1e-12, abs=1e-12)
    assert dpsi == wz


def test_planar_by_hand_heading_north():
    # Heading +y: forward speed goes north, leftward slip goes west.
    dx, dy, _ = models.planar(10.0, 2.0, 0.0, 1.0, 0.0)
    assert (dx, dy) == (-2.0, 10.0)


@pytest.mark.parametrize("model_id,printed", [(models.GENERALIZED, generalized_as_printed),
                                              (models.REFERENCE_3DOF, reference_as_printed)])
def test_derivative_is_model_plus_planar(model_id, printed):
    vx, vy, wz, d, f = STATES[1]
    psi = 0.7
    state = np.array([vx, vy, wz, 5.0, -2.0, psi])
    got = models.derivative(model_id, state, d, f, ESCORT.as_tuple())
    dvx, dvy, dwz = printed(vx, vy, wz, d, f, ESCORT)
    want = (dvx, dvy, dwz, vx * math.cos(psi) - vy * math.sin(psi),
            vx * math.sin(psi) + vy * math.cos(psi), wz)
    assert got == pytest.approx(want, rel=1e-12)


def test_model_ids():
    assert models.MODEL_IDS == {"generalized": models.GENERALIZED,
                                "reference_3dof": models.REFERENCE_3DOF}
    assert models.GENERALIZED != models.REFERENCE_3DOF
