"""The sub-step rule (DESIGN §3.5): which RK4 sub-step a run takes, and what must be a whole
number of it.

Where ``substep`` is not given a host's step decides it: the longest sub-step of at most 1 ms
that divides the step, the log interval and the controller's period exactly. A run's size is
bounded too: its sub-steps (MAX_SUBSTEPS) and its log (half this machine's memory). The
scenario's validation (``postcrash.scenario.core``) and each host's checks use these.
"""

from __future__ import annotations

import math
import os
from fractions import Fraction

DEFAULT_SUBSTEP_S = 0.001  # s: the model backend's RK4 step, the longest a host's default takes
# A host's default sub-step is no shorter than this (ten times the RK4 work of 1 ms); where
# none fits, the error names what to change.
MIN_DEFAULT_SUBSTEP_S = 1e-4
_STEP_DENOMINATOR = 10**6  # steps and intervals are read as fractions of at most 1/10**6 s

# A run longer than this many RK4 sub-steps is a mistake (20 s at 1e-9 s, say): refused.
MAX_SUBSTEPS = 1e9
SUBSTEPS_A_SECOND = 7e6  # one run's RK4 sub-steps a second on one core (measured, 2026-12)

# A run's log and the trajectory and metrics made from it: about 30 float64 columns a row.
_LOG_BYTES_A_ROW = 30 * 8
_MEMORY_SHARE = 0.5


def _physical_memory() -> float:
    return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))


def fitting_substep(step: float, *intervals: float) -> float | None:
    """The longest sub-step of at most DEFAULT_SUBSTEP_S of which ``step`` and each of
    ``intervals`` are whole numbers; None if none of at least MIN_DEFAULT_SUBSTEP_S is.

    Exact: the sub-steps that divide them all are their greatest common divisor over whole
    numbers, so the longest of at most 1 ms is that divisor over the least whole number that
    brings it to 1 ms or less (0.1 s and 0.01 s: 0.01 s / 10, the float 0.001; 1/15 s and
    0.01 s: 1/300 s / 4 = 1/1200 s)."""
    common: Fraction | None = None
    for value in (step, *intervals):
        exact = _exact(value)
        if not math.isclose(float(exact), value, rel_tol=1e-9, abs_tol=1e-12):
            return None
        common = exact if common is None else _common_divisor(common, exact)
    substep = common / math.ceil(common / _exact(DEFAULT_SUBSTEP_S))
    return float(substep) if substep >= _exact(MIN_DEFAULT_SUBSTEP_S) else None


def _exact(value: float) -> Fraction:
    """The fraction a step or interval stands for (0.1: 1/10, not the float's binary value)."""
    return Fraction(value).limit_denominator(_STEP_DENOMINATOR)


def _common_divisor(a: Fraction, b: Fraction) -> Fraction:
    """The greatest d of which a and b are whole multiples."""
    return Fraction(math.gcd(a.numerator * b.denominator, b.numerator * a.denominator),
                    a.denominator * b.denominator)


def whole_or_zero(interval: float, step: float) -> bool:
    """Whether ``interval`` is zero or a whole number of ``step``."""
    return interval == 0.0 or whole(interval, step)


def whole(interval: float, step: float) -> bool:
    """Whether ``interval`` is a whole number (at least one) of ``step``."""
    n = round(interval / step)
    return n >= 1 and math.isclose(n * step, interval, rel_tol=1e-9, abs_tol=1e-12)


def fitting_hint(step: float, log_interval: float, rate_hz: float) -> str:
    """The default sub-step at a host step, for an error about a given one."""
    substep = fitting_substep(step, log_interval, 1.0 / rate_hz)
    if substep is None:
        return "a substep that divides it"
    per_second = round(1.0 / substep)
    unit = per_second != 1000 and math.isclose(per_second * substep, 1.0, rel_tol=1e-12)
    return f"substep = {substep!r}" + (f" (1/{per_second} s)" if unit else "")


def default_substep(step: float, what: str, log_interval: float, rate_hz: float) -> float:
    """The sub-step a host's ``step`` (``what`` it is, for an error) gives a run that names
    none: the longest of at most 1 ms that divides the step and everything else that must be
    a whole number of sub-steps, the log interval and the control's update period.

    At 15 Hz that is 1/1200 s, not 1/1005 s (the longest that divides the frame alone): 0.01 s
    of log interval would be 10.05 of those, and a 100 Hz update 10.05 too. Rounding the
    update period to 10 sub-steps instead would run the controller at 100.5 Hz, not at the
    rate the scenario says, and its log off the 0.01 s grid; 1/1200 s keeps both exact for 19 %
    more RK4 steps. Wherever 1 ms fits (every SUMO step of whole milliseconds, 5 and 10 Hz
    frames) it is the float 0.001 exactly.

    Raises:
        ValueError: ``"key|value|expected"``, the scenario's key that keeps any from fitting.
    """
    substep = fitting_substep(step, log_interval, 1.0 / rate_hz)
    if substep is not None:
        return substep
    if fitting_substep(step) is None:
        raise ValueError(f"substep|not given|a substep given: none from "
                         f"{MIN_DEFAULT_SUBSTEP_S:g} to {DEFAULT_SUBSTEP_S:g} s "
                         f"divides {what}")
    if fitting_substep(step, log_interval) is None:
        raise ValueError(f"log_interval|{log_interval}|an interval that a "
                         f"sub-step of {MIN_DEFAULT_SUBSTEP_S:g} to "
                         f"{DEFAULT_SUBSTEP_S:g} s divides with {what} (or a "
                         "substep that divides both)")
    raise ValueError(f"control.rate_hz|{rate_hz}|an update period "
                     f"(1 / rate_hz) that a sub-step of {MIN_DEFAULT_SUBSTEP_S:g} to "
                     f"{DEFAULT_SUBSTEP_S:g} s divides with {what} and log_interval "
                     f"({log_interval} s) (or a substep that divides all three)")


def check_size(duration: float, log_interval: float, substep: float) -> None:
    """That a run's log fits in memory and its sub-steps are at most MAX_SUBSTEPS.

    Raises:
        ValueError: ``"key|value|expected"``.
    """
    log_bytes = (duration / log_interval + 1.0) * _LOG_BYTES_A_ROW
    if log_bytes > _MEMORY_SHARE * _physical_memory():
        raise ValueError(f"duration|{duration}|a run whose log fits in memory: "
                         f"{duration / log_interval:.3g} rows of "
                         f"{log_interval} s take {log_bytes / 2**30:.3g} GiB, this "
                         f"machine has {_physical_memory() / 2**30:.3g} GiB (a shorter "
                         "duration or a longer log_interval)")
    steps = duration / substep
    if steps > MAX_SUBSTEPS:
        raise ValueError(f"substep|{substep}|a run of at most {MAX_SUBSTEPS:.0e} "
                         f"sub-steps: duration {duration} s at substep {substep} "
                         f"s is {steps:.3g}, about {steps / SUBSTEPS_A_SECOND / 60:.3g} min "
                         f"of RK4 at {SUBSTEPS_A_SECOND:.0e} sub-steps a second (a "
                         f"substep of at least {duration / MAX_SUBSTEPS:.2g} s)")
