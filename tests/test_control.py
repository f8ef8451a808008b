import math

import numpy as np
import pytest

from postcrash import control
from postcrash.control import PRESETS, RecoveryLaw, heuristic, law, pulse
from postcrash.vehicle import PRESETS as VEHICLES

K_D = VEHICLES["paper"].k_d
VX0 = 30.0
F_I = K_D * VX0**2 / 2.0  # DESIGN §3.2

# Table 2 of the paper: (K1, A_c [N], K_dir, tau1 [s]); A1 = 0.175 (degrees), tau0 = 1,
# tau2 = 10, tau3 = 11, tau_c1 = 5.443, tau_c2 = 10 in every case.
TABLE_2 = {
    "paper-case1-generalized": (-1.91, 900.0, -0.2, 3.0),
    "paper-case1-reference": (-1.818, 1500.0, -0.2, 3.0),
    "paper-case2-generalized": (-1.4665, 900.0, -0.5, 5.195),
    "paper-case2-reference": (-1.353, 1550.0, -0.5, 5.195),
}


def before(t: float) -> float:
    return math.nextafter(t, -math.inf)


@pytest.mark.parametrize("name", sorted(TABLE_2))
def test_presets_are_table_2(name):
    k1, a_c, k_dir, tau1 = TABLE_2[name]
    c = PRESETS[name]
    assert c.kind == "heuristic"
    assert (c.a1_deg, c.k1, c.a_c, c.k_dir) == (0.175, k1, a_c, k_dir)
    assert (c.tau0, c.tau1, c.tau2, c.tau3) == (1.0, tau1, 10.0, 11.0)
    assert (c.tau_c1, c.tau_c2) == (5.443, 10.0)
    assert c.f_i is None


def test_pulse_at_its_edges():
    assert pulse(0.999, 3.0, 1.0, 3.0) == 0.0
    assert pulse(1.0, 3.0, 1.0, 3.0) == 0.0  # sin 0: inside, but zero
    assert pulse(2.0, 3.0, 1.0, 3.0) == 3.0  # the crest at the middle
    assert pulse(1.5, 3.0, 1.0, 3.0) == pytest.approx(3.0 * math.sin(math.pi / 4), rel=1e-14)
    assert pulse(2.5, -3.0, 1.0, 3.0) == pytest.approx(-3.0 * math.sin(3 * math.pi / 4),
                                                       rel=1e-14)
    just_inside = pulse(before(3.0), 3.0, 1.0, 3.0)
    assert 0.0 < just_inside < 1e-14
    assert pulse(3.0, 3.0, 1.0, 3.0) == 0.0  # the window is [t0, t1)
    assert pulse(4.0, 3.0, 1.0, 3.0) == 0.0
    assert pulse(math.nextafter(1.0, 2.0), 3.0, 1.0, 3.0) > 0.0


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_steering_of_each_preset(name):
    p = PRESETS[name]
    c = p.as_array(K_D, VX0)
    a1, k_dir = p.a1_deg, p.k_dir
    # before tau0 and at its edge
    assert law(0.0, c) == (0.0, F_I)
    assert law(before(p.tau0), c)[0] == 0.0
    assert law(p.tau0, c)[0] == 0.0
    # inside, near the start: the sign of K_dir·A1
    assert np.sign(law(p.tau0 + 1e-3, c)[0]) == np.sign(k_dir * a1)
    # middle of [tau0, tau1): K_dir·A1 degrees, in radians
    mid1 = 0.5 * (p.tau0 + p.tau1)
    assert law(mid1, c)[0] == pytest.approx(math.radians(k_dir * a1), rel=1e-12)
    # a quarter in
    quarter = p.tau0 + 0.25 * (p.tau1 - p.tau0)
    assert law(quarter, c)[0] == pytest.approx(
        math.radians(k_dir * a1 * math.sin(math.pi / 4)), rel=1e-12)
    # just below tau1 still inside (tiny, same sign); tau1 itself outside
    last = law(before(p.tau1), c)[0]
    assert last != 0.0 and np.sign(last) == np.sign(k_dir * a1)
    assert abs(last) < 1e-12
    assert law(p.tau1, c)[0] == 0.0
    # between the windows
    assert law(0.5 * (p.tau1 + p.tau2), c)[0] == 0.0
    # middle of [tau2, tau3): A2 = K1·A1 (DESIGN §3.2), positive window (not eq. 15's)
    mid2 = 0.5 * (p.tau2 + p.tau3)
    assert law(mid2, c)[0] == pytest.approx(math.radians(k_dir * p.k1 * a1), rel=1e-12)
    assert np.sign(law(mid2, c)[0]) == np.sign(k_dir * p.k1 * a1)
    assert law(p.tau3, c)[0] == 0.0
    assert law(p.tau3 + 5.0, c)[0] == 0.0


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_force_of_each_preset(name):
    p = PRESETS[name]
    c = p.as_array(K_D, VX0)
    assert c[control.F_I] == F_I == 441.0
    for t in (0.0, 2.0, before(p.tau_c1), p.tau_c1, p.tau_c2, 10.5, 25.0):
        assert law(t, c)[1] == F_I
    mid = 0.5 * (p.tau_c1 + p.tau_c2)
    assert law(mid, c)[1] == pytest.approx(F_I + p.a_c, rel=1e-12)
    assert law(before(p.tau_c2), c)[1] > F_I
    quarter = p.tau_c1 + 0.25 * (p.tau_c2 - p.tau_c1)
    assert law(quarter, c)[1] == pytest.approx(F_I + p.a_c * math.sin(math.pi / 4), rel=1e-12)


def test_law_accepts_a_tuple():
    p = PRESETS["paper-case2-reference"]
    c = p.as_array(K_D, VX0)
    for t in (0.5, 2.0, 7.0, 10.5):
        assert law(t, tuple(float(v) for v in c)) == law(t, c)


def test_overlapping_windows_add():
    p = RecoveryLaw(k_dir=2.0, a1_deg=3.0, k1=0.5, tau0=0.0, tau1=2.0, tau2=1.0, tau3=3.0,
                    a_c=100.0, tau_c1=0.0, tau_c2=4.0, f_i=50.0)
    c = p.as_array(K_D, VX0)
    t = 1.5
    steer_deg = 2.0 * (3.0 * math.sin(math.pi * 1.5 / 2.0) + 1.5 * math.sin(math.pi * 0.5 / 2.0))
    steer, force = law(t, c)
    assert steer == pytest.approx(math.radians(steer_deg), rel=1e-12)
    assert force == pytest.approx(50.0 + 100.0 * math.sin(math.pi * 1.5 / 4.0), rel=1e-12)


def test_initial_force_override():
    p = PRESETS["paper-case1-generalized"].with_overrides(f_i=-250.0)
    assert p.initial_force(K_D, VX0) == -250.0
    c = p.as_array(K_D, VX0)
    assert c[control.F_I] == -250.0
    assert law(0.0, c)[1] == -250.0
    assert law(0.5 * (p.tau_c1 + p.tau_c2), c)[1] == pytest.approx(-250.0 + p.a_c, rel=1e-12)
    # zero is an override too, not "unset"
    assert PRESETS["paper-case1-generalized"].with_overrides(f_i=0.0).initial_force(K_D, VX0) == 0.0


def test_default_initial_force_depends_on_vx0_and_drag():
    p = PRESETS["paper-case1-generalized"]
    assert p.initial_force(0.5, 20.0) == 0.5 * 0.5 * 400.0
    assert p.as_array(0.5, 20.0)[control.F_I] == 100.0


def test_kind_none_gives_no_steer_and_the_initial_force():
    p = PRESETS["paper-case1-generalized"].with_overrides(kind="none")
    c = p.as_array(K_D, VX0)
    assert c[control.KIND] == control.NONE
    for t in (0.0, 2.0, 7.0, 10.5, 30.0):
        assert law(t, c) == (0.0, F_I)
    c2 = p.with_overrides(f_i=123.0).as_array(K_D, VX0)
    assert law(7.0, c2) == (0.0, 123.0)


def test_control_array_layout():
    p = RecoveryLaw(kind="heuristic", k_dir=1.0, a1_deg=2.0, k1=3.0, tau0=4.0, tau1=5.0, tau2=6.0,
                    tau3=7.0, a_c=8.0, tau_c1=9.0, tau_c2=10.0, f_i=11.0)
    c = p.as_array(K_D, VX0)
    assert c.shape == (control.N_CONTROL,) and c.dtype == np.float64
    assert c[control.KIND] == control.HEURISTIC
    names = ("K_DIR", "A1_DEG", "K1", "TAU0", "TAU1", "TAU2", "TAU3", "A_C", "TAU_C1", "TAU_C2")
    for value, name in enumerate(names, start=1):
        assert c[getattr(heuristic, name)] == float(value), name
    assert c[control.F_I] == 11.0
