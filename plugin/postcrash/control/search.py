"""The impact's search (``[control.mpc]`` ``search_s``, DESIGN §3.12): at the mpc's first
update, open-loop manoeuvres held for a moment and then the feedback law, each predicted on the
run's own kernel far enough to see where the law takes the car, the best one driven.

A car spun by an impact is saved or lost in its first few tenths of a second: measured on the
first 200 side impacts, the oracle's first 0.3 s followed by the plain feedback law keeps
impacts within a lane that the law alone, and the mpc, put 8-9 m off (impact 137: the oracle's
spin carried on through a full turn, not stopped facing backwards, which leaves a U-turn wider
than the road). The mpc's horizon (2.5 s, and its judge's 2.5 s tail) does not see that far,
nor does its QP, linearised about the law's path, leave it.

A manoeuvre: a set of wheel brakes at their limits (none, all four, one side, one axle, either
front wheel; without wheel brakes, none), the steering ramped at its rate limit to full left,
straight ahead or full right, held for one of ``search_holds_s``. Every one is predicted at the
rollouts' coarse step (``takeover.ROLLOUT_STEP_S``) over ``search_s``, the law from the end of
its hold; the ``search_exact`` best of them and the law alone again at the run's own sub-step,
as the run will drive them (on a spinning car the coarse step ranks some wrongly). The best is
driven where it beats the law's own peak by ``search_margin_m`` and, by default
(``search_against = "plan"``), the first update's plan then the law (``Planner.update``): its
hold, then the planner from its end (``after_search = "plan"``), or the law for the rest of the
run, as predicted.
"""

from __future__ import annotations

import math

import numpy as np

# (front left, front right, rear left, rear right): each wheel's brake on at its limit, or off.
BRAKE_SETS = ((0, 0, 0, 0), (1, 1, 1, 1), (1, 0, 1, 0), (0, 1, 0, 1), (1, 1, 0, 0),
              (0, 0, 1, 1), (1, 0, 0, 0), (0, 1, 0, 0))
STEER_TARGETS = (-1.0, 0.0, 1.0)  # the steering aimed at, times its limit


def manoeuvres(planner, intervals: tuple[int, ...], steer: float) -> list[np.ndarray]:
    """Each manoeuvre's inputs, interval by interval, in a rollout's units (δ', then B_fl …
    B_rr with wheel brakes, then F, in N), from the steering ``steer``."""
    lim = planner.limits
    rate_limit = lim.max_steer_rate_rad_s
    if not math.isfinite(rate_limit):
        rate_limit = lim.max_steer_rad / planner.dt
    sets = BRAKE_SETS if planner.brakes else BRAKE_SETS[:1]
    out = []
    for brakes in sets:
        for aim in STEER_TARGETS:
            for n in intervals:
                rows = np.zeros((n, planner.n_u))
                d = steer
                for j in range(n):
                    rate = min(max((aim * lim.max_steer_rad - d) / planner.dt, -rate_limit),
                               rate_limit)
                    rows[j, 0] = rate
                    d += rate * planner.dt
                if planner.brakes:
                    front, rear = lim.wheel_brake_n
                    rows[:, 1:5] = np.multiply(brakes, (front, front, rear, rear))
                # Against the brakes no tractive force; otherwise the holding force.
                rows[:, -1] = 0.0 if any(brakes) else planner.hold * 1000.0  # (kN in the QP)
                out.append(rows)
    return out


def search(planner, k: int, state: np.ndarray, cs: np.ndarray,
           steer: float) -> tuple[np.ndarray, float] | None:
    """The manoeuvre to drive from the first update that plans (global sub-step k of the
    rollouts, ``state``, the running state ``cs``, the steering ``steer`` now) and its
    predicted peak, or None where none beats the law."""
    spec, guide = planner.spec, planner.guide
    total = max(1, round(spec.search_s / planner.dt))
    holds = tuple(sorted({min(total, max(1, round(h / planner.dt))) for h in spec.search_holds_s}))
    reach = planner.limits.max_steer_rad / planner.dt
    ranked = sorted(((guide.peak(k, state, cs, steer, rows, reach, total, False), i, rows)
                     for i, rows in enumerate(manoeuvres(planner, holds, steer))),
                    key=lambda c: (c[0], c[1]))
    law = guide.peak(k, state, cs, steer, None, reach, total, True)
    best, best_peak = None, law - spec.search_margin_m
    for _, _, rows in ranked[:spec.search_exact]:
        peak = guide.peak(k, state, cs, steer, rows, reach, total, True)
        if peak < best_peak:
            best, best_peak = rows, peak
    return None if best is None else (best, best_peak)
