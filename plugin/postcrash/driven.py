"""The vehicles postcrash drives in a host, from their impact to their end (DESIGN §3.9), written
once for every host: each one's takeover, what becomes of it at the end of its recovery
(handed back, or held as a wreck), and the run's impacts and records.

A host (SUMO, highway-env, or the two cars of tests/test_host_interface.py) gives postcrash
its vehicles and places what postcrash drives; everything between is here:

- ``DrivenVehicle``: one vehicle postcrash drives. ``settle()`` before each host step hands it
  back or holds it as a wreck at the end of its recovery, through ``hand_back()`` and
  ``hold()``, which a host's subclass extends to tell its simulator.
- ``Crash``: every vehicle postcrash drives in one host, and the ``Scene`` of their contacts.
  ``step()`` advances them through one host step together, ``take_over`` making a host's
  vehicle struck postcrash's; ``summary()`` is the run's impacts in brief.
- ``takeover_for``: a vehicle's ``Takeover`` from the scenario's model, sub-step and window.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable

from postcrash.path import ReferencePath
from postcrash.scene import Driven, HostBody, Scene, impacts_summary
from postcrash.takeover import EgoState, Takeover

# What becomes of a vehicle postcrash drove, at the end of its recovery (DESIGN §3.9).
OUTCOME_HANDED_BACK = "handed_back"  # drivable: the host drives it again
OUTCOME_STOPPED = "stopped_on_road"  # a wreck, held where it came to rest, on the road
OUTCOME_LEFT_ROAD = "left_road"  # held where it came to rest, off the road
OUTCOME_DRIVING = "driving"  # still postcrash's when the simulation ended
STATUS_LEFT_ROAD = "left_road"  # its status once its centre has left the road
# A vehicle not drivable at the end of its recovery is driven on until it is this slow, then
# held as a wreck (its driver, or the multi-collision brake, stops it).
AT_REST_MPS = 10.0 / 3.6

# A host's vehicle struck at time t, from its state after the impact: the DrivenVehicle it is
# from then on.
TakeOver = Callable[[HostBody, float, EgoState], "DrivenVehicle"]


def takeover_for(scenario, start: EgoState, reference: ReferencePath, *, vehicle=None,
                 control=None, thresholds=None) -> Takeover:
    """A vehicle's Takeover from ``start`` along ``reference``, under the scenario's model,
    sub-step, log and window (``vehicle``, ``control``: the scenario's by default)."""
    return Takeover(
        vehicle=vehicle if vehicle is not None else scenario.vehicle.params(),
        model=scenario.model.name,
        control=control if control is not None else scenario.control.spec(), start=start,
        substep=scenario.substep, log_interval=scenario.log_interval,
        duration=scenario.duration, reference=reference,
        thresholds=thresholds if thresholds is not None else scenario.metrics.thresholds(),
        min_speed=scenario.model.min_speed, tyres=scenario.model.tyres)


def drivable_now(takeover: Takeover) -> bool:
    """Past its window, a vehicle driven on is drivable once it is inside the recovery's
    thresholds on its path (a run's ``recovered`` asks that they hold too)."""
    st, th = takeover.state, takeover.thresholds
    e_y, e_psi = takeover.reference.errors([st.x], [st.y], [st.psi])
    return (abs(float(e_y[0])) <= th.lateral_error_m
            and abs(float(e_psi[0])) <= math.radians(th.heading_error_deg)
            and abs(st.wz) <= th.yaw_rate_rad_s and st.vx > 0.0)


class DrivenVehicle:
    """A vehicle postcrash drives from its impact on: its takeover, its body in the scene and
    what becomes of it. A host extends ``hand_back``, ``hold`` and ``off_road`` to tell its
    simulator, and adds its own record to ``metrics``."""

    def __init__(self, vid: str, takeover: Takeover, length: float, width: float, *,
                 handback: bool = True) -> None:
        self.vid, self.takeover, self.length, self.width = vid, takeover, length, width
        self.body = Driven(vid, takeover, length, width)
        self.handback = handback  # handed back (or held) at the end of its recovery
        self.driving = True  # postcrash drives it (not handed back, not held as a wreck)
        self.status: str | None = None  # what the host says of it (left the road, ...)
        self.outcome: str | None = None
        self.active = True  # false once the vehicle, struck again, has a run of its own

    def settle(self) -> None:
        """Before a host step, at the end of its recovery: a drivable vehicle (recovered) is
        handed back to the host; one that is not is driven on until it comes to rest, then
        held there as a wreck (DESIGN §3.9)."""
        if not self.driving or not (self.handback and self.takeover.finished):
            return
        if self._recovered() or drivable_now(self.takeover):
            self.hand_back()
            return
        st = self.takeover.state
        if math.hypot(st.vx, st.vy) <= AT_REST_MPS:
            self.hold()

    def _recovered(self) -> bool:
        """Whether its recovery, over its window, ``recovered``: asked once, at its end."""
        if not hasattr(self, "_recovered_at_end"):
            self._recovered_at_end = bool(self.takeover.metrics()["recovered"])
        return self._recovered_at_end

    def hand_back(self) -> None:
        """The host drives it again (a host's subclass gives it back to its simulator)."""
        self.driving = False
        self.outcome = OUTCOME_HANDED_BACK

    def hold(self) -> None:
        """A wreck, at rest where it is, for the rest of the run (a host's subclass keeps it
        there in its simulator)."""
        self.driving = False
        self.outcome = OUTCOME_LEFT_ROAD if self.off_road() else OUTCOME_STOPPED

    def off_road(self) -> bool:
        """Whether it is off the road now (the host's answer: its road)."""
        return self.status == STATUS_LEFT_ROAD

    def final_outcome(self) -> str:
        """Its outcome, or what it is at the end of the run if it has none yet."""
        return self.outcome or (OUTCOME_LEFT_ROAD if self.status == STATUS_LEFT_ROAD
                                else OUTCOME_DRIVING)

    def wreck(self) -> HostBody:
        """A wreck as the scene sees it: at rest where it is held."""
        st = self.takeover.state
        m, iz = self.takeover.vehicle.m, self.takeover.vehicle.iz
        return HostBody(self.vid, st.x, st.y, st.psi, 0.0, 0.0, 0.0, self.length, self.width,
                        m, iz)

    def metrics(self) -> dict[str, object]:
        """Its recovery's record: the takeover's metrics, its status and outcome."""
        record = self.takeover.metrics()
        if self.status is not None:
            record["status"] = self.status
        record.update({"vehicle": self.vid, "length_m": self.length, "width_m": self.width,
                       "outcome": self.final_outcome()})
        return record

    def vehicle_record(self) -> dict[str, object]:
        """Its entry in the run's ``vehicles``, as one the scene took over."""
        return self.metrics()


class Crash:
    """Every vehicle postcrash drives in one host, and the scene of their contacts: the ego,
    a striker vehicle, and the host's vehicles struck (``struck``, by id)."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.ego: DrivenVehicle | None = None
        self.striker: DrivenVehicle | None = None
        self.struck: dict[str, DrivenVehicle] = {}

    @classmethod
    def for_scenario(cls, scenario) -> Crash:
        """The scenario's ``[contacts]`` at its sub-step, checked every 10 ms."""
        c = scenario.contacts
        return cls(Scene(restitution=c.restitution, friction=c.friction,
                         substep=scenario.substep,
                         check_steps=max(1, round(0.01 / scenario.substep))))

    def vehicles(self) -> list[DrivenVehicle]:
        """Those that drive or hold a vehicle now: the ego, a striker, those struck."""
        return [d for d in (self.ego, self.striker, *self.struck.values())
                if d is not None and d.active]

    def settle(self, vehicles: Iterable[DrivenVehicle] | None = None) -> list[DrivenVehicle]:
        """Before a host step: each vehicle settled (``DrivenVehicle.settle``); those still
        driven."""
        driving = []
        for d in self.vehicles() if vehicles is None else vehicles:
            d.settle()
            if d.driving:
                driving.append(d)
        return driving

    def step(self, now: float, host_dt: float, driving: Iterable[DrivenVehicle],
             hosts: Iterable[HostBody], take_over: TakeOver,
             wrecks: Iterable[DrivenVehicle] = ()) -> None:
        """One host step of ``driving`` from the host's time ``now``, every contact with
        ``hosts`` (the host's vehicles at the step's start) an impact; ``take_over`` makes a
        host's vehicle struck postcrash's; ``wrecks`` are checked against the host's others
        too (struck, they are taken over)."""
        self.scene.driven = {d.vid: d.body for d in driving}
        n = round(host_dt / self.scene.substep)

        def struck(body: HostBody, t: float, state: EgoState) -> Driven:
            run = take_over(body, t, state)
            self.struck[body.vid] = run
            return run.body

        self.scene.step(now, n, hosts, struck, watched=[w.wreck() for w in wrecks])

    def secondary(self, vid: str) -> list[dict[str, object]]:
        """The records of vehicle ``vid``'s impacts after the first."""
        return [r for r in self.scene.records if r["impact"] == "secondary"
                and vid in (r["vehicle_a"], r["vehicle_b"])]

    def summary(self, ego: str) -> dict[str, object]:
        """The run's impacts in brief (``scene.impacts_summary``), each vehicle struck's
        record, and the ego's secondary impacts."""
        record = impacts_summary(self.scene, ego)
        record["vehicles"] = [d.vehicle_record() for d in self.struck.values()]
        record["secondary_collisions"] = len(self.secondary(ego))
        return record
