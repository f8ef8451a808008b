"""Every share and mean of a summary with its 95 % interval, and the grid points compared on
the same draws (DESIGN §6, Statistics: scipy.stats does the statistics).

- A share: the Wilson score interval (``binomtest(k, n).proportion_ci(method="wilson")``).
- A mean or median: the bootstrap (``scipy.stats.bootstrap``, BCa, 9999 resamples) with a
  generator seeded by the experiment's seed and the statistic's name, so every number is the
  same bit for bit on every machine and in any order.
- Two grid points on the same draws (the runs of the same sample at both): the difference of
  the shares with Newcombe's paired score interval (Newcombe 1998, Stat. Med. 17:2635, method
  10) and McNemar's exact p (a binomial test on the discordant pairs); the difference of the
  means with the bootstrap over the pairs.

An interval that does not exist (no run, one run) is None, never a NaN: a summary is JSON.
"""

from __future__ import annotations

import itertools
import math
import warnings
import zlib
from collections.abc import Callable, Mapping, Sequence

import numpy as np
import pyarrow as pa
from scipy import stats

CONFIDENCE = 0.95
N_RESAMPLES = 9999
BATCH = 500  # resamples a vectorised call: 500 x 2000 runs is 8 MB
METHODS = {
    "confidence_level": CONFIDENCE,
    "share": "Wilson score",
    "mean_median": f"bootstrap, BCa, {N_RESAMPLES} resamples",
    "paired_share": "Newcombe's paired score interval (method 10), McNemar's exact p",
    "paired_mean": f"bootstrap over the pairs, BCa, {N_RESAMPLES} resamples",
}
Statistic = Callable[..., np.ndarray]


def generator(seed: int, name: str) -> np.random.Generator:
    """The generator of one statistic: the experiment's seed and the statistic's name alone."""
    return np.random.default_rng([seed, zlib.crc32(name.encode())])


def experiment_seed(table: pa.Table) -> int:
    """The experiment's seed, from a run id (``SEED-INDEX``); 0 without one."""
    head = str(table["run_id"][0].as_py()).split("-")[0] if table.num_rows else ""
    return int(head) if head.isdigit() else 0


def wilson(k: int, n: int) -> list[float] | None:
    """The Wilson score interval of ``k`` of ``n``."""
    if n <= 0:
        return None
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=CONFIDENCE, method="wilson")
    return [float(ci.low), float(ci.high)]


def share(k: int, n: int) -> dict:
    return {"estimate": k / n if n else None, "ci95": wilson(k, n), "k": k, "n": n,
            "method": "wilson"}


def bootstrap(values: np.ndarray, statistic: Statistic, rng: np.random.Generator
              ) -> tuple[list[float] | None, str | None]:
    """The bootstrap interval of ``statistic`` and its method: BCa, the percentile interval
    of the same resamples where BCa is undefined (most resamples equal), the value itself for
    a constant sample, None below two values."""
    values = np.asarray(values, dtype=float)
    if len(values) < 2:
        return None, None
    if values.min() == values.max():
        return [float(values[0])] * 2, "constant"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a degenerate BCa warns; its NaN is caught below
        res = stats.bootstrap((values,), statistic, n_resamples=N_RESAMPLES, batch=BATCH,
                              vectorized=True, axis=-1, confidence_level=CONFIDENCE,
                              method="BCa", rng=rng)
    low, high = res.confidence_interval
    if math.isfinite(low) and math.isfinite(high):
        return [float(low), float(high)], "bootstrap BCa"
    tail = 50.0 * (1.0 - CONFIDENCE)
    low, high = np.percentile(res.bootstrap_distribution, [tail, 100.0 - tail])
    return [float(low), float(high)], "bootstrap percentile"


def location(values: np.ndarray, statistic: Statistic, seed: int, name: str) -> dict:
    """A mean or median of the finite values, with its bootstrap interval."""
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    ci, method = bootstrap(values, statistic, generator(seed, name))
    return {"estimate": float(statistic(values)) if len(values) else None, "ci95": ci,
            "n": len(values), "method": method}


def _floats(table: pa.Table, name: str) -> np.ndarray:
    """A column as floats, NaN where null (a bool column as 0 and 1)."""
    return table[name].cast(pa.float64()).to_numpy(zero_copy_only=False)


def _has(table: pa.Table, name: str) -> bool:
    return name in table.column_names and table[name].null_count < table.num_rows


def group_intervals(finished: pa.Table, within: Mapping[str, np.ndarray], seed: int,
                    label: str) -> dict:
    """The intervals of a group's summary, from its finished runs: its shares (recovered,
    peak deviation within half a lane, a lane, the road, followed by a secondary impact) and
    its means and medians. ``within`` holds the summary's within-lane flags a run; ``label``
    names the group in the generators' seeds."""
    recovered = finished["recovered"]
    known = finished.num_rows - recovered.null_count
    k = int(np.count_nonzero(recovered.fill_null(False).to_numpy(zero_copy_only=False)))
    result = {"recovered_fraction": share(k, known)}
    for key, flags in within.items():
        result[f"peak_within_{key}"] = share(int(np.count_nonzero(flags)), len(flags))

    def both(column: str, values: np.ndarray) -> None:
        for name, statistic in (("mean", np.mean), ("median", np.median)):
            result[f"{column}_{name}"] = location(values, statistic, seed,
                                                  f"{label}|{column}_{name}")

    ok = recovered.fill_null(False).to_numpy(zero_copy_only=False).astype(bool)
    both("time_to_recovery_s", _floats(finished, "time_to_recovery_s")[ok])
    both("peak_lateral_deviation_m", _floats(finished, "peak_lateral_deviation_m"))
    if _has(finished, "impacts"):
        secondary = _floats(finished, "secondary_impacts")
        known = np.isfinite(secondary)
        result["followed_by_secondary_impact_fraction"] = share(
            int(np.count_nonzero(secondary[known] >= 1)), int(known.sum()))
        both("vehicles_involved", _floats(finished, "vehicles_involved"))
        both("expected_mais3_occupants", _floats(finished, "expected_mais3_occupants"))
        dv = _floats(finished, "secondary_max_delta_v_mps")
        result["secondary_max_delta_v_mps_median"] = location(
            dv, np.median, seed, f"{label}|secondary_max_delta_v_mps_median")
    return result


def newcombe(both: int, first: int, second: int, neither: int) -> list[float] | None:
    """Newcombe's interval (method 10) for p1 - p2 of paired yes/no answers: ``both`` pairs
    yes in both, ``first`` yes in the first only, ``second`` in the second only."""
    n = both + first + second + neither
    if n == 0:
        return None
    p1, p2 = (both + first) / n, (both + second) / n
    l1, u1 = wilson(both + first, n)
    l2, u2 = wilson(both + second, n)
    margins = (both + first) * (second + neither) * (both + second) * (first + neither)
    # The correlation of the two answers, shrunk towards 0 by n/2 when positive (method 10).
    product = both * neither - first * second
    corrected = product - n / 2 if product > n / 2 else min(product, 0)
    phi = corrected / math.sqrt(margins) if margins else 0.0
    d = p1 - p2
    low = d - math.sqrt(max((p1 - l1) ** 2 - 2 * phi * (p1 - l1) * (u2 - p2) + (u2 - p2) ** 2,
                            0.0))
    high = d + math.sqrt(max((u1 - p1) ** 2 - 2 * phi * (u1 - p1) * (p2 - l2) + (p2 - l2) ** 2,
                             0.0))
    return [max(low, -1.0), min(high, 1.0)]


def mcnemar_p(first: int, second: int) -> float:
    """McNemar's exact two-sided p: the discordant pairs against a fair coin."""
    if first + second == 0:
        return 1.0
    return float(stats.binomtest(first, first + second, 0.5).pvalue)


def paired_share(a: np.ndarray, b: np.ndarray) -> dict:
    """Two grid points' yes/no answers on the same draws (each a bool array, pair by pair):
    the difference b - a of the shares, its interval, and McNemar's exact p."""
    a, b = np.asarray(a, dtype=bool), np.asarray(b, dtype=bool)
    n = len(a)
    yes_both, b_only = int(np.sum(a & b)), int(np.sum(b & ~a))
    a_only, neither = int(np.sum(a & ~b)), int(np.sum(~a & ~b))
    return {"n": n, "a": float(a.mean()) if n else None, "b": float(b.mean()) if n else None,
            "difference": (b_only - a_only) / n if n else None,
            "ci95": newcombe(yes_both, b_only, a_only, neither),
            "b_only": b_only, "a_only": a_only,
            "mcnemar_p": mcnemar_p(b_only, a_only) if n else None, "method": "newcombe"}


def paired_mean(a: np.ndarray, b: np.ndarray, seed: int, name: str) -> dict:
    """Two grid points' values on the same draws: the mean difference b - a and its bootstrap
    interval over the pairs."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    d = b - a
    ci, method = bootstrap(d, np.mean, generator(seed, name))
    n = len(d)
    return {"n": n, "a": float(a.mean()) if n else None, "b": float(b.mean()) if n else None,
            "difference": float(d.mean()) if n else None, "ci95": ci, "method": method}


def _by_sample(table: pa.Table, at: np.ndarray, runs: int) -> dict[str, np.ndarray]:
    """A grid point's runs laid out by their sample (a run's place within its grid point):
    finished or not, and each compared value (NaN where a run has none)."""
    rows = np.flatnonzero(at)
    sample = table["index"].to_numpy()[rows] % runs
    out = {"finished": np.zeros(runs, dtype=bool)}
    status = np.asarray(table["status"].to_pylist(), dtype=object)[rows]
    out["finished"][sample] = status != "error"
    values = {"recovered": _floats(table, "recovered"),
              "peak_lateral_deviation_m": _floats(table, "peak_lateral_deviation_m")}
    if _has(table, "impacts"):
        secondary = _floats(table, "secondary_impacts")
        values["followed_by_secondary_impact"] = np.where(np.isfinite(secondary),
                                                          secondary >= 1, np.nan)
        values["vehicles_involved"] = _floats(table, "vehicles_involved")
        values["expected_mais3_occupants"] = _floats(table, "expected_mais3_occupants")
    for name, column in values.items():
        out[name] = np.full(runs, np.nan)
        out[name][sample] = column[rows]
    return out


SHARES = ("recovered", "followed_by_secondary_impact")


def comparison(a: Mapping, b: Mapping, seed: int, name: str) -> dict:
    """Two grid points (``_by_sample``'s) compared pair by pair: only pairs where both runs
    finished, and for each value where both have it."""
    both = a["finished"] & b["finished"]
    result = {"pairs": int(both.sum())}
    for key in a:
        if key == "finished":
            continue
        ok = both & np.isfinite(a[key]) & np.isfinite(b[key])
        if key in SHARES:
            result[key] = paired_share(a[key][ok] == 1, b[key][ok] == 1)
        else:
            result[key] = paired_mean(a[key][ok], b[key][ok], seed, f"{name}|{key}")
    return result


def paired(table: pa.Table, points: Sequence[Mapping], masks: Sequence[np.ndarray],
           runs: int, seed: int) -> list[dict]:
    """Each two grid points that differ in one key, compared on the same draws; the later
    point in the plan is ``b``, every difference is b - a."""
    laid = [_by_sample(table, mask, runs) for mask in masks]
    result = []
    for i, j in itertools.combinations(range(len(points)), 2):
        a, b = points[i], points[j]
        differ = [k for k in a if a[k] != b[k]]
        if len(differ) != 1:
            continue
        name = f"{_label(a)}|{_label(b)}"
        result.append({"a": dict(a), "b": dict(b), "varies": differ[0],
                       **comparison(laid[i], laid[j], seed, name)})
    return result


def _label(point: Mapping) -> str:
    return ", ".join(f"{key}={value}" for key, value in point.items())
