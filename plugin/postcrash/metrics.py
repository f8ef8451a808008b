"""Lane-recovery metrics of a run (DESIGN §4), from its logged trajectory.

Every function works along the last axis, so the same code measures one run of shape (T,)
or a chunk of a batch of shape (N, T).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# A run holds recovery if it stays inside the thresholds this long; float slack for k·h times.
_TIME_SLACK = 1e-9


@dataclass(frozen=True)
class Thresholds:
    lateral_error_m: float = 0.5
    heading_error_deg: float = 2.0
    yaw_rate_rad_s: float = 0.05
    hold_s: float = 2.0


def time_to_recovery(t: np.ndarray, lateral_error: np.ndarray, heading_error: np.ndarray,
                     wz: np.ndarray, thresholds: Thresholds,
                     abs_lateral: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(recovered, time to recovery): the earliest logged t from which |e_y|, |e_ψ| and |wz|
    stay inside their thresholds to the end of the run, with at least ``hold_s`` left.
    Where a run did not recover its time is NaN here; the writers turn it into a null."""
    if abs_lateral is None:
        abs_lateral = np.abs(lateral_error)
    outside = ((abs_lateral > thresholds.lateral_error_m)
               | (np.abs(heading_error) > math.radians(thresholds.heading_error_deg))
               | (np.abs(wz) > thresholds.yaw_rate_rad_s))
    n = outside.shape[-1]
    # Index of the first sample of the final run of inside samples (n if the last is outside):
    # n minus the number of trailing inside samples.
    trailing = np.argmax(outside[..., ::-1], axis=-1)
    first_inside = np.where(outside.any(axis=-1), n - trailing, 0)
    t_end = t[..., -1]
    start = np.take_along_axis(t, np.minimum(first_inside, n - 1)[..., None], axis=-1)[..., 0]
    recovered = (first_inside < n) & (t_end - start >= thresholds.hold_s - _TIME_SLACK)
    return recovered, np.where(recovered, start, np.nan)


def recovery_metrics(t: np.ndarray, vx: np.ndarray, vy: np.ndarray, wz: np.ndarray,
                     steer: np.ndarray, force: np.ndarray, lateral_error: np.ndarray,
                     heading_error: np.ndarray, thresholds: Thresholds) -> dict[str, np.ndarray]:
    """The §4 ego metrics, each an array over the leading axes (a 0-d array for one run).

    Peaks are taken over the logged samples; the steering rate is the finite difference of
    consecutive samples.
    """
    abs_lateral = np.abs(lateral_error)
    recovered, ttr = time_to_recovery(t, lateral_error, heading_error, wz, thresholds,
                                      abs_lateral)
    steer_rate = np.diff(steer, axis=-1) / np.diff(t, axis=-1)
    return {
        "recovered": recovered,
        "time_to_recovery_s": ttr,
        "peak_lateral_deviation_m": abs_lateral.max(axis=-1),
        "final_lateral_error_m": lateral_error[..., -1],
        "final_heading_error_rad": heading_error[..., -1],
        "peak_yaw_rate_rad_s": np.abs(wz).max(axis=-1),
        "peak_sideslip_rad": peak_sideslip(vx, vy),
        "min_speed_mps": np.hypot(vx, vy).min(axis=-1),
        "max_steer_rad": np.abs(steer).max(axis=-1),
        "max_steer_rate_rad_s": (np.abs(steer_rate).max(axis=-1) if steer_rate.shape[-1]
                                 else np.zeros(steer.shape[:-1])),
        "max_tractive_force_n": np.abs(force).max(axis=-1),
    }


def peak_sideslip(vx: np.ndarray, vy: np.ndarray) -> np.ndarray:
    """max |atan2(vy, vx)| along the last axis. Forward (vx > 0) the angle grows with |vy|/vx,
    so one arctan at the sample where that ratio peaks gives the same value as one a sample."""
    if not np.all(vx > 0.0):
        return np.abs(np.arctan2(vy, vx)).max(axis=-1)
    abs_vy = np.abs(vy)
    k = np.argmax(abs_vy / vx, axis=-1)[..., None]
    return np.arctan2(np.take_along_axis(abs_vy, k, axis=-1),
                      np.take_along_axis(vx, k, axis=-1))[..., 0]


def as_record(metrics: dict[str, np.ndarray]) -> dict[str, object]:
    """One run's metrics as plain Python values for JSON: NaN (no recovery) becomes None."""
    record: dict[str, object] = {}
    for key, value in metrics.items():
        v = np.asarray(value).item()
        if isinstance(v, float) and math.isnan(v):
            v = None
        record[key] = v
    return record
