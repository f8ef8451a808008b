"""An experiment's summary, from its results table (by columns: tens of thousands of rows).

An experiment with grid keys compares its grid points (one a recovery controller, a vehicle,
...): the summary then has a group a grid point, and each two grid points compared on the
same draws (intervals.py). Its figures: figures.py.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Mapping, Sequence

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from postcrash.batch import intervals
from postcrash.batch.oracle import oracle_statistics

Grid = Mapping[str, Sequence]  # each grid key's values, in the experiment file's order


def grid_points(grid: Grid) -> list[dict]:
    """The grid points in the order the plan runs them (the cartesian product, file order)."""
    return [dict(zip(grid, values, strict=True)) for values in itertools.product(*grid.values())]


def point_label(point: Mapping) -> str:
    return ", ".join(f"{key}={value}" for key, value in point.items())


def percent(count: int, total: int) -> str:
    """``count / total`` in per cent, one decimal, never rounded to 0 or 100 it is not."""
    text = f"{100.0 * count / total:.1f}"
    if text == "100.0" and count < total:
        return ">99.9"
    if text == "0.0" and count > 0:
        return "<0.1"
    return text


def _percentiles(values: np.ndarray) -> dict[str, float | None]:
    if not len(values):
        return {"p50": None, "p90": None, "p99": None}
    p50, p90, p99 = np.percentile(values, [50, 90, 99])
    return {"p50": float(p50), "p90": float(p90), "p99": float(p99)}


def finished_runs(table: pa.Table) -> pa.Table:
    return table.filter(pc.not_equal(table["status"], "error"))


def floats(table: pa.Table, name: str) -> np.ndarray:
    return table[name].to_numpy(zero_copy_only=False).astype(float)


def at_point(table: pa.Table, point: Mapping) -> pa.ChunkedArray | pa.Array:
    """Which rows are at the grid point."""
    mask = pa.array(np.ones(table.num_rows, dtype=bool))
    for key, value in point.items():
        mask = pc.and_(mask, pc.equal(table[key], value))
    return mask


def _statistics(table: pa.Table, seed: int = 0, label: str = "all") -> dict:
    finished = finished_runs(table)
    recovered = finished.filter(finished["recovered"])
    peak = floats(finished, "peak_lateral_deviation_m")
    within = _within(finished, peak)
    worst = int(np.argmax(peak)) if len(peak) else None
    statuses = pc.value_counts(table["status"]).to_pylist()
    # A run whose window cannot show the hold is neither (recovered null): out of the share.
    unknown = finished["recovered"].null_count
    known = finished.num_rows - unknown
    result = {
        "runs": table.num_rows,
        "finished": finished.num_rows,
        "errors": table.num_rows - finished.num_rows,
        "recovered": recovered.num_rows,
        "recovery_unknown": unknown,
        "recovered_fraction": recovered.num_rows / known if known else None,
        "time_to_recovery_s": _percentiles(floats(recovered, "time_to_recovery_s")),
        "peak_lateral_deviation_m": _percentiles(peak),
        "peak_within": _peak_within(within, finished, peak),
        "worst_run_id": finished["run_id"][worst].as_py() if worst is not None else None,
        "worst_peak_lateral_deviation_m": float(peak[worst]) if worst is not None else None,
        "statuses": {s["values"]: s["counts"] for s in sorted(statuses,
                                                              key=lambda s: s["values"])},
    }
    if "impacts" in table.column_names and finished.num_rows and \
            finished["impacts"].null_count < finished.num_rows:
        result.update(_impacts(finished))
    # The actuator effort the controller asked for; null in a run that logs none.
    for name in ("max_steer_rad", "max_steer_rate_rad_s"):
        if name in table.column_names:
            values = floats(finished, name)
            values = values[np.isfinite(values)]
            result[name] = float(values.max()) if len(values) else None
    flags = {k: v for k, v in within.items() if k != "lane_width_m"}
    result["intervals"] = intervals.group_intervals(finished, flags, seed, label)
    return result


# The model backend has no road: its lane is a motorway's, its road a three-lane carriageway with
# the ego in the middle lane (1.5 lanes to either edge).
MODEL_LANE_WIDTH_M = 3.5
_ROAD_LANES = 1.5


def _within(finished: pa.Table, peak: np.ndarray) -> dict[str, np.ndarray]:
    """Whether each run's peak lateral deviation stays within half a lane, a lane and the road
    (DESIGN §4): the lane width a host gives (``lane_width_m``), the model backend's
    otherwise; on a host's road, a run whose car left it did not stay within it."""
    if "lane_width_m" in finished.column_names:
        width = floats(finished, "lane_width_m")
        width = np.where(np.isfinite(width), width, MODEL_LANE_WIDTH_M)
    else:
        width = np.full(len(peak), MODEL_LANE_WIDTH_M)
    if "outcome" in finished.column_names and finished["outcome"].null_count < len(peak):
        outcome = finished["outcome"].to_pylist()
        status = finished["status"].to_pylist()
        on_road = np.array([o != "left_road" and s != "left_road"
                            for o, s in zip(outcome, status, strict=True)])
    else:
        on_road = peak <= _ROAD_LANES * width
    return {"half_lane": peak <= 0.5 * width, "lane": peak <= width, "road": on_road,
            "lane_width_m": width}


def _peak_within(within: dict[str, np.ndarray], finished: pa.Table, peak: np.ndarray) -> dict:
    """The shares of ``_within``."""
    n = len(peak)
    share = (lambda ok: float(np.count_nonzero(ok)) / n) if n else (lambda ok: None)
    return {"half_lane": share(within["half_lane"]), "lane": share(within["lane"]),
            "road": share(within["road"]),
            "lane_width_m": float(np.median(within["lane_width_m"])) if n else None}


def _impacts(finished: pa.Table) -> dict:
    """Multiple-event crashes (DESIGN §3.9): how often an impact is followed by another, how
    many vehicles it involves, how hard the later impacts are, and the injuries to expect."""
    secondary = floats(finished, "secondary_impacts")
    followed = secondary >= 1
    dv = floats(finished, "secondary_max_delta_v_mps")
    return {
        "followed_by_secondary_impact_fraction": float(followed.mean()),
        "vehicles_involved_mean": float(np.nanmean(floats(finished, "vehicles_involved"))),
        "secondary_max_delta_v_mps": _percentiles(dv[np.isfinite(dv)]),
        "expected_mais3_occupants_per_impact": float(
            np.nanmean(floats(finished, "expected_mais3_occupants"))),
        "max_penetration_m": float(np.nanmax(floats(finished, "max_penetration_m"))),
        **wreck_impacts(finished),
    }


WRECK_SEEN_S = 2.0  # an impact on a wreck its striker had ahead in its lane this long


def wreck_impacts(finished: pa.Table) -> dict:
    """The impacts on a standing wreck, and those by a vehicle that had it ahead in a lane it
    covers for ``WRECK_SEEN_S`` or more (each record's ``wreck_in_sight_s``)."""
    if "collisions_json" not in finished.column_names:
        return {}
    seen = [r.get("wreck_in_sight_s") for text in finished["collisions_json"].to_pylist()
            if text for r in json.loads(text)]
    on_wrecks = [s for s in seen if s is not None]
    return {"impacts_on_wrecks": len(on_wrecks),
            "impacts_on_wrecks_in_sight_2s": sum(s >= WRECK_SEEN_S for s in on_wrecks)}


DELTA_V_BIN_MPS = 2.0  # the width of the delta-V bins (crash statistics use km/h: 7.2)


def delta_v(finished: pa.Table) -> np.ndarray | None:
    """The runs' delta-V, where their impacts come from a striker."""
    if "delta_v_mps" not in finished.column_names:
        return None
    dv = floats(finished, "delta_v_mps")
    return dv if np.isfinite(dv).any() else None


def delta_v_edges(dv: np.ndarray) -> np.ndarray:
    top = math.ceil(np.nanmax(dv) / DELTA_V_BIN_MPS) * DELTA_V_BIN_MPS
    return np.arange(0.0, top + 0.5 * DELTA_V_BIN_MPS, DELTA_V_BIN_MPS)


def _by_delta_v(table: pa.Table, edges: np.ndarray) -> list[dict]:
    """Recovered runs in each delta-V bin."""
    finished = finished_runs(table)
    dv = floats(finished, "delta_v_mps")
    ok = finished["recovered"].to_numpy(zero_copy_only=False).astype(bool)
    bins = []
    for lo, hi in itertools.pairwise(edges):
        here = (dv >= lo) & (dv < hi)
        n, k = int(here.sum()), int((here & ok).sum())
        bins.append({"delta_v_mps": [float(lo), float(hi)], "runs": n, "recovered": k,
                     "recovered_fraction": k / n if n else None,
                     "recovered_fraction_ci95": intervals.wilson(k, n)})
    return bins


def summary(table: pa.Table, grid: Grid | None = None, seed: int | None = None,
            runs: int | None = None) -> dict:
    """The statistics of all runs; with grid keys also ``groups``: the same statistics at each
    grid point, its keys' values under ``point``, and ``paired``: each two grid points that
    differ in one key compared on the same draws. Impacts from a striker add the recovered
    runs by delta-V (``by_delta_v``, also a group's). Every statistic has its interval under
    ``intervals`` (``intervals.py``); the bootstrap's generators are seeded by ``seed`` (the
    experiment's: by default the one in the run ids). ``runs``: the runs a grid point (by
    default the table's rows over the grid points)."""
    seed = intervals.experiment_seed(table) if seed is None else seed
    result = _statistics(table, seed)
    result["interval_methods"] = {**intervals.METHODS, "seed": seed}
    oracle = "oracle_status" in table.column_names
    if oracle:
        result["oracle"] = oracle_statistics(table)
    dv = delta_v(finished_runs(table))
    edges = delta_v_edges(dv) if dv is not None else None
    if edges is not None:
        result["by_delta_v"] = _by_delta_v(table, edges)
    if grid:
        result["groups"] = []
        points = grid_points(grid)
        masks = [at_point(table, p).to_numpy(zero_copy_only=False).astype(bool) for p in points]
        for point, mask in zip(points, masks, strict=True):
            here = table.filter(mask)
            group = {"point": point, **_statistics(here, seed, point_label(point))}
            if oracle:
                group["oracle"] = oracle_statistics(here)
            if edges is not None:
                group["by_delta_v"] = _by_delta_v(here, edges)
            result["groups"].append(group)
        if all(g["runs"] <= 1 for g in result["groups"]) and len(grid) > 1:
            # A grid point a run (a seed a point, say): the terminal reads them pooled over
            # the key of most values; summary.json keeps every point.
            over = max(grid, key=lambda k: len(grid[k]))
            rest = {k: v for k, v in grid.items() if k != over}
            result["pooled"] = {"over": over, "groups": [
                {"point": point, **_statistics(table.filter(at_point(table, point)), seed,
                                               f"pooled|{point_label(point)}")}
                for point in grid_points(rest)]}
        runs = runs or table.num_rows // len(points)
        if runs >= 2 and len(points) >= 2:
            result["paired"] = intervals.paired(table, points, masks, runs, seed)
    return result
