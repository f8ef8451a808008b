"""The highway-env host's checks of a scenario (``postcrash.hosts``): ``[highway] env`` is a
registered highway-env environment with one controlled vehicle, and the sub-step, the impact
and the recovery fit its frames and policy steps.

Each check raises ``ValueError("key|value|expected")``, which the scenario's validation turns
into the error a user sees.
"""

from __future__ import annotations

from postcrash.highway import making
from postcrash.hosts import HostRules
from postcrash.scenario import HighwaySection, Scenario
from postcrash.stepping import fitting_hint, whole, whole_or_zero


def frequencies(scenario: Scenario, context: dict) -> tuple[int, int]:
    """(simulation, policy) frequency in Hz of the environment: the running one's (the
    section has them from the validation's context), else that of the environment the
    section makes (``highway.env`` checked first)."""
    hw = scenario.highway or HighwaySection()
    if "simulation_frequency" in context:
        return hw.simulation_frequency, hw.policy_frequency
    problem = making.env_problem(hw.env)
    if problem is not None:
        raise ValueError(f"highway.env|{hw.env!r}|{problem}")
    config = making.config_in_effect(hw)
    if making.several_egos(config):
        raise ValueError(f"highway.env|{hw.env!r}|an environment with one controlled "
                         "vehicle (the wrapper takes over one ego)")
    return int(config["simulation_frequency"]), int(config["policy_frequency"])


def host_step(scenario: Scenario, context: dict) -> tuple[float, str]:
    """A frame, the step a sub-step must divide, and what it is."""
    frequency = frequencies(scenario, context)[0]
    return 1.0 / frequency, f"a {frequency} Hz frame (1/{frequency} s)"


def check(scenario: Scenario, context: dict) -> None:
    """One impact, on a frame; sub-steps that fit a frame; a recovery that ends on a policy
    step."""
    frequency, policy = frequencies(scenario, context)
    hw = scenario.highway or HighwaySection()
    collision = scenario.collision
    if isinstance(collision, list):
        raise ValueError("collision|a list|one impact: highway-env has one ego")
    frame = 1.0 / frequency
    if not whole(frame, scenario.substep):
        own = "" if hw.simulation_frequency is not None else f" ({hw.env}'s own)"
        hint = fitting_hint(frame, scenario.log_interval, scenario.control.rate_hz)
        raise ValueError(
            f"highway.simulation_frequency|{frequency}{own}|a frame (1 / frequency) of a "
            f"whole number of substeps (substep = {scenario.substep}; at {frequency} Hz "
            f"{hint} would do, as would no substep)")
    if not whole_or_zero(collision.time, frame):
        raise ValueError(f"collision.time|{collision.time}|a whole number of frames "
                         f"({frame:g} s)")
    if frequency % policy:
        raise ValueError(f"highway.policy_frequency|{policy}|a divisor of "
                         f"simulation_frequency ({frequency})")
    # The episode ends with the recovery, at the end of a policy step.
    if not whole(collision.time + scenario.duration, 1.0 / policy):
        raise ValueError(f"duration|{scenario.duration}|a recovery that ends on a policy step: "
                         f"collision.time + duration ({collision.time} + "
                         f"{scenario.duration} s) a whole number of 1 / policy_frequency "
                         f"({1.0 / policy:g} s)")


RULES = HostRules(step=host_step, check=check)
