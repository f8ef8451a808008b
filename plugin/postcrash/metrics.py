"""Lane-recovery metrics of a run (DESIGN §4), from its logged trajectory.

Every function works along the last axis, so the same code measures one run of shape (T,)
or a chunk of a batch of shape (N, T): a compiled pass over each run's samples.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np
from numba import njit

# A run holds recovery if it stays inside the thresholds this long; float slack for k·h times.
_TIME_SLACK = 1e-9


@dataclass(frozen=True)
class Thresholds:
    lateral_error_m: float = 0.5
    heading_error_deg: float = 2.0
    yaw_rate_rad_s: float = 0.05
    hold_s: float = 2.0


# Columns of the kernel's output, one row a run.
_OUT = ("recovered", "time_to_recovery_s", "peak_lateral_deviation_m", "final_lateral_error_m",
        "final_heading_error_rad", "peak_yaw_rate_rad_s", "peak_sideslip_rad", "min_speed_mps",
        "max_steer_rad", "max_steer_rate_rad_s", "max_tractive_force_n",
        "peak_lateral_accel_mps2", "peak_tyre_utilization", "saturated_s", "held_s")


@njit(cache=True, nogil=True)
def _measure(t, vx, vy, wz, steer, force, e_y, e_psi, e_wz, ay, use, sliding, lateral_m,
             heading_rad, yaw_rad_s, hold_s, out):
    """All metrics of each run (a row of the 2-D inputs) in one pass over its samples."""
    n_runs, n = t.shape
    for r in range(n_runs):
        last_outside = -1
        peak_ey = peak_wz = max_steer = max_rate = max_force = peak_ay = peak_use = 0.0
        saturated = 0.0
        min_speed = math.inf
        # Forward (vx > 0), |atan2(vy, vx)| grows with |vy|/vx: one arctan at the peak ratio.
        peak_ratio, k_ratio, peak_back = -1.0, -1, 0.0
        for k in range(n):
            a_ey, a_wz = abs(e_y[r, k]), abs(wz[r, k])
            if a_ey > lateral_m or abs(e_psi[r, k]) > heading_rad or abs(e_wz[r, k]) > yaw_rad_s:
                last_outside = k
            peak_ey = max(peak_ey, a_ey)
            peak_wz = max(peak_wz, a_wz)
            u, v = vx[r, k], vy[r, k]
            if u > 0.0:
                ratio = abs(v) / u
                if ratio > peak_ratio:
                    peak_ratio, k_ratio = ratio, k
            else:
                peak_back = max(peak_back, abs(math.atan2(v, u)))
            min_speed = min(min_speed, math.hypot(u, v))
            max_steer = max(max_steer, abs(steer[r, k]))
            max_force = max(max_force, abs(force[r, k]))
            peak_ay = max(peak_ay, abs(ay[r, k]))
            peak_use = max(peak_use, use[r, k])
            if k > 0:
                rate = abs((steer[r, k] - steer[r, k - 1]) / (t[r, k] - t[r, k - 1]))
                max_rate = max(max_rate, rate)
                if sliding[r, k - 1] != 0.0:
                    saturated += t[r, k] - t[r, k - 1]
        peak_forward = (math.atan2(abs(vy[r, k_ratio]), vx[r, k_ratio]) if k_ratio >= 0
                        else 0.0)
        first_inside = last_outside + 1
        recovered = (first_inside < n
                     and t[r, n - 1] - t[r, first_inside] >= hold_s - _TIME_SLACK)
        out[r, 0] = 1.0 if recovered else 0.0
        out[r, 1] = t[r, first_inside] if recovered else math.nan
        out[r, 2] = peak_ey
        out[r, 3] = e_y[r, n - 1]
        out[r, 4] = e_psi[r, n - 1]
        out[r, 5] = peak_wz
        out[r, 6] = max(peak_forward, peak_back)
        out[r, 7] = min_speed
        out[r, 8] = max_steer
        out[r, 9] = max_rate
        out[r, 10] = max_force
        out[r, 11] = peak_ay
        out[r, 12] = peak_use
        out[r, 13] = saturated
        out[r, 14] = t[r, n - 1] - t[r, first_inside] if first_inside < n else 0.0


def recovery_metrics(t: np.ndarray, vx: np.ndarray, vy: np.ndarray, wz: np.ndarray,
                     steer: np.ndarray, force: np.ndarray, lateral_error: np.ndarray,
                     heading_error: np.ndarray, thresholds: Thresholds,
                     yaw_rate_error: np.ndarray | None = None,
                     lateral_accel: np.ndarray | None = None,
                     tyre_use: np.ndarray | None = None,
                     sliding: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The §4 ego metrics, each an array over the leading axes (a 0-d array for one run).

    Peaks are taken over the logged samples; the steering rate is the finite difference of
    consecutive samples. Time to recovery is the earliest logged t from which |e_y|, |e_ψ| and
    the yaw rate relative to the path's (``yaw_rate_error``; wz itself on a straight path, the
    default) stay inside their thresholds to the end of the run, with at least ``hold_s``
    left; NaN where a run did not recover (the writers turn it into a null); ``held_s`` is how
    long they hold at the end (0 outside them at the last sample). In a bend a car
    on its path turns at the path's rate: only what it turns beyond that is a yaw-rate error.
    The tyres' figures (the kernel's log columns) are 0 where they are not given; the time an
    axle slides is counted a log interval at each sample that slides.
    """
    lead = np.shape(t)[:-1]
    n = np.shape(t)[-1]
    e_wz = wz if yaw_rate_error is None else yaw_rate_error
    zeros = np.zeros(np.shape(t))
    tyres = [zeros if a is None else a for a in (lateral_accel, tyre_use, sliding)]
    # Views, not copies: a batch's columns are strided slices of the kernel's log.
    rows = [np.asarray(a, dtype=np.float64).reshape(-1, n)
            for a in (t, vx, vy, wz, steer, force, lateral_error, heading_error, e_wz, *tyres)]
    out = np.empty((rows[0].shape[0], len(_OUT)))
    _measure(*rows, thresholds.lateral_error_m, math.radians(thresholds.heading_error_deg),
             thresholds.yaw_rate_rad_s, thresholds.hold_s, out)
    metrics = {name: out[:, i].reshape(lead) for i, name in enumerate(_OUT)}
    metrics["recovered"] = metrics["recovered"].astype(bool)
    return metrics


def time_to_recovery(t: np.ndarray, lateral_error: np.ndarray, heading_error: np.ndarray,
                     wz: np.ndarray, thresholds: Thresholds) -> tuple[np.ndarray, np.ndarray]:
    """(recovered, time to recovery) alone, as ``recovery_metrics`` gives them."""
    zeros = np.zeros(np.shape(t))
    m = recovery_metrics(t, zeros + 1.0, zeros, wz, zeros, zeros, lateral_error,
                         heading_error, thresholds)
    return m["recovered"], m["time_to_recovery_s"]


def verdict(recovered: bool, held_s: float, duration: float, thresholds: Thresholds,
            final: tuple[float, float, float], last_impact_s: float | None = None,
            ) -> tuple[bool | None, str | None]:
    """(recovered, why not) of one run over a window of ``duration`` s: True; None where the
    window cannot show the hold (shorter than ``hold_s``, struck again less than ``hold_s``
    before its end, or inside the thresholds at its end for less than ``hold_s``); False where
    it ends outside them (``final``: e_y, e_ψ and the yaw-rate error at its last sample, the
    ones named). A window cut short by the host is the host's to mark."""
    hold = thresholds.hold_s
    if recovered:
        return True, None
    if duration < hold - _TIME_SLACK:
        return None, (f"the window ({duration:g} s) is shorter than hold_s ({hold:g} s): no "
                      "run in it can hold the thresholds that long")
    if last_impact_s is not None and duration - last_impact_s < hold - _TIME_SLACK:
        return None, (f"struck again at {last_impact_s:.2f} s (an impact's last impulse), "
                      f"{duration - last_impact_s:.2f} s before the window's end: less than "
                      f"hold_s ({hold:g} s) to hold the thresholds after it")
    if held_s > 0.0:
        return None, (f"inside the thresholds for the last {held_s:.2f} s of the window, less "
                      f"than hold_s ({hold:g} s)")
    e_y, e_psi, e_wz = (abs(v) for v in final)
    outside = [f"{name} {value:.3g} {unit} > {limit:g}" for name, value, unit, limit in (
        ("|e_y|", e_y, "m", thresholds.lateral_error_m),
        ("|e_psi|", math.degrees(e_psi), "deg", thresholds.heading_error_deg),
        ("|yaw-rate error|", e_wz, "rad/s", thresholds.yaw_rate_rad_s))
        if value > limit]
    return False, "outside the thresholds at the window's end: " + (", ".join(outside)
                                                                     or "on one of them")


def as_record(metrics: dict[str, np.ndarray]) -> dict[str, object]:
    """One run's metrics as plain Python values for JSON: NaN (no recovery) becomes None."""
    record: dict[str, object] = {}
    for key, value in metrics.items():
        v = np.asarray(value).item()
        if isinstance(v, float) and math.isnan(v):
            v = None
        record[key] = v
    return record


def plain(value: object) -> object:
    """A record, nested dicts and lists of it, as plain Python values: numpy's scalars as
    floats, ints and bools, and a subnormal float (below 2.2e-308: no measurement, the tail of
    a decay: a crashed highway-env car's speed) as 0.0."""
    if isinstance(value, dict):
        return {key: plain(v) for key, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return 0.0 if v != 0.0 and abs(v) < sys.float_info.min else v
    return value
