"""The compiled seam between the RK4 kernel and the control kinds: the inputs at any time
from a run's control record and state, and the update of a kind at its rate."""

from __future__ import annotations

from numba import njit

from postcrash.control import brake, feedback, heuristic
from postcrash.control import layout as L
from postcrash.track import curvature_at, project


@njit(cache=True, inline="always")
def inputs(t, c, cs):
    """(steering in rad, tractive force in N) at time t between two updates.

    The paper's law is a function of time, evaluated at every RK4 stage (plus a held
    feedforward on a curved path); "external" holds the caller's inputs; the closed-loop kinds
    hold their force and ramp the steering at the rate of their last update.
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


@njit(cache=True, inline="always")
def _feedforward(c, cs, vx, x, y, p, path):
    i, _, _, station = project(path, x, y, cs[L.PATH_I])
    cs[L.PATH_I] = i
    kappa = curvature_at(path, station + max(vx, 0.0) * c[L.PREVIEW_S])
    cs[L.D_FF] = heuristic.steady_state_steer(kappa, vx, p)


@njit(cache=True, inline="always")
def update(k, h, c, cs, vx, vy, wz, x, y, psi, p, path):
    """The kind's update at global sub-step k, from the state at its start."""
    kind = c[L.KIND]
    if kind == L.FEEDBACK:
        feedback.update(c, cs, k * h, h, vx, vy, wz, x, y, psi, p, path)
    elif kind == L.BRAKE:
        brake.update(c, cs, vx, p)
    elif kind == L.HEURISTIC and c[L.FEEDFORWARD] != 0.0:
        _feedforward(c, cs, vx, x, y, p, path)
    cs[L.NEXT_K] = k + c[L.UPDATE_STEPS]
