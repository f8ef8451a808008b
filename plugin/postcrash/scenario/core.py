"""The scenario (DESIGN §5): its top-level keys, its sections, and the checks that take more
than one section (the sub-steps fit the host's step, the log, the control period; a striker
hits the ego's body).

A host's own checks (``postcrash.hosts``) are asked for here, by the backend's name: the
host's step first (a highway-env environment is checked as its frequencies are read), the rest
after the schema's own.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, ValidationInfo, model_validator

from postcrash import hosts, impact
from postcrash.scenario.aftermath import ContactsSection, MetricsSection
from postcrash.scenario.base import Positive, Section
from postcrash.scenario.body import ModelSection, VehicleSection
from postcrash.scenario.collision import CollisionSection
from postcrash.scenario.controller import ControlSection
from postcrash.scenario.highway import HighwaySection
from postcrash.scenario.sumo import SumoSection
from postcrash.stepping import DEFAULT_SUBSTEP_S, check_size, default_substep, whole


class Scenario(Section):
    """A scenario file: its top-level keys and its sections (DESIGN §5). ``load_scenario``
    reads one from TOML; ``attach`` and ``CollisionInjection`` take the same keys as
    keywords."""

    name: str = Field("scenario", description="The run's name (default: the file's stem).")
    backend: Literal["model", "sumo", "highway"] = Field(
        "model", description=(
            "`model` (the paper's set-up: no traffic, path Y = 0), `sumo` or `highway`."))
    duration: Positive = Field(20.0, description='[s] Recovery after the collision.')
    # Not given: a host's default is stepping.default_substep's.
    substep: Positive = Field(
        DEFAULT_SUBSTEP_S, description=(
            '[s] The RK4 step. Not given: 1 ms in the model backend; in a host the longest of'
            ' at most 1 ms that divides its step, the log interval and the control period '
            '(1/1200 s at 15 Hz).'))
    log_interval: Positive = Field(
        0.01, description='[s] Between trajectory rows (a whole number of sub-steps).')
    vehicle: VehicleSection = Field(
        VehicleSection(), description="The vehicle's parameters and actuator limits (`[vehicle]`).")
    model: ModelSection = Field(ModelSection(), description='The body and tyre model (`[model]`).')
    collision: CollisionSection | list[CollisionSection] = Field(
        CollisionSection(), description=(
            'One impact (`[collision]`) or several (`[[collision]]`, one vehicle each).'))
    control: ControlSection = Field(
        ControlSection(preset="paper-case1-generalized"), description=(
            "The recovery controller (`[control]`); default the paper's Case 1 preset."))
    metrics: MetricsSection = Field(
        MetricsSection(), description='The recovery thresholds (`[metrics]`).')
    contacts: ContactsSection = Field(
        ContactsSection(), description='Every later contact (`[contacts]`).')
    sumo: SumoSection | None = Field(
        None, description='The SUMO simulation (`[sumo]`), for `backend = "sumo"`.')
    highway: HighwaySection | None = Field(
        None, description=(
            'The highway-env environment and wrapper options (`[highway]`), for `backend = '
            '"highway"`.'))

    def collisions(self) -> list[CollisionSection]:
        """The enabled impacts."""
        events = self.collision if isinstance(self.collision, list) else [self.collision]
        return [c for c in events if c.enabled]

    @model_validator(mode="after")
    def _steps_fit(self, info: ValidationInfo) -> Scenario:
        context = info.context or {}
        host = hosts.rules(self.backend)
        step = host.step(self, context) if host is not None else None
        if "substep" not in self.model_fields_set and step is not None:
            # The model is frozen: the default is its own, set once here; ``model_fields_set``
            # keeps substep out, so a check against a running host
            # (CollisionInjection.for_scenario) decides it afresh.
            self.__dict__["substep"] = default_substep(*step, self.log_interval,
                                                       self.control.rate_hz)
        if self.substep > self.log_interval:
            raise ValueError(f"substep|{self.substep}|at most log_interval ({self.log_interval})")
        if not whole(self.log_interval, self.substep):
            raise ValueError(f"log_interval|{self.log_interval}|a whole number of substeps "
                             f"({self.substep} s)")
        if not whole(self.duration, self.log_interval):
            raise ValueError(f"duration|{self.duration}|a whole number of log intervals "
                             f"({self.log_interval} s)")
        check_size(self.duration, self.log_interval, self.substep)
        if not whole(1.0 / self.control.rate_hz, self.substep):
            raise ValueError(f"control.rate_hz|{self.control.rate_hz}|an update period "
                             f"(1 / rate_hz) of a whole number of substeps ({self.substep} s)")
        if self.control.kind == "tuned" and not whole(self.duration,
                                                       self.control.tune_substep):
            raise ValueError(f"control.tune_substep|{self.control.tune_substep}|a step that "
                             f"divides duration ({self.duration} s)")
        for i, event in enumerate(self.collisions()):
            if event.striker is not None:
                key = "collision" if not isinstance(self.collision, list) else f"collision[{i}]"
                self._check_striker(event, f"{key}.striker")
        if host is not None:
            host.check(self, context)
        return self

    def _check_striker(self, event: CollisionSection, key: str) -> None:
        """The contact point on the ego's face; in the model backend, that the striker
        approaches (a host's ego brings its own motion, checked at the impact)."""
        striker = event.striker
        length, width = self.vehicle.dimensions()
        half = 0.5 * (length if striker.face in ("left", "right") else width)
        if abs(striker.offset_m) > half:
            raise ValueError(f"{key}.offset_m|{striker.offset_m}|a point on the ego's "
                             f"{striker.face} face, within ±{half:g} m of its centre")
        if self.backend != "model":
            return
        if striker.vehicle is not None:
            raise ValueError(f"{key}.vehicle|{striker.vehicle!r}|no striker vehicle in the "
                             "model backend (it has no traffic): a sumo or highway backend")
        try:
            model_impact(self, event)
        except impact.NoApproach as e:
            raise ValueError(f"{key}|{striker.speed} m/s at heading_deg {striker.heading} "
                             f"on the {striker.face} face|a striker that approaches the "
                             f"ego: {e}") from None


def model_impact(scenario: Scenario, event: CollisionSection) -> impact.Impact:
    """The model backend's impact from a striker: the ego at collision.vx0 straight ahead,
    not turning (DESIGN §3.7)."""
    params = scenario.vehicle.params()
    ego = impact.Body(params.m, params.iz, 0.0, 0.0, event.vx0, 0.0, 0.0)
    return event.striker.strike(ego, *scenario.vehicle.dimensions())
