"""The compiled seam between the RK4 kernel and the control kinds: the inputs at any time
from a run's control record and state, and the update of a kind at its rate.

``update`` takes the kind and whether the record adds the heuristic's feedforward as its first
arguments: known when the kernel is compiled (literals: ``integrate.kernel`` passes its own),
they compile that update alone (a law on a straight path compiles no path projection); read at
run time, all are compiled and one is picked each call.
"""

from __future__ import annotations

from numba import njit, types
from numba.extending import overload

from postcrash.control import brake, feedback, heuristic
from postcrash.control import layout as L
from postcrash.track import curvature_at, project


@njit(cache=True, inline="always")
def inputs(t, c, cs):
    """(steering in rad, tractive force in N) at time t between two updates.

    The paper's law is a function of time, evaluated at every RK4 stage (plus a held
    feedforward on a curved path); "external" holds the caller's inputs; the closed-loop kinds
    hold their force and ramp the steering at the rate of their last update. Called at every
    stage with the run's arrays, it is inlined into the kernel by numba (a call that LLVM
    inlines would still count references to the arrays each time). It reads the kind from the
    record, as a number: the same kind as a compile-time constant makes the kernel's loop 15 %
    slower (scripts/bench_compare.py), and its three branches are small.
    """
    kind = c[L.KIND]
    if kind == L.HEURISTIC or kind == L.NONE:
        d, f = heuristic.law(t, c)
        if cs[L.D_FF] != 0.0:
            d += cs[L.D_FF]
        return d, f
    if kind == L.EXTERNAL:
        return cs[L.STEER_IN], c[L.F_I] + cs[L.FORCE_IN]
    return cs[L.D_U] + cs[L.RATE] * (t - cs[L.T_U]), cs[L.F_U]


@njit(cache=True, forceinline=True)
def _feedforward(c, cs, vx, x, y, p, path):
    i, _, _, station = project(path, x, y, cs[L.PATH_I])
    cs[L.PATH_I] = i
    kappa = curvature_at(path, station + max(vx, 0.0) * c[L.PREVIEW_S])
    cs[L.D_FF] = heuristic.steady_state_steer(kappa, vx, p)


def _feedback_update(kind, feedforward, k, h, c, cs, vx, vy, wz, x, y, psi, p, path):
    feedback.update(c, cs, k * h, h, vx, vy, wz, x, y, psi, p, path)
    cs[L.NEXT_K] = k + c[L.UPDATE_STEPS]


def _brake_update(kind, feedforward, k, h, c, cs, vx, vy, wz, x, y, psi, p, path):
    brake.update(c, cs, vx, wz, p)
    cs[L.NEXT_K] = k + c[L.UPDATE_STEPS]


def _feedforward_update(kind, feedforward, k, h, c, cs, vx, vy, wz, x, y, psi, p, path):
    _feedforward(c, cs, vx, x, y, p, path)
    cs[L.NEXT_K] = k + c[L.UPDATE_STEPS]


def _law_update(kind, feedforward, k, h, c, cs, vx, vy, wz, x, y, psi, p, path):
    cs[L.NEXT_K] = k + c[L.UPDATE_STEPS]


def _any_update(kind, feedforward, k, h, c, cs, vx, vy, wz, x, y, psi, p, path):
    if kind == L.FEEDBACK:
        feedback.update(c, cs, k * h, h, vx, vy, wz, x, y, psi, p, path)
    elif kind == L.BRAKE:
        brake.update(c, cs, vx, wz, p)
    elif kind == L.HEURISTIC and c[L.FEEDFORWARD] != 0.0:
        _feedforward(c, cs, vx, x, y, p, path)
    cs[L.NEXT_K] = k + c[L.UPDATE_STEPS]


def update(kind, feedforward, k, h, c, cs, vx, vy, wz, x, y, psi, p, path):
    """The kind's update at global sub-step k, from the state at its start; ``feedforward``:
    the record's (``uses_feedforward``), the heuristic's steering for the path's curvature."""
    raise TypeError("control.kernel.update is compiled code: call it from a kernel")


def uses_feedforward(c) -> bool:
    """Whether the control record ``c`` adds the feedforward steering at its updates (a
    heuristic law on a curved path)."""
    return int(c[L.KIND]) == L.HEURISTIC and c[L.FEEDFORWARD] != 0.0


# A planned kind's updates are its planner's (outside): the kernel only holds its inputs.
_UPDATES = {L.NONE: _law_update, L.HEURISTIC: _law_update, L.EXTERNAL: _law_update,
            L.FEEDBACK: _feedback_update, L.BRAKE: _brake_update, L.PLANNED: _law_update}


def _update_for(kind, feedforward, k, h, c, cs, vx, vy, wz, x, y, psi, p, path):
    if isinstance(kind, types.IntegerLiteral) and isinstance(feedforward, types.BooleanLiteral):
        if feedforward.literal_value:
            return _feedforward_update
        return _UPDATES[kind.literal_value]
    return _any_update


overload(update, prefer_literal=True,
         jit_options={"forceinline": True})(_update_for)
