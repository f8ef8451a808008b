import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from postcrash import control, integrate, models
from postcrash.control import PRESETS as LAWS
from postcrash.control import RecoveryLaw, heuristic
from postcrash.integrate import FORCE, PSI, STEER, VX, VY, WZ, X, Y
from postcrash.path import ReferencePath
from postcrash.vehicle import PRESETS as VEHICLES

PAPER = VEHICLES["paper"]
CASES = {1: (20.0, 0.0), 2: (10.0, 0.35)}  # (vy0, wz0) at vx0 = 30 m/s
MODEL_NAMES = {models.GENERALIZED: "generalized", models.REFERENCE_3DOF: "reference"}
SMALLEST_NORMAL = 2.2250738585072014e-308
STRAIGHT = ReferencePath.straight().table()  # the paper's path Y = 0


def case_start(case: int, vx0: float = 30.0) -> np.ndarray:
    vy0, wz0 = CASES[case]
    return np.array([vx0, vy0, wz0, 0.0, 0.0, 0.0])


def paper_law(case: int, model: int, controlled: bool = True) -> np.ndarray:
    law = LAWS[f"paper-case{case}-{MODEL_NAMES[model]}"]
    if not controlled:
        law = law.with_overrides(kind="none")
    return law.as_array(PAPER.k_d, 30.0)


def run(start, model, law, h, n, *, params=PAPER, steps_per_log=1, min_speed=1.0):
    """One run from t = 0 as the batch kernel does it: row 0 is the start."""
    state = np.array(start, dtype=np.float64)
    out = integrate.new_log(n // steps_per_log + 1)
    cs = np.zeros(control.N_CSTATE)
    integrate.log_state(state, 0, h, model, params.as_array(), law, cs, STRAIGHT, min_speed, out,
                        0)
    rows, first_kinematic, diverged = integrate.run_steps(
        state, 0, n, h, model, params.as_array(), law, cs, STRAIGHT, min_speed, steps_per_log,
        out, 1)
    assert rows == len(out) and diverged == -1
    return state, out, first_kinematic


# (a) RK4 order ---------------------------------------------------------------------------------

def reference_solution(start, model, law, edges):
    """DOP853 to 1e-12, restarted at each control-window edge so the kinks sit on knots."""
    p = PAPER.as_tuple()

    def rhs(t, s):
        d, f = control.law(t, law)
        return models.derivative(model, s, d, f, p)

    y = np.array(start, dtype=np.float64)
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        sol = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=1e-12, atol=1e-12)
        assert sol.success
        y = sol.y[:, -1]
    return y


@pytest.mark.parametrize("model", [models.GENERALIZED, models.REFERENCE_3DOF])
def test_rk4_is_fourth_order(model):
    # Case 2 over [0, 3] s: steering starts at tau0 = 1 s, a step boundary for every h below.
    law = paper_law(2, model)
    start = case_start(2)
    assert law[heuristic.TAU0] == 1.0
    exact = reference_solution(start, model, law, [0.0, 1.0, 3.0])
    errors = []
    for h in (4e-3, 2e-3, 1e-3):
        n = round(3.0 / h)
        state, out, first_kinematic = run(start, model, law, h, n, steps_per_log=n)
        assert first_kinematic == -1
        assert out[-1, integrate.T] == pytest.approx(3.0, abs=1e-12)
        errors.append(np.abs(state - exact))
    errors = np.array(errors)
    assert np.all(errors > 0.0)
    order = np.log2(errors[:-1] / errors[1:])
    assert np.all(order > 3.5), order
    assert np.all(order < 4.5), order
    # and tiny at 1 ms next to states of order 1-100
    assert np.all(errors[-1] < 1e-9), errors[-1]
    # The steering did act: the run differs from the uncontrolled one by far more than that.
    uncontrolled = reference_solution(start, model, paper_law(2, model, controlled=False),
                                      [0.0, 3.0])
    assert abs(uncontrolled[Y - 1] - exact[Y - 1]) > 1e-3


# (b) host steps and the batch are the same computation -----------------------------------------

LOW_SPEED_LAW = RecoveryLaw(kind="heuristic", k_dir=1.0, a1_deg=20.0, k1=-1.0, tau0=0.0,
                            tau1=2.0, tau2=2.0, tau3=4.0, a_c=0.0, tau_c1=0.0, tau_c2=1.0)


def cut_run(start, model, law, h, n, chunk, steps_per_log, params=PAPER, min_speed=1.0):
    """The same run cut into host steps of ``chunk`` sub-steps, as Takeover.advance does."""
    state = np.array(start, dtype=np.float64)
    out = integrate.new_log(n // steps_per_log + 1)
    cs = np.zeros(control.N_CSTATE)
    integrate.log_state(state, 0, h, model, params.as_array(), law, cs, STRAIGHT, min_speed, out,
                        0)
    row, k, first_kinematic = 1, 0, -1
    while k < n:
        m = min(chunk, n - k)
        row, fk, _ = integrate.run_steps(state, k, m, h, model, params.as_array(), law, cs,
                                         STRAIGHT, min_speed, steps_per_log, out, row)
        if first_kinematic < 0 and fk >= 0:
            first_kinematic = fk
        k += m
    assert row == len(out)
    return state, out, first_kinematic


@pytest.mark.parametrize("chunk", [1, 7, 100])
def test_host_steps_are_bit_identical_to_one_call(chunk):
    law = paper_law(2, models.GENERALIZED)
    whole = run(case_start(2), models.GENERALIZED, law, 1e-3, 12000, steps_per_log=10)
    cut = cut_run(case_start(2), models.GENERALIZED, law, 1e-3, 12000, chunk, 10)
    np.testing.assert_array_equal(whole[0], cut[0])
    np.testing.assert_array_equal(whole[1], cut[1])
    assert whole[2] == cut[2] == -1


def test_host_steps_bit_identical_through_the_low_speed_switch():
    law = LOW_SPEED_LAW.with_overrides(f_i=-400.0).as_array(PAPER.k_d, 1.5)
    start = [1.5, 0.0, 0.0, 0.0, 0.0, 0.0]
    whole = run(start, models.REFERENCE_3DOF, law, 1e-3, 5000, steps_per_log=10)
    cut = cut_run(start, models.REFERENCE_3DOF, law, 1e-3, 5000, 33, 10)
    np.testing.assert_array_equal(whole[0], cut[0])
    np.testing.assert_array_equal(whole[1], cut[1])
    assert whole[2] == cut[2] >= 0


def test_batch_rows_are_bit_identical_to_single_runs():
    h, n, steps_per_log = 1e-3, 6000, 20
    escort = VEHICLES["commonroad_ford_escort"]
    runs = [  # (start, model, law, params)
        (case_start(1), models.GENERALIZED, paper_law(1, models.GENERALIZED), PAPER),
        (case_start(2), models.REFERENCE_3DOF, paper_law(2, models.REFERENCE_3DOF), PAPER),
        (case_start(2, vx0=22.0), models.GENERALIZED,
         LAWS["paper-case2-generalized"].as_array(escort.k_d, 22.0), escort),
        (case_start(1), models.REFERENCE_3DOF, paper_law(1, models.REFERENCE_3DOF, False),
         VEHICLES["commonroad_vw_vanagon"]),
        ([1.5, 0.3, 0.0, 0.0, 0.0, 0.0], models.GENERALIZED,
         LOW_SPEED_LAW.with_overrides(f_i=-300.0).as_array(PAPER.k_d, 1.5), PAPER),
    ]
    states = np.array([r[0] for r in runs], dtype=np.float64)
    model_ids = np.array([r[1] for r in runs], dtype=np.int64)
    controls = np.array([r[2] for r in runs])
    params = np.array([r[3].as_array() for r in runs])
    min_speed = np.ones(len(runs))
    out = np.empty((len(runs), n // steps_per_log + 1, integrate.N_LOG))
    first_kinematic = np.full(len(runs), -7, dtype=np.int64)
    cstates = np.zeros((len(runs), control.N_CSTATE))
    diverged = np.full(len(runs), -7, dtype=np.int64)
    integrate.integrate_batch(states, n, h, model_ids, params, controls, cstates, STRAIGHT,
                              min_speed, steps_per_log, out, first_kinematic, diverged)
    assert np.all(diverged == -1)
    for i, (start, model, law, veh) in enumerate(runs):
        state, log, fk = run(start, model, law, h, n, params=veh, steps_per_log=steps_per_log)
        np.testing.assert_array_equal(out[i], log, err_msg=f"run {i}")
        np.testing.assert_array_equal(states[i], state, err_msg=f"run {i}")
        assert first_kinematic[i] == fk
    assert list(first_kinematic[:4]) == [-1, -1, -1, -1]
    assert first_kinematic[4] >= 0
    # The runs really are different from each other.
    assert len({float(out[i, -1, Y]) for i in range(len(runs))}) == len(runs)


def test_log_rows_sit_on_multiples_of_steps_per_log():
    h, steps_per_log = 1e-3, 10
    law = paper_law(1, models.GENERALIZED)
    state, out, _ = run(case_start(1), models.GENERALIZED, law, h, 2000,
                        steps_per_log=steps_per_log)
    assert len(out) == 201
    np.testing.assert_array_equal(out[:, integrate.T], np.arange(201) * steps_per_log * h)
    np.testing.assert_array_equal(out[0, :7], [0.0, 30.0, 20.0, 0.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(out[-1, VX:PSI + 1], state)
    for row in (0, 57, 150, 200):
        assert (out[row, STEER], out[row, FORCE]) == control.law(row * steps_per_log * h, law)
    # The steering law is in the log in radians.
    assert out[200, STEER] == pytest.approx(math.radians(-0.2 * 0.175), rel=1e-12)


def test_run_steps_from_an_offset_logs_only_at_multiples():
    law = paper_law(1, models.GENERALIZED)
    state = case_start(1)
    out = np.full((5, integrate.N_LOG), np.nan)
    row, _, _ = integrate.run_steps(state, 3, 25, 1e-3, models.GENERALIZED, PAPER.as_array(),
                                    law,
                                 np.zeros(control.N_CSTATE), STRAIGHT, 1.0, 10, out, 2)
    assert row == 4  # steps ending at 10 and 20 (of 4..28)
    np.testing.assert_array_equal(out[2:4, integrate.T], [10e-3, 20e-3])
    assert np.isnan(out[[0, 1, 4]]).all()


# (c) no subnormal floats -----------------------------------------------------------------------

@pytest.mark.parametrize("model", [models.GENERALIZED, models.REFERENCE_3DOF])
def test_long_uncontrolled_run_never_logs_a_subnormal(model):
    h, n, steps_per_log = 1e-3, 300_000, 10
    law = paper_law(1, model, controlled=False)
    state, out, first_kinematic = run(case_start(1), model, law, h, n,
                                      steps_per_log=steps_per_log)
    assert first_kinematic == -1
    magnitude = np.abs(out)
    assert np.all((magnitude == 0.0) | (magnitude >= SMALLEST_NORMAL))
    assert state[VY - 1] == 0.0 and state[WZ - 1] == 0.0
    assert out[-1, VY] == 0.0 and out[-1, WZ] == 0.0
    # the decay went through the range where subnormals would have appeared
    halfway = out[len(out) // 2]
    assert halfway[VY] == 0.0 and halfway[WZ] == 0.0
    early = out[round(5.0 / (h * steps_per_log))]
    assert 0.0 < abs(early[VY]) < 1e-6
    # speed held by F_i, and the car carried on
    assert state[VX - 1] == pytest.approx(30.0, abs=1e-6)
    assert state[X - 1] == pytest.approx(30.0 * 300.0, rel=1e-3)


# (d) low speed ---------------------------------------------------------------------------------

@pytest.mark.parametrize("model", [models.GENERALIZED, models.REFERENCE_3DOF])
def test_low_speed_with_strong_steering_stays_finite(model):
    law = LOW_SPEED_LAW.as_array(PAPER.k_d, 1.5)
    state, out, _ = run([1.5, 0.0, 0.0, 0.0, 0.0, 0.0], model, law, 1e-3, 20_000,
                        steps_per_log=10)
    assert np.isfinite(out).all()
    assert np.isfinite(state).all()
    assert np.abs(out[:, WZ]).max() > 0.1  # the 20 degree steer did turn the car
    assert np.abs(out[:, STEER]).max() == pytest.approx(math.radians(20.0), rel=1e-3)


@pytest.mark.parametrize("model", [models.GENERALIZED, models.REFERENCE_3DOF])
@pytest.mark.parametrize("f_i", [-500.0, -1000.0])
def test_low_speed_braking_through_zero_switches_and_stays_finite(model, f_i):
    law = LOW_SPEED_LAW.with_overrides(f_i=f_i).as_array(PAPER.k_d, 1.5)
    h, steps_per_log = 1e-3, 10
    state, out, first_kinematic = run([1.5, 0.0, 0.0, 0.0, 0.0, 0.0], model, law, h, 20_000,
                                      steps_per_log=steps_per_log)
    assert np.isfinite(out).all()
    assert np.isfinite(state).all()
    assert first_kinematic >= 0
    assert first_kinematic * h < 20.0
    # braking carried vx through zero into reverse
    assert out[:, VX].min() < -0.5
    # Where |vx| is below half of min_speed the kinematic model ran: vy, wz are algebraic.
    slow = np.abs(out[:, VX]) < 0.5
    assert slow.sum() > 10
    wheelbase = PAPER.lf + PAPER.lr
    tan_d = np.tan(out[slow, STEER])
    assert np.abs(tan_d).max() > 0.05  # steering while slow, so the relation is not 0 = 0
    np.testing.assert_allclose(out[slow, VY], out[slow, VX] * PAPER.lr * tan_d / wheelbase,
                               rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(out[slow, WZ], out[slow, VX] * tan_d / wheelbase,
                               rtol=1e-12, atol=1e-300)


def test_first_kinematic_step_is_where_vx_falls_below_min_speed():
    # Straight wheels and braking: vx falls smoothly; the first kinematic step is the first
    # one that starts below min_speed.
    law = RecoveryLaw(kind="none", f_i=-800.0).as_array(PAPER.k_d, 3.0)
    h = 1e-3
    _, out, first_kinematic = run([3.0, 0.0, 0.0, 0.0, 0.0, 0.0], models.GENERALIZED, law, h,
                                  5000, min_speed=1.0)
    assert first_kinematic > 0
    assert out[first_kinematic, VX] < 1.0 <= out[first_kinematic - 1, VX]
    assert np.isfinite(out).all()


def test_a_step_whose_stages_fall_below_half_min_speed_is_kinematic():
    # At 1.2 m/s (above min_speed = 1) a 20 kN brake at h = 50 ms would take the last RK4
    # stage to ~0.06 m/s: that step is already taken kinematically (DESIGN §3.5).
    h = 0.05
    hard = RecoveryLaw(kind="none", f_i=-20_000.0).as_array(PAPER.k_d, 1.2)
    _, out, first_kinematic = run([1.2, 0.0, 0.0, 0.0, 0.0, 0.0], models.GENERALIZED, hard, h, 4)
    assert first_kinematic == 0
    assert np.isfinite(out).all()
    # A gentle brake from the same speed stays dynamic for the first steps.
    gentle = RecoveryLaw(kind="none", f_i=-200.0).as_array(PAPER.k_d, 1.2)
    _, _, first_kinematic = run([1.2, 0.0, 0.0, 0.0, 0.0, 0.0], models.GENERALIZED, gentle, h, 4)
    assert first_kinematic == -1


def test_start_at_standstill_is_kinematic_from_the_first_step():
    law = LOW_SPEED_LAW.as_array(PAPER.k_d, 0.0)
    state, out, first_kinematic = run([0.0, 0.5, 0.1, 0.0, 0.0, 0.0], models.GENERALIZED, law,
                                      1e-3, 3000, steps_per_log=10)
    assert first_kinematic == 0
    assert np.isfinite(out).all()


@pytest.mark.parametrize("model", [models.GENERALIZED, models.REFERENCE_3DOF])
def test_thirty_metres_a_second_never_switches(model):
    _, out, first_kinematic = run(case_start(2), model, paper_law(2, model), 1e-3, 20_000,
                                  steps_per_log=100)
    assert first_kinematic == -1
    assert out[:, VX].min() > 20.0


# (e) the paper's cases (DESIGN §3.2 sanity figures) --------------------------------------------

def paper_run(case, model, controlled):
    return run(case_start(case), model, paper_law(case, model, controlled), 1e-3, 20_000,
               steps_per_log=10)


@pytest.mark.parametrize("case,model,max_ey", [
    (1, models.GENERALIZED, 0.10), (1, models.REFERENCE_3DOF, 0.14),
    (2, models.GENERALIZED, 0.23), (2, models.REFERENCE_3DOF, 0.41)])
def test_paper_case_restores_the_path(case, model, max_ey):
    state, out, first_kinematic = paper_run(case, model, controlled=True)
    assert first_kinematic == -1
    window = out[:, integrate.T] >= 10.0 - 1e-9
    assert np.abs(out[window, Y]).max() == pytest.approx(max_ey, abs=0.05)
    # pushed left by the impact first
    assert out[:, Y].max() > 1.0


@pytest.mark.parametrize("model,y_end", [(models.GENERALIZED, 2.19),
                                         (models.REFERENCE_3DOF, 2.29)])
def test_case_1_uncontrolled_ends_parallel_to_the_track(model, y_end):
    state, _, _ = paper_run(1, model, controlled=False)
    assert abs(state[PSI - 1]) < 1e-3
    assert state[Y - 1] == pytest.approx(y_end, abs=0.01)


@pytest.mark.parametrize("model", [models.GENERALIZED, models.REFERENCE_3DOF])
def test_case_2_uncontrolled_drifts_away(model):
    state, _, _ = paper_run(2, model, controlled=False)
    assert abs(state[Y - 1]) > 10.0
