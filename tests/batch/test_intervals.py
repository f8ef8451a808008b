"""The intervals of a summary against scipy.stats and published values, and the paired
comparison of two grid points on a results table whose answer is known."""

import json

import numpy as np
import pyarrow as pa
import pytest
from scipy import stats

from postcrash.batch import intervals
from postcrash.batch.report import summary
from postcrash.batch.store import schema
from postcrash.batch.tables import report_markdown


@pytest.mark.parametrize(("k", "n", "low", "high"), [
    # Newcombe (1998), Stat. Med. 17:857, Table I, method 3 (the Wilson score interval).
    (81, 263, 0.2553, 0.3662), (15, 148, 0.0624, 0.1605), (0, 20, 0.0, 0.1611),
    (1, 29, 0.0061, 0.1718)])
def test_wilson_is_the_published_interval_and_scipys(k, n, low, high):
    ci = intervals.wilson(k, n)
    assert ci == pytest.approx([low, high], abs=5e-5)
    want = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert ci == [want.low, want.high]


def test_a_share_of_nothing_has_no_interval():
    assert intervals.share(0, 0) == {"estimate": None, "ci95": None, "k": 0, "n": 0,
                                     "method": "wilson"}


SAMPLE = np.random.default_rng(7).lognormal(0.5, 0.8, 60)


@pytest.mark.parametrize("statistic", [np.mean, np.median])
def test_the_bootstrap_is_scipys_own_call_and_the_same_bit_for_bit(statistic):
    got = intervals.location(SAMPLE, statistic, 11, "peak")
    want = stats.bootstrap((SAMPLE,), statistic, n_resamples=9999, batch=500, vectorized=True,
                           axis=-1, method="BCa",
                           rng=np.random.default_rng([11, intervals.zlib.crc32(b"peak")]))
    assert got["ci95"] == [want.confidence_interval.low, want.confidence_interval.high]
    assert got["method"] == "bootstrap BCa" and got["n"] == 60
    assert got["estimate"] == statistic(SAMPLE)
    assert got["ci95"][0] < got["estimate"] < got["ci95"][1]
    assert intervals.location(SAMPLE, statistic, 11, "peak") == got
    assert intervals.location(SAMPLE, statistic, 12, "peak")["ci95"] != got["ci95"]


def test_a_bootstrap_of_one_value_or_a_constant_sample_is_never_nan():
    assert intervals.location(np.array([3.0]), np.mean, 0, "x")["ci95"] is None
    assert intervals.location(np.array([]), np.mean, 0, "x") == {
        "estimate": None, "ci95": None, "n": 0, "method": None}
    assert intervals.location(np.full(9, 2.0), np.median, 0, "x")["ci95"] == [2.0, 2.0]
    # Mostly one value: BCa is undefined, the percentile interval of the same resamples is not.
    lumpy = intervals.location(np.r_[np.zeros(40), 1.0], np.median, 0, "x")
    assert lumpy["ci95"] == [0.0, 0.0] and lumpy["method"] == "bootstrap percentile"


def test_mcnemar_exact_is_the_binomial_test_on_the_discordant_pairs():
    # b = 7, c = 1: two-sided exact p = 2 (1 + 8) / 2^8 = 0.0703.
    assert intervals.mcnemar_p(7, 1) == pytest.approx(18 / 256, rel=1e-12)
    assert intervals.mcnemar_p(7, 1) == stats.binomtest(7, 8, 0.5).pvalue
    assert intervals.mcnemar_p(0, 0) == 1.0


def test_newcombe_paired_interval_is_the_published_one():
    # Cavo et al. (2012), complete response before and after consolidation (59, 6 / 16, 80):
    # Fagerland, Lydersen, Laake (2017), Statistical Analysis of Contingency Tables, ch. 8:
    # Newcombe square-and-add, -0.0621 (95 % CI -0.1186 to -0.0046).
    assert intervals.newcombe(59, 6, 16, 80) == pytest.approx([-0.1186, -0.0046], abs=5e-5)
    table = intervals.paired_share(np.r_[[True] * 59, [False] * 16, [True] * 6, [False] * 80],
                                   np.r_[[True] * 59, [True] * 16, [False] * 6, [False] * 80])
    assert table["difference"] == pytest.approx(10 / 161)  # b - a: the "after" column's
    assert table["ci95"] == pytest.approx([0.0046, 0.1186], abs=5e-5)
    assert table["b_only"] == 16 and table["a_only"] == 6
    assert table["mcnemar_p"] == stats.binomtest(16, 22, 0.5).pvalue


def tiny() -> pa.Table:
    """Two controllers on the same 8 draws: "brake" recovers 3 draws "none" does not and none
    the other way; its vehicles involved are one fewer on every draw. Draw 6 errs under
    "brake", draw 7's recovery under "none" is unknown."""
    rows = []
    for p, kind in enumerate(["none", "brake"]):
        for sample in range(8):
            i = p * 8 + sample
            recovered = sample < 2 or (kind == "brake" and sample < 5)
            error = kind == "brake" and sample == 6
            rows.append({
                "run_id": f"5-{i:06d}", "index": i, "control.kind": kind,
                "recovered": None if error or (kind == "none" and sample == 7) else recovered,
                "time_to_recovery_s": 3.0 + sample if recovered and not error else None,
                "peak_lateral_deviation_m": None if error else 1.0 + sample + 2 * p,
                "impacts": None if error else 2, "secondary_impacts": None if error else
                int(kind == "none" and sample % 2 == 0),
                "vehicles_involved": None if error else 3 - p,
                "expected_mais3_occupants": None if error else 0.25 * (sample + 1),
                "max_penetration_m": None if error else 0.01,
                "status": "error" if error else "ok", "error": "boom" if error else None,
            })
    return pa.Table.from_pylist(rows, schema=schema({"control.kind": str}))


def test_two_grid_points_are_compared_draw_by_draw():
    result = summary(tiny(), {"control.kind": ["none", "brake"]})
    json.dumps(result, allow_nan=False)
    assert result["interval_methods"]["seed"] == 5  # the run ids' seed
    (c,) = result["paired"]
    assert c["a"] == {"control.kind": "none"} and c["b"] == {"control.kind": "brake"}
    assert c["varies"] == "control.kind" and c["pairs"] == 7  # draw 6 errs under "brake"
    rec = c["recovered"]  # draws 0-5: recovery known in both
    assert rec["n"] == 6 and rec["b_only"] == 3 and rec["a_only"] == 0
    assert rec["difference"] == pytest.approx(0.5)
    assert rec["mcnemar_p"] == stats.binomtest(3, 3, 0.5).pvalue == 0.25
    assert rec["ci95"] == pytest.approx(intervals.newcombe(2, 3, 0, 1))
    sec = c["followed_by_secondary_impact"]  # "none" on draws 0, 2, 4 (and 6: not a pair)
    assert sec["n"] == 7 and sec["a_only"] == 3 and sec["b_only"] == 0
    assert sec["difference"] == pytest.approx(-3 / 7)
    assert c["vehicles_involved"]["difference"] == -1.0
    assert c["vehicles_involved"]["ci95"] == [-1.0, -1.0]  # the same on every draw
    assert c["expected_mais3_occupants"]["ci95"] == [0.0, 0.0]
    peak = c["peak_lateral_deviation_m"]
    assert peak["difference"] == 2.0 and peak["ci95"] == [2.0, 2.0]
    none, brake = (g["intervals"] for g in result["groups"])
    assert none["recovered_fraction"]["k"] == 2 and none["recovered_fraction"]["n"] == 7
    assert brake["recovered_fraction"]["k"] == 5 and brake["recovered_fraction"]["n"] == 7
    assert none["followed_by_secondary_impact_fraction"]["k"] == 4
    assert brake["vehicles_involved_mean"]["ci95"] == [2.0, 2.0]
    text = report_markdown(result, "tiny")
    assert "| none | brake | 7 | +50.0 (" in text and "0.25 |" in text
    assert "[n = 6]" in text  # the recovered pairs are fewer than the finished ones


def test_points_that_differ_in_two_keys_are_not_compared():
    one = tiny().append_column("vehicle.preset", pa.array(["paper"] * 16))
    other = one.set_column(1, "index", pa.array(np.arange(16, 32)))
    other = other.set_column(other.schema.get_field_index("vehicle.preset"), "vehicle.preset",
                             pa.array(["bmw"] * 16))
    grid = {"control.kind": ["none", "brake"], "vehicle.preset": ["paper", "bmw"]}
    pairs = summary(pa.concat_tables([one, other]), grid, runs=8)["paired"]
    assert [(c["varies"], c["pairs"]) for c in pairs] == [
        ("vehicle.preset", 8), ("control.kind", 7), ("control.kind", 7), ("vehicle.preset", 7)]
    assert "paired" not in summary(tiny(), {"control.kind": ["none", "brake"]}, runs=1)


def test_the_printed_share_is_that_of_its_interval_and_of_report_md():
    """"none" has 8 finished runs, one of unknown recovery: its line gives 2 of the 7 known,
    28.6 %, with the interval of those 7, as report.md's cell does."""
    from postcrash.batch.tables import group_lines, report_markdown

    result = summary(tiny(), {"control.kind": ["none", "brake"]})
    line = next(x for x in group_lines(result) if x.startswith("control.kind=none:"))
    ci = intervals.wilson(2, 7)
    text = f"{100 * ci[0]:.1f} to {100 * ci[1]:.1f} %"
    assert line.startswith(f"control.kind=none: recovered 28.6 % (2 of 7 known; 95 % CI {text})")
    assert f"| none | 8 | 28.6 ({text[:-2]}) [n = 7] |" in report_markdown(result, "tiny")
