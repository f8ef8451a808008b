"""SUMO's frame against postcrash's, with real SUMO: pose round trip and steering direction."""

import math

import numpy as np
import pytest

from postcrash.scenario import load_scenario
from postcrash.sumo import host
from postcrash.sumo.frames import from_sumo, to_sumo
from postcrash.sumo.vehicle import EgoRun

from .conftest import write_scenario


def test_conversions_round_trip():
    rng = np.random.default_rng(3)
    for x, y, psi in rng.uniform([-500, -500, -math.pi], [500, 500, math.pi], (200, 3)):
        back = from_sumo(*to_sumo(x, y, psi, 2.25), 2.25)
        assert back == pytest.approx((x, y, psi), abs=1e-9)


@pytest.mark.parametrize(("psi", "angle"), [(0.0, 90.0), (math.pi / 2, 0.0),
                                             (math.pi, 270.0), (-math.pi / 2, 180.0)])
def test_east_is_90_degrees_and_the_front_is_ahead(psi, angle):
    xf, yf, a = to_sumo(10.0, 20.0, psi, 2.0)
    assert a == pytest.approx(angle)
    assert (xf, yf) == pytest.approx((10.0 + 2.0 * math.cos(psi), 20.0 + 2.0 * math.sin(psi)))


@pytest.fixture
def session(tmp_path, side_by_side):
    """A libsumo session on the small network, stepped to 10 s (the state labelled 10 s)."""
    def start(**control):
        lines = "\n".join(f"{k} = {v}" for k, v in control.items())
        path = write_scenario(tmp_path, side_by_side, name="frames", time=10.0,
                              control=lines)
        scenario = load_scenario(path)
        sim = host.start(scenario, tmp_path, ["ego"], str(path))
        for _ in range(101):
            sim.simulationStep()
        return sim, scenario
    sims = []
    yield lambda **c: sims.append(start(**c)) or sims[-1]
    for sim, _ in sims:
        sim.close()


def test_pose_round_trip_through_sumo(session):
    sim, _ = session()
    x0, y0 = sim.vehicle.getPosition("ego")
    sim.vehicle.setSpeedMode("ego", 0)
    sim.vehicle.setLaneChangeMode("ego", 0)
    for dx, dy, psi in [(3.0, 0.7, 0.12), (6.0, 1.1, -0.3), (9.0, -0.4, 0.02)]:
        cg = (x0 + dx - 2.25, y0 + dy, psi)
        xf, yf, angle = to_sumo(*cg, 2.25)
        sim.vehicle.moveToXY("ego", "", -1, xf, yf, angle, keepRoute=2)
        sim.simulationStep()
        x, y = sim.vehicle.getPosition("ego")
        assert math.hypot(x - xf, y - yf) < 1e-3
        assert abs((sim.vehicle.getAngle("ego") - angle + 180.0) % 360.0 - 180.0) < 0.01
        back = from_sumo(x, y, sim.vehicle.getAngle("ego"), 2.25)
        assert math.hypot(back[0] - cg[0], back[1] - cg[1]) < 1e-3


@pytest.mark.parametrize(("k_dir", "sign"), [(1.0, 1.0), (-1.0, -1.0)])
def test_a_left_steer_moves_the_ego_left(session, k_dir, sign):
    # A 0.5° steering pulse over 2 s, no impact: positive steering is to the left.
    sim, scenario = session(k_dir=k_dir, a1_deg=0.5, k1=0.0, tau0=0.0, tau1=2.0, tau2=2.0,
                            tau3=3.0, a_c=0.0, tau_c1=0.0, tau_c2=1.0)
    run = EgoRun(sim, scenario, scenario.collisions()[0], 10.0, scenario.sumo.step)
    lateral = [sim.vehicle.getLateralLanePosition("ego")]
    for _ in range(10):
        run.drive()
        sim.simulationStep()
        lateral.append(sim.vehicle.getLateralLanePosition("ego"))
    moves = sign * np.diff(lateral)
    assert lateral[0] == 0.0
    assert np.all(moves[1:] > 0.0) and sign * lateral[-1] > 0.05
