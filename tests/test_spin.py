"""Through a spin (DESIGN §3.5): on saturating tyres the dynamic model holds while the CG moves,
sideways and backwards, so a spinning car slides rather than rolls along its wheels."""

import math

import numpy as np
import pytest

from postcrash import models
from postcrash.runner import model_takeover
from postcrash.scenario import validate
from postcrash.vehicle import PRESETS

G_PAPER = 9.8  # m/s², the paper vehicle's g


def spun(body, tyres="fiala", duration=6.0, vy0=15.0, wz0=4.0):
    """A car struck to a sideways slide and a spin from (almost) standing, no tractive force."""
    sc = validate({"model": {"name": body, "tyres": tyres}, "vehicle": {"friction": 1.0},
                   "collision": {"vx0": 1e-3, "vy0": vy0, "wz0": wz0}, "duration": duration,
                   "control": {"kind": "none", "preset": "paper-case1-generalized"}}, "t")
    t = model_takeover(sc)
    t.advance(sc.duration)
    return sc, t


@pytest.mark.parametrize("body", ["generalized", "reference_3dof"])
@pytest.mark.parametrize("tyres", ["fiala", "pacejka"])
def test_a_spinning_slide_stays_dynamic_gains_no_energy_and_slides_its_bound(body, tyres):
    sc, t = spun(body, tyres)
    tr, m = t.trajectory(), t.metrics()
    vx, vy, wz = (np.asarray(tr[k]) for k in ("vx", "vy", "wz"))
    p = sc.vehicle.params()
    assert m["status"] == "ok"  # never kinematic: the CG moves faster than min_speed throughout
    assert np.hypot(vx, vy).min() > sc.model.min_speed
    assert vx.min() < 0.0 < vx.max()  # it turns through sideways and backwards
    energy = 0.5 * p.m * (vx**2 + vy**2) + 0.5 * p.iz * wz**2
    assert np.all(np.diff(energy) <= 1e-9 * energy[0])  # no tractive force: no energy gained
    # The tyres cannot decelerate the slide by more than μ·g: it goes at least vy0²/(2μg).
    assert m["peak_lateral_deviation_m"] >= 15.0**2 / (2.0 * 1.0 * G_PAPER)


def test_a_slide_below_min_speed_goes_kinematic():
    _, t = spun("generalized", duration=1.0, vy0=0.8, wz0=0.0)
    assert t.metrics()["status"] == "low_speed"


@pytest.mark.parametrize("tyres", ["fiala", "pacejka"])
def test_the_tyres_oppose_a_patch_moving_backwards_and_sideways(tyres):
    """A car moving backwards and to its left: both axles push it right (against the patches'
    lateral velocity), where tan α's sign would push it further left."""
    p = PRESETS["paper"].with_overrides(friction=1.0).as_tuple()
    model = models.model_id("generalized", tyres)
    fxf, fyf, fxr, fyr, _, _, sliding = models.axle_forces(
        models.TYRE_IDS[tyres], True, -3.0, 2.0, 0.0, 0.0, 1.0, 0.0, p)
    assert fyf < 0.0 and fyr < 0.0 and sliding
    dvx, dvy, dwz = models.dynamic(model, -3.0, 2.0, 0.0, 0.0, 0.0, p)
    assert dvy < 0.0 and math.isfinite(dvx + dwz)


def test_linear_tyres_keep_the_papers_switch_by_vx():
    """The paper's equations divide by vx: a sideways slide at vx ≈ 0 on linear tyres goes
    kinematic, as before."""
    assert not models.moving(models.model_id("generalized"), 0.5, 15.0, 1.0)
    assert models.moving(models.model_id("generalized", "fiala"), 0.5, 15.0, 1.0)
    _, t = spun("generalized", tyres="linear", duration=1.0)
    assert t.metrics()["status"] == "low_speed"


def test_a_spun_car_comes_to_rest_on_its_rolling_resistance():
    """Issue 17's spin: vx0 = 0, vy0 = 15 m/s, wz0 = 4 rad/s, Fiala tyres, no control. It slides
    at least the friction's bound, then rolls out on its wheels' rolling resistance (the paper's
    term −m·fr·(cos d − 1) vanishes straight ahead and let it roll back at 2.8 m/s for ever),
    and comes to rest; its kinetic energy never rises."""
    sc, t = spun("generalized", "fiala", duration=40.0)
    tr = t.trajectory()
    vx, vy, wz = (np.asarray(tr[k]) for k in ("vx", "vy", "wz"))
    p = sc.vehicle.params()
    speed = np.hypot(vx, vy)
    assert t.metrics()["peak_lateral_deviation_m"] >= 15.0**2 / (2.0 * 1.0 * G_PAPER)
    assert speed[-1] < 0.01 and abs(wz[-1]) < 0.01
    energy = 0.5 * p.m * (vx**2 + vy**2) + 0.5 * p.iz * wz**2
    assert np.all(np.diff(energy) <= 1e-9 * energy[0])


def test_over_the_side_impacts_no_run_without_tractive_force_gains_energy():
    """The property over the batch: the first 100 impacts of side_impacts.toml, each a 20 s
    run through its spin, steered straight with no tractive force (an "external" law given
    nothing: ``none`` holds the force that makes up for the drag at the impact's speed): the
    kinetic energy ½m(vx² + vy²) + ½Iz·wz² never rises from one log row to the next, and no
    run goes kinematic while its CG moves faster than min_speed."""
    from postcrash.batch.experiment import load_experiment
    from postcrash.control import ControlSpec
    from postcrash.path import ReferencePath
    from postcrash.runner import model_start
    from postcrash.takeover import Takeover

    from .conftest import REPO

    path = REPO / "scenarios" / "experiments" / "side_impacts.toml"
    experiment = load_experiment(path)
    runs = [r for r in experiment.plan() if r.point.get("control.kind") == "none"][:100]
    spins = 0
    for run in runs:
        _, run_id, data, _ = experiment.item(run)
        sc = validate(data, str(path), base=experiment.base_path.parent)
        t = Takeover(vehicle=sc.vehicle.params(), model=sc.model.name,
                     control=ControlSpec(kind="external"), start=model_start(sc),
                     substep=sc.substep, log_interval=sc.log_interval, duration=sc.duration,
                     reference=ReferencePath.straight(), thresholds=sc.metrics.thresholds(),
                     min_speed=sc.model.min_speed, tyres=sc.model.tyres)
        t.set_input(0.0, -t.initial_force_n)
        t.advance(sc.duration)
        tr, p = t.trajectory(), sc.vehicle.params()
        vx, vy, wz = (np.asarray(tr[k]) for k in ("vx", "vy", "wz"))
        energy = 0.5 * p.m * (vx**2 + vy**2) + 0.5 * p.iz * wz**2
        assert np.all(np.diff(energy) <= 1e-9 * energy[0]), run_id
        kinematic = t.kinematic_from_s
        if kinematic is not None:
            at = int(round(kinematic / sc.log_interval))
            assert math.hypot(vx[at - 1], vy[at - 1]) <= sc.model.min_speed + 0.1, run_id
        spins += abs(wz[0]) > 1.0
    assert spins > 30  # most of them spin
