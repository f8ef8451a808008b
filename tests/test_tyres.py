"""Saturating tyres and actuator limits (DESIGN §3.6): Fiala and CommonRoad's Magic Formula,
the friction circle, the limits in the kernel, and what they do to a recovery."""

import math

import numpy as np
import pytest
from vehiclemodels.parameters_vehicle2 import parameters_vehicle2
from vehiclemodels.utils.tire_model import formula_lateral

from postcrash import models
from postcrash.errors import InputError
from postcrash.runner import model_takeover, run_scenario
from postcrash.scenario import validate
from postcrash.vehicle import PRESETS

G_PAPER = 9.8


def scenario(tyres="fiala", friction=1.0, vy0=20.0, wz0=0.0, kind="heuristic", **extra):
    vehicle = {"friction": friction, **extra.pop("vehicle", {})}
    return validate({"model": {"tyres": tyres, **extra.pop("model", {})}, "vehicle": vehicle,
                     "collision": {"vx0": 30.0, "vy0": vy0, "wz0": wz0},
                     "control": {"kind": kind, "preset": "paper-case1-generalized",
                                 **extra.pop("control", {})}, **extra}, "test")


def trajectory(sc):
    t = model_takeover(sc)
    t.advance(sc.duration)
    return t.trajectory(), t.metrics()


def test_pacejka_is_commonroads_formula():
    cr = parameters_vehicle2()
    p = PRESETS["commonroad_bmw_320i"].as_tuple()
    worst = 0.0
    for fz in (500.0, 2000.0, 4000.0, 8000.0):
        for alpha in np.linspace(-0.6, 0.6, 121):
            _, fy, _, _ = models.pacejka(alpha, fz, 1.0, 0.0, p)
            expected = formula_lateral(alpha, 0.0, fz, cr.tire)[0]
            if expected != 0.0:
                worst = max(worst, abs(fy - expected) / abs(expected))
            else:
                assert fy == 0.0
    assert worst <= 1e-9


def test_fiala_is_linear_at_small_slip_and_saturates_at_the_friction():
    c, fz, mu = 240000.0, 8575.0, 1.0
    small = models.fiala(1e-4, c, fz, mu, 0.0)[1]
    assert small == pytest.approx(-c * 1e-4, rel=1e-3)
    z_sl = 3.0 * mu * fz / c
    below, above = models.fiala(z_sl * (1 - 1e-9), c, fz, mu, 0.0), models.fiala(
        z_sl * 1.5, c, fz, mu, 0.0)
    assert below[1] == pytest.approx(-mu * fz, rel=1e-6) and above[1] == -mu * fz
    assert above[3] and not below[3]
    # The friction circle: a tractive force leaves less for the lateral one.
    fx, fy, limit, _ = models.fiala(1.0, c, fz, mu, 0.6 * mu * fz)
    assert fx == 0.6 * mu * fz and fy == pytest.approx(-0.8 * mu * fz, rel=1e-12)
    assert limit == mu * fz and math.hypot(fx, fy) == pytest.approx(limit, rel=1e-12)
    # The polynomial form equals Fiala's as printed (DESIGN §3.6) below the sliding slip.
    for z in np.linspace(-0.99 * z_sl, 0.99 * z_sl, 41):
        peak = mu * fz
        printed = -c * z + c * c * abs(z) * z / (3 * peak) - c**3 * z**3 / (27 * peak * peak)
        assert models.fiala(z, c, fz, mu, 0.0)[1] == pytest.approx(printed, rel=1e-12, abs=1e-9)
    assert models.fiala(1.0, c, fz, mu, 5.0 * fz)[0] == mu * fz  # traction limited too


@pytest.mark.parametrize("model", ["generalized", "reference_3dof"])
def test_fiala_equals_linear_for_a_small_impact(model):
    small = {"vy0": 0.3, "model": {"name": model}}
    lin, _ = trajectory(scenario(tyres="linear", **small))
    fia, _ = trajectory(scenario(tyres="fiala", **small))
    assert np.abs(lin["y"] - fia["y"]).max() < 0.01
    # Along the path the two differ by the saturating tyres' rolling resistance (DESIGN §3.6),
    # made up for at the impact's speed: 0.11 % of the distance in 20 s.
    assert np.abs(lin["x"] - fia["x"]).max() < 0.002 * lin["x"][-1]


@pytest.mark.parametrize("friction", [1.0, 0.5])
def test_case_1_on_fiala_keeps_the_lateral_acceleration_within_the_friction(friction):
    _, m = trajectory(scenario(friction=friction, kind="none"))
    assert m["peak_lateral_accel_mps2"] <= 1.05 * friction * G_PAPER
    assert m["peak_tyre_utilization"] <= 1.0 + 1e-12 and m["saturated_s"] > 1.0
    # It slides about as far as the friction lets it: vy0² / (2·μ·g).
    bound = 20.0**2 / (2.0 * friction * G_PAPER)
    assert bound <= m["peak_lateral_deviation_m"] <= 1.1 * bound
    lin = run_scenario(scenario(tyres="linear", kind="none")).metrics
    assert lin["peak_lateral_accel_mps2"] > 150.0  # the paper's tyres: about 18 g


@pytest.mark.parametrize("friction", [1.0, 0.5])
@pytest.mark.parametrize(("vy0", "wz0"), [(20.0, 0.0), (10.0, 0.35), (14.0, -0.3)])
def test_feedback_recovers_on_fiala_without_a_spin(friction, vy0, wz0):
    m = run_scenario(scenario(friction=friction, vy0=vy0, wz0=wz0, kind="feedback")).metrics
    assert m["recovered"], m
    assert m["peak_yaw_rate_rad_s"] < 1.0


def test_the_vehicles_limits_hold_in_every_logged_sample():
    sc = scenario(tyres="pacejka", kind="heuristic", vehicle={"preset": "commonroad_bmw_320i"},
                  control={"a1_deg": 60.0, "k_dir": 1.0, "a_c": 20000.0, "f_i": -9000.0})
    tr, m = trajectory(sc)
    p = PRESETS["commonroad_bmw_320i"]
    assert np.abs(tr["steer"]).max() <= p.max_steer_rad
    rate = np.abs(np.diff(tr["steer"]) / np.diff(tr["t"]))
    assert rate.max() <= p.max_steer_rate_rad_s * (1 + 1e-12)
    assert rate.max() > 0.99 * p.max_steer_rate_rad_s  # the limit is what bounds it
    assert tr["force"].max() <= p.max_force_n and tr["force"].min() >= -p.max_brake_n
    assert m["max_steer_rate_rad_s"] <= p.max_steer_rate_rad_s * (1 + 1e-12)


@pytest.mark.parametrize("tyres", ["linear", "fiala", "pacejka"])
@pytest.mark.parametrize("friction", [1.0, 0.3, 0.05])
def test_no_nan_or_inf_on_any_tyres_at_any_friction(tyres, friction):
    for vy0, wz0, kind, vx0 in [(20.0, 0.4, "feedback", 30.0), (5.0, 1.5, "none", 30.0),
                                (2.0, 0.5, "brake", 4.0), (20.0, -0.4, "heuristic", 30.0)]:
        sc = validate({"model": {"tyres": tyres}, "vehicle": {"friction": friction},
                       "collision": {"vx0": vx0, "vy0": vy0, "wz0": wz0},
                       "control": {"kind": kind, "preset": "paper-case2-generalized"}}, "t")
        tr, m = trajectory(sc)
        for name, column in tr.items():
            assert np.all(np.isfinite(column)), (name, vy0, kind)
        for key, value in m.items():
            assert not (isinstance(value, float) and not math.isfinite(value)), key


def test_a_diverging_run_ends_with_its_own_status_and_the_substep_it_needs():
    sc = validate({"vehicle": {"m": 1e-9}, "collision": {"vy0": 2.0}}, "test")
    tr, m = trajectory(sc)
    assert m["status"] == "diverged" and not m["recovered"]
    assert "needs a substep below" in m["message"]
    assert all(np.all(np.isfinite(c)) for c in tr.values())
    needed = float(m["message"].rsplit("below ", 1)[1].split()[0])
    assert needed < 1e-9
    fine = validate({"vehicle": {"m": 1750.0 * 0.02}, "collision": {"vy0": 2.0},
                     "substep": 0.001}, "test")
    assert trajectory(fine)[1]["status"] != "diverged"


def test_a_log_that_would_not_fit_in_memory_is_refused():
    with pytest.raises(InputError,
                       match="duration = 1000000000000.0: expected a run whose log fits"):
        validate({"duration": 1e12}, "test")
