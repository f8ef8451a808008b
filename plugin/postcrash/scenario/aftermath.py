"""`[contacts]` and `[metrics]`: what follows the first impact, every later contact (DESIGN
§3.9), and when a run counts as recovered (§4)."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

from postcrash.metrics import Thresholds
from postcrash.scenario.base import NonNegative, Positive, Section
from postcrash.scenario.controller import ControlSection


class ContactsSection(Section):
    """Every contact after the first impact (DESIGN §3.9): found when it happens, resolved by
    impulse and momentum (§3.7's rules), a host's vehicle struck taken over and driven under
    ``control``."""

    enabled: bool = Field(
        True, description=(
            'Every contact after the first impact is an impact; false: later contacts are '
            'only counted (the vehicles pass through).'))
    restitution: Annotated[float, Field(ge=0, le=1)] = Field(
        0.1, description="[-] Coefficient of restitution e along the contact's normal, in [0, 1].")
    friction: NonNegative = Field(0.5, description='[-] Coulomb friction μc between the bodies.')
    control: ControlSection = Field(
        ControlSection(kind="brake"), description=(
            'What drives a host vehicle struck (a `[control]` section): default the multi-'
            'collision `brake`; `none` for a disabled car rolling out.'))


class MetricsSection(Section):
    """`[metrics]`: when a run counts as recovered (DESIGN §4)."""

    lateral_error_m: Positive = Field(0.5, description='[m] Recovered: |e_y| at most this ...')
    heading_error_deg: Positive = Field(2.0, description='[deg] ... |e_ψ| at most this ...')
    yaw_rate_rad_s: Positive = Field(
        0.05, description="[rad/s] ... and the yaw rate relative to the path's at most this ...")
    hold_s: NonNegative = Field(
        2.0, description='[s] ... from some time to the end of the run, held at least this long.')
    allow_truncated: bool = Field(
        False, description=(
            "Run a recovery window the host's end cuts short (SUMO's end, a highway-env "
            "episode's length), marked: `window_s` what ran, status `truncated`, never "
            "recovered. False: such a window is an error before anything runs."))

    def thresholds(self) -> Thresholds:
        return Thresholds(**self.model_dump(exclude={"allow_truncated"}))
