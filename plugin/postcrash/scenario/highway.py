"""`[highway]`: the highway-env environment and the wrapper's options.

The schema only: whether ``env`` is a registered highway-env environment, and the frequencies
its config has, are the host's checks (``postcrash.highway.checks``).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field, ValidationInfo, model_validator

from postcrash.scenario.base import Positive, Section

# [highway] keys that are highway-env config keys; an environment gets those its own config has.
HIGHWAY_ENV_KEYS = ("lanes_count", "vehicles_count", "vehicles_density", "simulation_frequency",
                    "policy_frequency", "initial_lane_id")


class HighwaySection(Section):
    """highway-env: the environment (``postcrash run``/``video``) and the wrapper's options.

    ``env`` and the keys of HIGHWAY_ENV_KEYS and ``config`` make the environment; None is the
    environment's own value (for the default ``highway-fast-v0``, postcrash's highway: see
    ``postcrash.highway.env``). The rest are ``CollisionInjection``'s options."""

    env: str = Field(
        "highway-fast-v0", description=(
            "A registered highway-env environment id (default: postcrash's highway on "
            '`highway-fast-v0`).'))
    seed: Annotated[int, Field(ge=0)] = Field(0, description='[-] `reset(seed=...)`: the traffic.')
    lanes_count: Annotated[int, Field(ge=1)] | None = Field(
        None, description="[-] highway-env's `lanes_count` (unset: the environment's own).")
    vehicles_count: Annotated[int, Field(ge=0)] | None = Field(
        None, description="[-] highway-env's `vehicles_count` (unset: the environment's own).")
    vehicles_density: Positive | None = Field(
        None, description="[-] highway-env's `vehicles_density` (unset: the environment's own).")
    simulation_frequency: Annotated[int, Field(ge=1)] | None = Field(
        None, description=(
            "[Hz] highway-env's frame rate; a frame is a video frame (unset: the "
            "environment's own)."))
    policy_frequency: Annotated[int, Field(ge=1)] | None = Field(
        None, description=(
            "[Hz] highway-env's policy rate, a divisor of the frame rate (unset: the "
            "environment's own)."))
    initial_lane_id: Annotated[int, Field(ge=0)] | None = Field(
        None, description=(
            "[-] highway-env's `initial_lane_id`, the ego's lane at reset (unset: the "
            "environment's own)."))
    config: dict[str, Any] = Field(
        {}, description='Any other highway-env config key, passed on as it is.')
    # The wrapper's options: the scene at reset (None: as the environment makes it) ...
    ego_speed: Positive | None = Field(
        None, description=(
            "[m/s] The ego's speed and target speed up to the impact (unset: as the "
            'environment makes it).'))
    ego_clearance_m: Positive | None = Field(
        None, description=(
            '[m] Free lane ahead of the ego at reset (unset: as the environment makes it).'))
    # ... and the recovery.
    action_mode: Literal["heuristic", "agent"] = Field(
        "heuristic", description=(
            "`heuristic`: the environment's own actions, ignored after the impact; `agent`: a"
            ' Box [-1, 1]² of (steering, force) after it.'))
    steer_limit_deg: Positive = Field(
        2.0, description='[deg] Agent mode: the steering at action ±1.')
    force_limit_n: Positive = Field(
        2000.0, description='[N] Agent mode: the force on top of F_i at action ±1.')
    neighbour_radius: Positive = Field(
        100.0, description='[m] Vehicles this close to the ego are watched.')

    @model_validator(mode="before")
    @classmethod
    def _the_envs_frequencies(cls, data: Any, info: ValidationInfo) -> Any:
        """A running environment's frequencies (the validation context's
        ``simulation_frequency``, ``policy_frequency``) are the section's."""
        context = info.context or {}
        if not isinstance(data, dict) or "simulation_frequency" not in context:
            return data
        data = dict(data)
        for key in ("simulation_frequency", "policy_frequency"):
            given = data.setdefault(key, context[key])
            if given != context[key]:
                raise ValueError(f"{key}|{given}|the environment's own, {context[key]} Hz "
                                 "(set it in the environment's config)")
        return data
