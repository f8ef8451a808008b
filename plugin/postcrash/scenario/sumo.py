"""`[sumo]`: the SUMO simulation, a ``.sumocfg`` of the user's or a network and routes.

The schema, and that the files it names exist. What they say (the config's options, that a
network is a SUMO network) is the host's to read (``postcrash.sumo.config``): the section's
validator asks it, through the host's registered rules (``postcrash.hosts``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, PrivateAttr, ValidationInfo, field_validator, model_validator

from postcrash import hosts
from postcrash.scenario.base import Positive, Section


class SumoSection(Section):
    """The SUMO simulation: a ``.sumocfg`` of the user's (its network, routes, additional files
    and options; the keys given here override it), or a network and routes of postcrash's
    (DESIGN §7). ``step``, ``begin``, ``end``, ``net_file`` and ``route_files`` are the
    values in effect."""

    config: str | None = Field(
        None, description=(
            'A `.sumocfg` of yours, relative to the scenario file: its network, routes, '
            'additional files and options; the keys given here override it.'))
    network: str | None = Field(
        None, description=(
            "A `.net.xml`, relative to the scenario file (or the config's `net-file`)."))
    routes: str | list[str] | None = Field(
        None, description=(
            "A `.rou.xml`, or a list of them, relative to the scenario file (or the config's "
            '`route-files`).'))
    step_length: Positive | None = Field(
        None, description="[s] SUMO's step; default the config's, or 0.1 without one.")
    lateral_resolution: Positive | None = Field(
        None, description=(
            "[m] The sublane model's resolution, so neighbours see the ego's lateral offset; "
            'default 0.8 without a config.'))
    seed: Annotated[int, Field(ge=0)] | None = Field(
        None, description="[-] SUMO's random seed; default the config's, or 42.")
    scale: Positive | None = Field(
        None, description="[-] SUMO's `--scale`: the routes' traffic times this.")
    end: Positive | None = Field(
        None, description="[s] Simulation end; default the config's, or 3600.")
    args: list[str] = Field(
        [], description=(
            'Further SUMO options, as on its command line (`["--time-to-teleport", "-1"]`).'))
    gui: bool = Field(False, description='Run sumo-gui through TraCI (needs a display).')
    interface: Literal["libsumo", "traci"] = Field(
        "libsumo", description=(
            '`libsumo` (in-process, fast) or `traci` (a socket; what sumo-gui needs).'))
    cg_to_front: Positive | None = Field(
        None, description='[m] CG to front bumper of the struck vehicle; default half its length.')
    neighbour_radius: Positive = Field(
        100.0, description=(
            '[m] Vehicles this close to the ego are watched (gaps, decelerations, contacts).'))
    ssm_range: Positive = Field(
        50.0, description="[m] Range of the struck vehicle's SSM device (TTC).")
    outputs_radius_m: Positive = Field(
        100.0, description=(
            "[m] In a batch, SUMO's FCD holds only the vehicles this close to a vehicle "
            "postcrash drives, from the impact on (`postcrash run` writes every vehicle, "
            "every step)."))
    warmup: Literal["fork", "state", "cold"] = Field(
        "fork", description=(
            "How a batch run reaches its impact. `fork`: the traffic before it is simulated "
            "once a machine per network, routes, options, seed and impact time, and each run "
            "forked from there: the cold run's results, bit for bit. `state`: from SUMO's "
            "saved state, shared across batches, but with the sublane model not the cold "
            "run's results. `cold`: every run from SUMO's start "
            "([SUMO](../sumo.md#warm-up-once)). `postcrash run` always starts from SUMO's "
            "start."))
    warmup_cache: str | None = Field(
        None, description=(
            "A folder of saved states, relative to the scenario file, shared across "
            "batches; default the batch folder's `warmup/`."))
    _effective: dict[str, Any] = PrivateAttr(default_factory=dict)

    @field_validator("warmup_cache")
    @classmethod
    def _folder(cls, value: str | None, info: ValidationInfo) -> str | None:
        if value is None:
            return None
        return str((Path((info.context or {}).get("base", ".")) / value).resolve())

    @field_validator("network", "routes", "config")
    @classmethod
    def _existing(cls, value: str | list[str] | None,
                  info: ValidationInfo) -> str | list[str] | None:
        if value is None:
            return None
        if (info.context or {}).get("attached"):
            raise ValueError(f"|{value!r}|no {info.field_name} here: the simulation "
                             f"postcrash attaches to is running already")
        base = Path((info.context or {}).get("base", "."))
        resolved = [_existing_file(base, p) for p in ([value] if isinstance(value, str)
                                                      else value)]
        return resolved[0] if isinstance(value, str) else resolved

    @model_validator(mode="after")
    def _in_effect(self, info: ValidationInfo) -> SumoSection:
        self._effective.update(hosts.rules("sumo").in_effect(self, info.context or {}))
        return self

        return self

    @property
    def step(self) -> float:
        """s, SUMO's step in effect."""
        return self._effective["step"]

    @property
    def begin(self) -> float | None:
        """s, when the simulation starts (None: attached, already running)."""
        return self._effective["begin"]

    @property
    def end_s(self) -> float | None:
        """s, when the simulation ends (None: when its routes are done)."""
        return self._effective["end"]

    @property
    def net_file(self) -> str | None:
        return self._effective["net_file"]

    @property
    def route_files(self) -> list[str]:
        return self._effective["route_files"]


def _existing_file(base: Path, name: str) -> str:
    full = (base / name).resolve()
    if not full.is_file():
        raise ValueError(f"|{name!r}|an existing file (looked for {full})")
    return str(full)
