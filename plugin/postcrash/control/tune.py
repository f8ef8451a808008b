"""``control.kind = "tuned"`` (DESIGN §3.8): the paper's law in Table 2's form, its parameters
optimised at the impact for the measured post-impact state, on the run's own model (or
``control.design_model``: a law tuned on one model, run on another). What the paper did by hand
for its two cases, done for every impact.

The search is scipy's differential evolution. Each generation is one call of the compiled
batch kernel on the whole population, at the coarse sub-step ``tune_substep``, and one
compiled pass over the logs for the costs; the real run then takes the law at the scenario's
sub-step. The starting law is in the first population and is the answer unless something
strictly better is found, so a tuned law is never worse than its start (by the cost below).

Cost of a run, in seconds, with thresholds tightened by ``MARGIN`` (a law found at 10 ms must
still recover at 1 ms): the time to recovery if it recovers (DESIGN §4), else the duration plus
the worst normalised error (|e_y|, |e_ψ|, |wz| over their thresholds) of the final hold
stretch; plus ``ERROR_WEIGHT`` times the run's mean normalised error, which ranks runs that
recover at the same time and leads the search towards recovery from runs that do not.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
from numba import njit
from scipy.optimize import differential_evolution
from scipy.stats import qmc

from postcrash import integrate
from postcrash.control import ControlSpec, RecoveryLaw, pack
from postcrash.control import heuristic as H
from postcrash.metrics import Thresholds
from postcrash.models import model_id
from postcrash.path import ReferencePath
from postcrash.track import wrap
from postcrash.vehicle import VehicleParams

if TYPE_CHECKING:
    from postcrash.state import EgoState

MARGIN = 0.9  # the search's thresholds are the scenario's times this
ERROR_WEIGHT = 0.02  # s of cost per unit of mean normalised error
DIVERGED_COST = 10.0  # times the duration: a law whose run blows up
_TIME_SLACK = 1e-9  # as metrics: float slack for k·h times

# Search space (the law's fields from it: ``_decode``). Times as a start and durations keep
# τ0 < τ1 ≤ τ2 < τ3 ≤ duration and τc1 < τc2 by construction; the durations are fractions of
# the run's duration. A steering amplitude is K_dir·A1 in degrees (the law's unit).
AMP, K1, TAU0, D1, GAP, D2, A_C, TAU_C1, DC = range(9)
_BOUNDS = (
    (-2.0, 2.0),  # deg, K_dir·A1: the first pulse; the second is K1 times it
    (-4.0, 4.0),  # K1
    (0.0, 0.2),  # τ0 / duration
    (0.02, 0.4),  # (τ1 − τ0) / duration
    (0.0, 0.4),  # (τ2 − τ1) / duration
    (0.02, 0.4),  # (τ3 − τ2) / duration; the three shrink together to end by the duration
    (-2000.0, 2000.0),  # N, A_c
    (0.0, 0.8),  # τc1 / duration
    (0.02, 1.0),  # (τc2 − τc1) / (duration − τc1)
)
# Population size from the budget: sqrt(budget / 4), within these (1600 runs: 20 candidates,
# 80 generations). Measured over the impact envelope at 30 m/s, a small population that
# evolves longer, with a high crossover rate, finds faster recoveries than the usual 10 · 9.
_MIN_POP, _MAX_POP = 8, 40
_MIN_DE_POP = 5  # fewer candidates than this is no search: the start is the answer
RECOMBINATION = 0.9


@dataclass(frozen=True)
class Tuning:
    """The result of a search: ``spec`` is the input spec with kind "heuristic" and the law."""

    spec: ControlSpec
    law: RecoveryLaw
    cost_start: float  # s, of the starting law (spec.law)
    cost: float  # s, of the tuned law
    evaluations: int  # model runs evaluated
    wall_s: float
    history: tuple[float, ...]  # best cost after each generation (the first: the initial one);
    # empty when the budget leaves no population to evolve

    @property
    def generations(self) -> int:
        return len(self.history)

    def record(self) -> dict:
        """The search for ``tune.json``: costs in s, the budget and seed, the laws."""
        spec = self.spec
        return {"cost_start_s": self.cost_start, "cost_s": self.cost,
                "evaluations": self.evaluations, "budget": spec.tune_budget,
                "seed": spec.tune_seed, "substep": spec.tune_substep, "wall_s": self.wall_s,
                "generations": self.generations, "history": list(self.history),
                "law": self.law.to_dict()}


def control_toml(tuning: Tuning, scenario: str) -> str:
    """A scenario's ``[control]`` table that runs the tuned law: every field of the law, written
    so that TOML reads back the same floats, bit for bit (``repr`` is the shortest exact form)."""
    law, spec = tuning.law, tuning.spec
    lines = [f"# The law postcrash tune found for {scenario} (seed {spec.tune_seed}, "
             f"{tuning.evaluations} runs at {spec.tune_substep:g} s):",
             f"# cost {tuning.cost_start:.3f} s from the starting law, {tuning.cost:.3f} s tuned "
             "(the time to recovery below the duration).",
             "[control]", 'kind = "heuristic"']
    lines += [f"{name} = {float(getattr(law, name))!r}" for name in _FIELDS]
    if law.f_i is not None:
        lines.append(f"f_i = {float(law.f_i)!r}")
    # What else the heuristic kind reads: the curvature feedforward, on a curved path.
    lines += [f"feedforward = {'true' if spec.feedforward else 'false'}",
              f"rate_hz = {float(spec.rate_hz)!r}"]
    return "\n".join(lines) + "\n"


@njit(cache=True, nogil=True)
def _costs(out, lateral_m, heading_rad, yaw_rad_s, hold_s, duration, weight, costs):
    """The cost of each run (a row of the kernel's log ``out``) on the path Y = 0."""
    n_runs, n = out.shape[0], out.shape[1]
    for r in range(n_runs):
        last_outside = -1
        total = 0.0
        for k in range(n):
            e_y = abs(out[r, k, integrate.Y]) / lateral_m
            e_psi = abs(wrap(out[r, k, integrate.PSI])) / heading_rad
            e_wz = abs(out[r, k, integrate.WZ]) / yaw_rad_s
            if e_y > 1.0 or e_psi > 1.0 or e_wz > 1.0:
                last_outside = k
            total += e_y + e_psi + e_wz
        t_end = out[r, n - 1, integrate.T]
        first_inside = last_outside + 1
        if first_inside < n and t_end - out[r, first_inside, integrate.T] >= hold_s - _TIME_SLACK:
            cost = out[r, first_inside, integrate.T]
        else:
            worst = 0.0
            for k in range(n - 1, -1, -1):
                if out[r, k, integrate.T] < t_end - hold_s - _TIME_SLACK:
                    break
                e_y = abs(out[r, k, integrate.Y]) / lateral_m
                e_psi = abs(wrap(out[r, k, integrate.PSI])) / heading_rad
                e_wz = abs(out[r, k, integrate.WZ]) / yaw_rad_s
                worst = max(worst, e_y, e_psi, e_wz)
            cost = duration + worst
        # Non-finite errors cost most (the kernel's low-speed rule keeps a run finite).
        costs[r] = cost + weight * total / n if math.isfinite(total) else math.inf


def _k_dir(start: RecoveryLaw) -> float:
    """The tuned law keeps the start's K_dir (Table 2's form) and tunes A1 through K_dir·A1."""
    return start.k_dir if start.k_dir != 0.0 else 1.0


def _decode(x: np.ndarray, duration: float, k_dir: float) -> np.ndarray:
    """Search points (S, 9) → the law's fields (S, 10): K_dir, A1, K1, τ0..τ3, A_c, τc1, τc2."""
    x = np.atleast_2d(x)
    tau0 = x[:, TAU0] * duration
    spans = x[:, [D1, GAP, D2]] * duration
    room = duration - tau0
    shrink = np.minimum(1.0, room / spans.sum(axis=1))
    spans *= shrink[:, None]
    tau1 = tau0 + spans[:, 0]
    tau2 = tau1 + spans[:, 1]
    tau3 = np.minimum(tau2 + spans[:, 2], duration)
    tau_c1 = x[:, TAU_C1] * duration
    tau_c2 = tau_c1 + x[:, DC] * (duration - tau_c1)
    return np.column_stack([np.full(len(x), k_dir), x[:, AMP] / k_dir, x[:, K1], tau0, tau1,
                            tau2, tau3, x[:, A_C], tau_c1, tau_c2])


_FIELDS = ("k_dir", "a1_deg", "k1", "tau0", "tau1", "tau2", "tau3", "a_c", "tau_c1", "tau_c2")
_SLOTS = [H.K_DIR, H.A1_DEG, H.K1, H.TAU0, H.TAU1, H.TAU2, H.TAU3, H.A_C, H.TAU_C1, H.TAU_C2]


def _encode(law: RecoveryLaw, duration: float) -> np.ndarray:
    """The search point nearest to ``law`` (inside the bounds)."""
    tau3 = min(law.tau3, duration)
    tau_c1 = min(law.tau_c1, duration)
    x = np.array([law.k_dir * law.a1_deg, law.k1, law.tau0 / duration,
                  (law.tau1 - law.tau0) / duration, (law.tau2 - law.tau1) / duration,
                  (tau3 - law.tau2) / duration, law.a_c, tau_c1 / duration,
                  (min(law.tau_c2, duration) - tau_c1) / max(duration - tau_c1, 1e-9)])
    lo, hi = np.array(_BOUNDS).T
    return np.clip(x, lo, hi)


def _law_of(fields: np.ndarray, start: RecoveryLaw) -> RecoveryLaw:
    return start.with_overrides(kind="heuristic",
                                **{k: float(v) for k, v in zip(_FIELDS, fields, strict=True)})


def _population_size(budget: int) -> int:
    return int(np.clip(round(math.sqrt(budget / 4.0)), _MIN_POP, _MAX_POP))


class _Runs:
    """The model runs of a search: a population's laws → their costs, one kernel call."""

    def __init__(self, spec: ControlSpec, vehicle: VehicleParams, model: str, start: EgoState,
                 duration: float, thresholds: Thresholds, min_speed: float,
                 tyres: str = "linear") -> None:
        h = spec.tune_substep
        self.steps = round(duration / h)
        self.h = h
        # A row every sub-step: at the default 10 ms, the real run's own log interval, so a
        # time to recovery is read at the same instants.
        self.per_log = 1
        path = ReferencePath.straight()
        base = replace(spec, kind="heuristic", law=spec.law.with_overrides(kind="heuristic"))
        self.record, self.cstate = pack(base, vehicle=vehicle, model=model, vx0=start.vx,
                                        substep=h, path=path, tyres=tyres)
        self.path = path.table()
        self.state = np.array([start.vx, start.vy, start.wz, start.x, start.y, start.psi])
        self.model = model_id(model, tyres)
        self.params = vehicle.as_array()
        self.min_speed = min_speed
        self.duration = duration
        self.limits = (MARGIN * thresholds.lateral_error_m,
                       MARGIN * math.radians(thresholds.heading_error_deg),
                       MARGIN * thresholds.yaw_rate_rad_s, thresholds.hold_s)
        self.evaluations = 0
        self._out = np.empty((0, self.steps // self.per_log + 1, integrate.N_LOG))

    def costs(self, fields: np.ndarray) -> np.ndarray:
        """Costs of laws given as rows of their fields (``_FIELDS``)."""
        n = len(fields)
        controls = np.tile(self.record, (n, 1))
        controls[:, _SLOTS] = fields
        if len(self._out) < n:  # one log for every generation: no fresh pages each time
            self._out = np.empty((n, *self._out.shape[1:]))
        out = self._out[:n]
        diverged = np.empty(n, np.int64)
        integrate.integrate_batch(
            np.tile(self.state, (n, 1)), self.steps, self.h, np.full(n, self.model, np.int64),
            np.tile(self.params, (n, 1)), controls, np.tile(self.cstate, (n, 1)), self.path,
            np.full(n, self.min_speed), self.per_log, out, np.empty(n, np.int64), diverged)
        costs = np.empty(n)
        _costs(out, *self.limits, self.duration, ERROR_WEIGHT, costs)
        # A law under which the run blows up is the worst there is (its log ends there).
        costs[diverged >= 0] = DIVERGED_COST * self.duration
        self.evaluations += n
        return costs


def tune(spec: ControlSpec, *, vehicle: VehicleParams, model: str, start: EgoState,
         duration: float, thresholds: Thresholds, min_speed: float,
         tyres: str = "linear") -> Tuning:
    """The law of ``spec`` (its start: ``spec.law``) tuned for a run from ``start``.

    ``start`` is the post-impact state in the path frame: the run starts on the straight path
    Y = 0, y its lateral offset and ψ its heading error. The search takes at most
    ``spec.tune_budget`` model runs (the start's one included) and is deterministic for
    ``spec.tune_seed``: the same inputs give the same law, bit for bit.
    """
    clock = time.perf_counter()
    runs = _Runs(spec, vehicle, model, start, duration, thresholds, min_speed, tyres)
    first = spec.law.with_overrides(kind="heuristic")
    start_fields = np.array([getattr(first, k) for k in _FIELDS], dtype=np.float64)
    cost_start = float(runs.costs(start_fields[None, :])[0])
    law, cost, history = first, cost_start, []
    left = spec.tune_budget - 1
    pop = min(_population_size(left), left)
    if pop >= _MIN_DE_POP:
        fields, best, history = _search(runs, first, duration, pop, left // pop, spec.tune_seed,
                                        cost_start)
        if best < cost_start:
            law, cost = _law_of(fields, first), best
    return Tuning(spec=replace(spec, kind="heuristic", law=law), law=law, cost_start=cost_start,
                  cost=cost, evaluations=runs.evaluations, wall_s=time.perf_counter() - clock,
                  history=tuple(history))


def _search(runs: _Runs, first: RecoveryLaw, duration: float, pop: int, generations: int,
            seed: int, cost_start: float) -> tuple[np.ndarray, float, list[float]]:
    """Differential evolution of ``pop`` candidates over ``generations`` (the first: the
    initial population, a Latin hypercube with the start in it); one kernel call each.
    Returns the best law's fields, its cost and the best cost after each generation."""
    k_dir = _k_dir(first)
    lo, hi = np.array(_BOUNDS).T
    rng = np.random.default_rng(seed)
    init = lo + qmc.LatinHypercube(d=len(_BOUNDS), rng=rng).random(pop) * (hi - lo)
    init[0] = _encode(first, duration)
    history: list[float] = []

    def energies(x: np.ndarray) -> np.ndarray:  # x: (9, S), scipy's vectorized layout
        c = runs.costs(_decode(x.T, duration, k_dir))
        history.append(min(float(c.min()), history[-1] if history else cost_start))
        return c

    result = differential_evolution(
        energies, _BOUNDS, init=init, maxiter=generations - 1, tol=0.0, atol=0.0,
        recombination=RECOMBINATION, polish=False, vectorized=True, updating="deferred",
        rng=rng)
    return _decode(result.x, duration, k_dir)[0], float(result.fun), history
