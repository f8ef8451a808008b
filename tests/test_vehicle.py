import dataclasses
import math

import numpy as np
import pytest

from postcrash import vehicle
from postcrash.vehicle import PRESETS, VehicleParams

COMMONROAD = ("commonroad_ford_escort", "commonroad_bmw_320i", "commonroad_vw_vanagon")


def test_paper_preset_is_table_1():
    p = PRESETS["paper"]
    # Table 1 of the paper; lf = lr = 1.34 m is the DESIGN §3.2 reading (not printed).
    assert p.m == 1750.0
    assert p.iz == 2350.0
    assert p.c_af == 12e4
    assert p.c_ar == 12e4
    assert p.mu0 == 0.015
    assert p.mu1 == 7e-6
    assert p.g == 9.8
    assert p.k_d == 0.98
    assert p.lf == 1.34
    assert p.lr == 1.34


def test_paper_preset_is_neutral_steer():
    p = PRESETS["paper"]
    assert p.c_af * p.lf == p.c_ar * p.lr


@pytest.mark.parametrize("name", COMMONROAD)
def test_commonroad_cornering_stiffness_from_static_axle_load(name):
    p = PRESETS[name]
    g = 9.81
    wheelbase = p.lf + p.lr
    front_load = p.m * g * p.lr / wheelbase
    rear_load = p.m * g * p.lf / wheelbase
    assert p.c_af == pytest.approx(21.92 * front_load / 2.0, abs=1.0)
    assert p.c_ar == pytest.approx(21.92 * rear_load / 2.0, abs=1.0)
    assert p.g == 9.81


@pytest.mark.parametrize("name", COMMONROAD)
def test_commonroad_presets_share_the_paper_friction_and_drag(name):
    p, paper = PRESETS[name], PRESETS["paper"]
    assert (p.mu0, p.mu1, p.k_d) == (paper.mu0, paper.mu1, paper.k_d)


def test_commonroad_ford_escort_geometry():
    # CommonRoad vehicle model 1: lf = 0.88392 m, lr = 1.50876 m, Iz = 1538.853 kg m^2.
    p = PRESETS["commonroad_ford_escort"]
    assert (p.lf, p.lr) == (0.88392, 1.50876)
    assert p.iz == pytest.approx(1538.853, abs=1e-3)
    assert p.m == pytest.approx(1225.888, abs=1e-2)


def _distinct() -> VehicleParams:
    return VehicleParams(m=1.0, iz=2.0, lf=3.0, lr=4.0, c_af=5.0, c_ar=6.0, mu0=7.0, mu1=8.0,
                         g=9.0, k_d=10.0, friction=11.0, max_steer_rad=12.0,
                         max_steer_rate_rad_s=13.0, max_force_n=14.0, max_brake_n=15.0,
                         tyre_c=1.5, tyre_d=17.0, tyre_e=0.0, tyre_k=19.0, track_m=20.0)


def test_as_tuple_order_matches_index_constants():
    t = _distinct().as_tuple()
    assert len(t) == vehicle.N_PARAMS == 21
    assert t[vehicle.M] == 1.0
    assert t[vehicle.IZ] == 2.0
    assert t[vehicle.LF] == 3.0
    assert t[vehicle.LR] == 4.0
    assert t[vehicle.C_AF] == 5.0
    assert t[vehicle.C_AR] == 6.0
    assert t[vehicle.MU0] == 7.0
    assert t[vehicle.MU1] == 8.0
    assert t[vehicle.G] == 9.0
    assert t[vehicle.K_D] == 10.0
    assert t[vehicle.FRICTION] == 11.0
    assert (t[vehicle.MAX_STEER], t[vehicle.MAX_STEER_RATE], t[vehicle.MAX_FORCE],
            t[vehicle.MAX_BRAKE]) == (12.0, 13.0, 14.0, 15.0)
    assert (t[vehicle.TYRE_C], t[vehicle.TYRE_D], t[vehicle.TYRE_E], t[vehicle.TYRE_K]) == (
        1.5, 17.0, 0.0, 19.0)
    assert t[vehicle.TRACK] == 20.0
    # The Magic Formula's peak: C·atan(x) = π/2 with E = 0, x = tan(π/3) at C = 1.5.
    assert t[vehicle.TYRE_X_PEAK] == pytest.approx(math.tan(math.pi / 3.0), rel=1e-12)
    assert all(type(v) is float for v in t)


def test_no_limit_is_an_infinite_one_in_the_kernel():
    t = PRESETS["paper"].as_tuple()
    assert all(t[i] == math.inf for i in (vehicle.MAX_STEER, vehicle.MAX_STEER_RATE,
                                         vehicle.MAX_FORCE, vehicle.MAX_BRAKE))
    assert PRESETS["paper"].friction == 1.0


def test_as_array_matches_as_tuple():
    p = PRESETS["commonroad_bmw_320i"]
    a = p.as_array()
    assert a.dtype == np.float64
    assert a.shape == (vehicle.N_PARAMS,)
    np.testing.assert_array_equal(a, np.array(p.as_tuple()))
    assert a[vehicle.LF] == p.lf and a[vehicle.K_D] == p.k_d and a[vehicle.M] == p.m


def test_field_names_follow_kernel_order():
    assert vehicle.FIELD_NAMES == ("m", "iz", "lf", "lr", "c_af", "c_ar", "mu0", "mu1", "g", "k_d",
                                   "friction", "max_steer_rad", "max_steer_rate_rad_s",
                                   "max_force_n", "max_brake_n", "tyre_c", "tyre_d", "tyre_e",
                                   "tyre_k", "track_m")


@pytest.mark.parametrize(("name", "number"), [("commonroad_ford_escort", 1),
                                              ("commonroad_bmw_320i", 2),
                                              ("commonroad_vw_vanagon", 3)])
def test_commonroad_presets_come_from_the_package(name, number):
    import importlib

    module = importlib.import_module(f"vehiclemodels.parameters_vehicle{number}")
    cr = getattr(module, f"parameters_vehicle{number}")()
    p = PRESETS[name]
    assert (p.m, p.iz, p.lf, p.lr) == (cr.m, cr.I_z, cr.a, cr.b)
    assert (p.max_steer_rad, p.max_steer_rate_rad_s) == (cr.steering.max, cr.steering.v_max)
    assert p.max_force_n == p.max_brake_n == 0.5 * cr.m * cr.longitudinal.a_max
    assert (p.tyre_c, p.tyre_d, p.tyre_e, p.tyre_k) == (cr.tire.p_cy1, cr.tire.p_dy1,
                                                        cr.tire.p_ey1, cr.tire.p_ky1)


def test_params_are_frozen():
    p = PRESETS["paper"]
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.m = 1.0  # type: ignore[misc]
    assert p.m == 1750.0


def test_with_overrides_returns_a_new_value():
    p = PRESETS["paper"]
    q = p.with_overrides(m=2000.0, lf=1.2)
    assert (q.m, q.lf) == (2000.0, 1.2)
    assert (q.iz, q.lr) == (p.iz, p.lr)
    assert p.m == 1750.0 and p.lf == 1.34
    assert q.to_dict()["m"] == 2000.0
