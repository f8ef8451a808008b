"""`[collision]` and `[collision.striker]`: the impact, as the state right after it or from a
striking vehicle (DESIGN §3.7), and in a host when and to which vehicle."""

from __future__ import annotations

import typing
from typing import Annotated, Literal

from pydantic import Field, model_validator

from postcrash import impact
from postcrash.scenario.base import (
    SPEED_LIMIT_MPS,
    YAW_RATE_LIMIT_RAD_S,
    NonNegative,
    Positive,
    Section,
)
from postcrash.scenario.controller import ControlSection


class StrikerSection(Section):
    """A striking vehicle (DESIGN §3.7), in the ego's body frame at the impact: the impact
    then follows from the two vehicles' motion by impulse and momentum."""

    mass: Positive | None = Field(
        None, description=(
            "[kg] The striker's mass; default 1500, a host's striker its own (SUMO's vType "
            '`mass`).'))
    iz: Positive | None = Field(
        None, description="[kg·m²] The striker's yaw inertia; default mass·(length² + width²)/12.")
    length: Positive | None = Field(
        None, description="[m] The striker's length; default 4.5, a host's striker its own.")
    width: Positive | None = Field(
        None, description="[m] The striker's width; default 1.8, a host's striker its own.")
    speed: NonNegative | None = Field(
        None, le=SPEED_LIMIT_MPS, description=(
            "[m/s] The striker's CG speed; needed for a virtual striker, a host's striker its"
            ' own by default.'))
    heading_deg: float = Field(
        -90.0, description=(
            "[deg] The striker's direction of travel, counter-clockwise from the ego's "
            "forward axis: −90 comes from the ego's left."))
    approach_deg: Annotated[float, Field(gt=0.0, lt=180.0)] | None = Field(
        None, description=(
            "[deg] Instead of `heading_deg`, on a side: the striker's direction of travel "
            "from the ego's forward axis toward the face it hits (90: square on; under 90: "
            "moving forward with the ego), so one range draws impacts on either side."))
    wz: float = Field(0.0, description="[rad/s] The striker's yaw rate.")
    face: Literal["left", "right", "front", "rear"] = Field(
        "left", description="The ego's face it hits: `left`, `right`, `front` or `rear`.")
    offset_m: float = Field(
        0.0, description=(
            '[m] Where along that face, from its centre: + forward on a side, + left on the '
            'front or rear.'))
    restitution: Annotated[float, Field(ge=0, le=1)] = Field(
        0.1, description='[-] Coefficient of restitution e along the contact normal, in [0, 1].')
    contact_friction: NonNegative = Field(
        0.5, description='[-] Coulomb friction μc between the two bodies.')
    vehicle: str | None = Field(
        None, description=(
            'A vehicle of the host as the striker (SUMO: its id; highway-env: `left`, `right`'
            ' or `behind`, the nearest one there), driven by postcrash after the impact; '
            'none: a virtual striker, only the ego moves.'))
    control: ControlSection = Field(
        ControlSection(kind="brake"), description=(
            "What drives a host's striker vehicle after the impact (a `[control]` section; "
            'default `brake`).'))

    DEFAULT_MASS: typing.ClassVar[float] = 1500.0
    DEFAULT_LENGTH: typing.ClassVar[float] = 4.5
    DEFAULT_WIDTH: typing.ClassVar[float] = 1.8

    @model_validator(mode="after")
    def _speed_known(self) -> StrikerSection:
        if self.speed is None and self.vehicle is None:
            raise ValueError("speed|missing|the striker's speed (only a host's striker "
                             "vehicle brings its own)")
        if self.approach_deg is not None:
            if "heading_deg" in self.model_fields_set:
                raise ValueError(f"approach_deg|{self.approach_deg}|either approach_deg or "
                                 f"heading_deg, not both")
            if self.face not in ("left", "right"):
                raise ValueError(f"approach_deg|{self.approach_deg}|a side face (left or "
                                 f"right), not face = {self.face!r}")
        return self

    @property
    def heading(self) -> float:
        """The striker's direction of travel in the ego's frame (deg): ``heading_deg``, or
        ``approach_deg`` toward its face (the left face from the left: −approach)."""
        if self.approach_deg is None:
            return self.heading_deg
        return -self.approach_deg if self.face == "left" else self.approach_deg

    def body(self, where: impact.Contact, *, mass: float | None = None,
             length: float | None = None, width: float | None = None,
             speed: float | None = None) -> impact.Body:
        """The striker before the impact, its front bumper at the contact point; a host's
        striker vehicle gives what the section leaves open."""
        mass = self.mass or mass or self.DEFAULT_MASS
        length = self.length or length or self.DEFAULT_LENGTH
        width = self.width or width or self.DEFAULT_WIDTH
        iz = self.iz or mass * (length**2 + width**2) / 12.0
        speed = self.speed if self.speed is not None else speed
        return impact.striker_body(where, mass, iz, length, speed, self.heading, self.wz,
                                   width)

    def strike(self, ego: impact.Body, ego_length: float, ego_width: float,
               **host: float | None) -> impact.Impact:
        """The impact on the ego (its motion before, in its own frame) from this striker."""
        where = impact.contact(self.face, self.offset_m, ego_length, ego_width)
        return impact.solve(ego, self.body(where, **host), where, self.restitution,
                            self.contact_friction)


class CollisionSection(Section):
    """`[collision]` (or each `[[collision]]`): the impact, as the state right after it or
    from a striker (DESIGN §3.7), and in a host when and to which vehicle."""

    vx0: Positive = Field(
        30.0, le=SPEED_LIMIT_MPS, description=(
            "[m/s] Model backend: the ego's speed at the impact (a host's ego brings its "
            'own).'))
    vy0: float = Field(
        0.0, ge=-SPEED_LIMIT_MPS, le=SPEED_LIMIT_MPS, description=(
            '[m/s] Lateral speed after the impact, left positive (or a striker makes the '
            'impact).'))
    wz0: float = Field(
        0.0, ge=-YAW_RATE_LIMIT_RAD_S, le=YAW_RATE_LIMIT_RAD_S,
        description='[rad/s] Yaw rate after the impact, counter-clockwise positive.')
    time: NonNegative = Field(
        0.0, description=(
            "[s] Host backends: the simulation time of the impact (SUMO's clock; highway-env:"
            ' since reset).'))
    vehicle: str = Field("ego", description='Host backends: the id of the vehicle struck (SUMO).')
    enabled: bool = Field(
        True, description='False: the same scenario without the impact, as a baseline.')
    handback: bool = Field(
        True, description='Host backends: the host drives the vehicle again after `duration`.')
    striker: StrikerSection | None = Field(
        None, description=(
            'The impact from a striking vehicle (a `[collision.striker]` section) instead of '
            '`vy0`, `wz0`.'))

    @model_validator(mode="after")
    def _striker_or_state(self) -> CollisionSection:
        if self.striker is not None:
            given = [k for k in ("vy0", "wz0") if k in self.model_fields_set]
            if given:
                raise ValueError(f"{given[0]}|{getattr(self, given[0])} beside "
                                 "collision.striker|either vy0 and wz0 (the state after the "
                                 "impact) or a [collision.striker] (the impact), not both")
        return self
