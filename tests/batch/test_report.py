"""An experiment's summary and figures: grouped by its grid points, on tables built by hand, and
on one real small batch."""

import json

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from postcrash.batch.figures import figures
from postcrash.batch.report import percent, summary
from postcrash.batch.store import schema
from postcrash.batch.tables import group_lines
from postcrash.outputs import write_json

from ..conftest import run_cli
from .conftest import SCENARIOS, write_experiment

KINDS = ["none", "heuristic"]
PRESETS = ["paper", "commonroad_bmw_320i", "commonroad_vw_vanagon"]
GRID = {"control.kind": KINDS, "vehicle.preset": PRESETS}
KEYS = ["collision.vy0", "control.kind", "vehicle.preset", "collision.wz0"]
TOP = {"runs", "finished", "errors", "recovered", "recovered_fraction", "time_to_recovery_s",
       "peak_lateral_deviation_m", "worst_run_id", "worst_peak_lateral_deviation_m", "statuses"}


def results(runs_a_point: int = 40, kinds: list[str] = KINDS, seed: int = 0) -> pa.Table:
    """A results table as a batch writes it: every grid point in plan order, ``runs_a_point``
    sampled impacts each; a controller recovers more than "none", some runs are errors."""
    rng = np.random.default_rng(seed)
    rows = []
    for kind in kinds:
        for preset in PRESETS:
            for _ in range(runs_a_point):
                i = len(rows)
                status = "error" if rng.random() < 0.1 else str(rng.choice(["ok", "low_speed"]))
                ok = status != "error"
                recovered = bool(rng.random() < (0.2 if kind == "none" else 0.8)) and ok
                rows.append({
                    "run_id": f"1-{i:06d}", "index": i,
                    "collision.vy0": float(rng.uniform(0.0, 20.0)), "control.kind": kind,
                    "vehicle.preset": preset, "collision.wz0": float(rng.uniform(-0.4, 0.4)),
                    "recovered": recovered if ok else None,
                    "time_to_recovery_s": float(rng.uniform(1.0, 8.0)) if recovered else None,
                    "peak_lateral_deviation_m": float(rng.uniform(0.0, 30.0)) if ok else None,
                    "max_steer_rad": float(rng.uniform(0.0, 0.5)) if ok else None,
                    "max_steer_rate_rad_s": float(rng.uniform(0.0, 2.0)) if ok else None,
                    "status": status, "error": "boom" if not ok else None,
                })
    types = {"collision.vy0": float, "control.kind": str, "vehicle.preset": str,
             "collision.wz0": float}
    return pa.Table.from_pylist(rows, schema=schema(types))


def expected(rows: list[dict]) -> dict:
    """The statistics of some rows, computed the obvious way."""
    done = [r for r in rows if r["status"] != "error"]
    good = [r for r in done if r["recovered"]]
    peaks = [r["peak_lateral_deviation_m"] for r in done]
    worst = done[int(np.argmax(peaks))] if done else None
    statuses: dict[str, int] = {}
    for r in rows:
        statuses[r["status"]] = statuses.get(r["status"], 0) + 1
    return {
        "runs": len(rows), "finished": len(done), "errors": len(rows) - len(done),
        "recovered": len(good), "recovered_fraction": len(good) / len(done) if done else None,
        "ttr_p50": float(np.median([r["time_to_recovery_s"] for r in good])) if good else None,
        "peak_p90": float(np.percentile(peaks, 90)) if done else None,
        "worst_run_id": worst["run_id"] if worst else None,
        "statuses": dict(sorted(statuses.items())),
        "max_steer_rad": max(r["max_steer_rad"] for r in done) if done else None,
        "max_steer_rate_rad_s": max(r["max_steer_rate_rad_s"] for r in done) if done else None,
    }


def assert_statistics(got: dict, rows: list[dict]) -> None:
    want = expected(rows)
    for key in ("runs", "finished", "errors", "recovered", "worst_run_id", "statuses"):
        assert got[key] == want[key], key
    for key in ("recovered_fraction", "max_steer_rad", "max_steer_rate_rad_s"):
        assert got[key] == pytest.approx(want[key]), key
    assert got["time_to_recovery_s"]["p50"] == pytest.approx(want["ttr_p50"])
    assert got["peak_lateral_deviation_m"]["p90"] == pytest.approx(want["peak_p90"])


def test_a_group_a_grid_point_with_the_statistics_of_its_rows():
    table = results()
    result = summary(table, GRID)
    rows = table.to_pylist()
    assert_statistics(result, rows)
    # Plan order: the cartesian product of the grids in the file's order.
    assert [g["point"] for g in result["groups"]] == [
        {"control.kind": k, "vehicle.preset": p} for k in KINDS for p in PRESETS]
    for group in result["groups"]:
        point = group["point"]
        assert_statistics(group, [r for r in rows
                                  if all(r[k] == v for k, v in point.items())])
    assert sum(g["runs"] for g in result["groups"]) == result["runs"]
    assert sum(g["recovered"] for g in result["groups"]) == result["recovered"]


def test_without_grid_keys_the_summary_is_the_overall_one():
    table = results()
    plain = summary(table)
    assert "groups" not in plain and TOP <= set(plain)
    assert summary(table, {}) == plain
    grouped = summary(table, GRID)
    assert {k: v for k, v in grouped.items() if k not in ("groups", "paired")} == plain


def test_a_point_with_only_errors_and_a_table_without_steering_columns():
    table = results().drop(["max_steer_rad", "max_steer_rate_rad_s"])
    kind = pc.equal(table["control.kind"], "none")
    table = table.set_column(table.schema.get_field_index("status"), "status",
                             pc.if_else(kind, "error", table["status"]))
    result = summary(table, GRID)
    for group in result["groups"][:len(PRESETS)]:  # the "none" points
        assert group["finished"] == 0 and group["errors"] == group["runs"] == 40
        assert group["recovered_fraction"] is None and group["worst_run_id"] is None
        assert group["time_to_recovery_s"] == {"p50": None, "p90": None, "p99": None}
        assert "max_steer_rad" not in group and "max_steer_rate_rad_s" not in group
    assert "recovered -" in group_lines(result)[0] and "40 errors" in group_lines(result)[0]


def test_the_summary_with_groups_is_valid_json(tmp_path):
    write_json(tmp_path / "summary.json", summary(results(), GRID))
    assert len(json.loads((tmp_path / "summary.json").read_text())["groups"]) == 6


def test_a_terminal_line_a_group():
    result = summary(results(), GRID)
    lines = group_lines(result)
    assert len(lines) == 6 + len(result["paired"])
    g = result["groups"][4]
    low, high = (100 * v for v in g["intervals"]["recovered_fraction"]["ci95"])
    assert lines[4] == (
        f"control.kind=heuristic, vehicle.preset=commonroad_bmw_320i: recovered "
        f"{100 * g['recovered_fraction']:.1f} % ({g['recovered']} of {g['finished']}; "
        f"95 % CI {low:.1f} to {high:.1f} %), "
        f"median time to recovery {g['time_to_recovery_s']['p50']:.1f} s; peak deviation "
        f"within half a lane {100 * g['peak_within']['half_lane']:.1f} %, a lane "
        f"{100 * g['peak_within']['lane']:.1f} %, the road {100 * g['peak_within']['road']:.1f} %"
        + (f", {g['errors']} error" + ("s" if g["errors"] > 1 else "") if g["errors"] else ""))
    assert group_lines(summary(results())) == []


def test_single_run_points_are_pooled_over_the_key_of_most_values():
    """A SUMO batch of a run a seed and density: a line a density, not a line a run."""
    table = results(runs_a_point=1)  # 2 kinds x 3 presets, a run each
    result = summary(table, GRID)
    assert result["pooled"]["over"] == "vehicle.preset"
    lines = group_lines(result)
    assert lines[0] == "single runs, pooled over vehicle.preset:"
    assert len(lines) == 1 + len(KINDS)
    for kind, group in zip(KINDS, result["pooled"]["groups"], strict=True):
        assert group["point"] == {"control.kind": kind}
        assert_statistics(group, [r for r in table.to_pylist() if r["control.kind"] == kind])
    assert len(result["groups"]) == 6  # summary.json keeps every point
    one_kind = table.filter(pc.equal(table["control.kind"], "none"))
    assert group_lines(summary(one_kind, {"vehicle.preset": PRESETS})) == []  # one key, a run


def test_the_peak_deviation_within_half_a_lane_a_lane_and_the_road():
    """Shares of the finished runs (DESIGN §4): the model backend's 3.5 m lane and its road,
    1.5 lanes either side; a host's lane width and its road's edge where the runs give them."""
    table = results()
    rows = [r for r in table.to_pylist() if r["status"] != "error"]
    peaks = np.array([r["peak_lateral_deviation_m"] for r in rows])
    within = summary(table)["peak_within"]
    assert within["lane_width_m"] == 3.5
    for key, limit in (("half_lane", 1.75), ("lane", 3.5), ("road", 5.25)):
        assert within[key] == pytest.approx(np.mean(peaks <= limit)), key
    outcome = pa.array(["left_road" if i % 4 == 0 else "stopped_on_road"
                        for i in range(table.num_rows)])
    host = table.set_column(table.schema.get_field_index("outcome"), "outcome", outcome)
    host = host.append_column("lane_width_m", pa.array([3.2] * table.num_rows))
    rows = [r for r in host.to_pylist() if r["status"] != "error"]
    within = summary(host)["peak_within"]
    assert within["lane_width_m"] == 3.2
    assert within["lane"] == pytest.approx(np.mean(peaks <= 3.2))
    assert within["road"] == pytest.approx(np.mean([r["outcome"] != "left_road" for r in rows]))


@pytest.mark.parametrize(("count", "total", "text"), [
    (0, 10, "0.0"), (1, 20000, "<0.1"), (1999, 2000, ">99.9"), (2000, 2000, "100.0"),
    (1, 3, "33.3")])
def test_a_percentage_is_never_rounded_to_0_or_100_it_is_not(count, total, text):
    assert percent(count, total) == text


def png_size(path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data.startswith(b"\x89PNG")
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def test_grid_keys_give_a_panel_map_and_a_bar_chart(tmp_path):
    written = figures(results(), KEYS, tmp_path, "hand-built", GRID)
    assert [p.name for p in written] == [
        "recovery_map.png", "recovered_fraction.png", "histograms.png"]
    for path in written:
        png_size(path)
    # Six panels in 3 x 2: wider than tall.
    width, height = png_size(tmp_path / "recovery_map.png")
    assert width > height


def test_twelve_grid_points_and_one_sampled_key(tmp_path):
    kinds = ["none", "brake", "heuristic", "feedback"]
    table = results(runs_a_point=30, kinds=kinds).drop(["collision.wz0"])
    grid = {"control.kind": kinds, "vehicle.preset": PRESETS}
    written = figures(table, ["collision.vy0", "control.kind", "vehicle.preset"], tmp_path,
                      "twelve", grid)
    assert len(summary(table, grid)["groups"]) == 12
    assert [p.name for p in written] == [
        "recovery_map.png", "recovered_fraction.png", "histograms.png"]
    width, height = png_size(tmp_path / "recovery_map.png")  # 4 x 3 panels
    assert 1.1 < width / height < 1.8


def test_without_grid_keys_the_figures_are_the_single_map_and_histograms(tmp_path):
    table = results().drop(["control.kind", "vehicle.preset"])
    written = figures(table, ["collision.vy0", "collision.wz0"], tmp_path, "plain")
    assert [p.name for p in written] == ["recovery_map.png", "histograms.png"]
    assert not (tmp_path / "recovered_fraction.png").exists()


def test_only_grid_keys_map_the_grid_itself(tmp_path):
    table = results().drop(["collision.vy0", "collision.wz0"])
    written = figures(table, ["control.kind", "vehicle.preset"], tmp_path, "grid only", GRID)
    assert [p.name for p in written] == [
        "recovery_map.png", "recovered_fraction.png", "histograms.png"]


# One real batch: 2 control kinds x 20 impacts near the one the Case 2 preset is tuned for.
REAL_RUNS = 20


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("kinds")
    exp = write_experiment(tmp, f'runs = {REAL_RUNS}\nseed = 3\n[vary]\n'
                           '"collision.vy0" = {uniform = [9.0, 11.0]}\n'
                           '"collision.wz0" = {uniform = [0.3, 0.4]}\n'
                           '"control.kind" = {grid = ["none", "heuristic"]}\n',
                           base=str(SCENARIOS / "paper_case2_generalized.toml"))
    r = run_cli("batch", exp, "-o", tmp / "out", "--workers", "2")
    assert r.returncode == 0, r.stderr
    return tmp / "out", r.stdout


def test_a_real_batch_groups_as_its_results_filter(real):
    folder, _ = real
    result = json.loads((folder / "summary.json").read_text())
    table = pq.read_table(folder / "results.parquet")
    assert table.num_rows == 2 * REAL_RUNS and TOP <= set(result)
    assert [g["point"] for g in result["groups"]] == [
        {"control.kind": "none"}, {"control.kind": "heuristic"}]
    rows = table.to_pylist()
    for group in result["groups"]:
        kind = group["point"]["control.kind"]
        assert_statistics(group, [r for r in rows if r["control.kind"] == kind])
    none, heuristic = result["groups"]
    assert none["runs"] == heuristic["runs"] == REAL_RUNS
    # The paper's preset recovers near its own impact; without control nothing does.
    assert none["recovered"] == 0 < heuristic["recovered"]
    assert heuristic["max_steer_rad"] > 0.0 == none["max_steer_rad"]
    for png in ("recovery_map.png", "recovered_fraction.png", "histograms.png"):
        png_size(folder / png)


def test_the_cli_prints_a_line_a_group(real):
    folder, stdout = real
    lines = stdout.splitlines()
    result = json.loads((folder / "summary.json").read_text())
    assert lines[1:] == [f"  {line}" for line in group_lines(result)]
    assert lines[1].startswith("  control.kind=none: recovered 0.0 % (0 of 20; 95 % CI 0.0 to "
                               "16.1 %), median time to recovery -")


def finite_or_null(value) -> bool:
    if isinstance(value, dict):
        return all(finite_or_null(v) for v in value.values())
    if isinstance(value, list):
        return all(finite_or_null(v) for v in value)
    return not isinstance(value, float) or np.isfinite(value)


def test_a_real_batch_gives_each_answer_its_interval_and_compares_on_the_same_draws(real):
    folder, _ = real
    result = json.loads((folder / "summary.json").read_text())
    assert finite_or_null(result)
    assert result["interval_methods"]["seed"] == 3
    for group in result["groups"]:
        rec = group["intervals"]["recovered_fraction"]
        assert rec["estimate"] == group["recovered_fraction"] and rec["n"] == REAL_RUNS
        low, high = rec["ci95"]
        assert low <= rec["estimate"] <= high
        peak = group["intervals"]["peak_lateral_deviation_m_median"]
        assert peak["estimate"] == pytest.approx(group["peak_lateral_deviation_m"]["p50"])
        assert peak["ci95"][0] <= peak["estimate"] <= peak["ci95"][1]
    (c,) = result["paired"]
    assert c["a"] == {"control.kind": "none"} and c["b"] == {"control.kind": "heuristic"}
    assert c["pairs"] == REAL_RUNS and c["recovered"]["a_only"] == 0
    heuristic = result["groups"][1]["recovered"]
    assert c["recovered"]["b_only"] == heuristic  # "none" recovers no draw
    assert c["recovered"]["difference"] == pytest.approx(heuristic / REAL_RUNS)
    report = (folder / "report.md").read_text()
    assert "## Paired, on the same draws (b − a)" in report
    assert "| none | heuristic | 20 |" in report
    assert "report.md" in json.loads((folder / ".postcrash.json").read_text())["files"]


def test_resuming_a_finished_batch_writes_its_summary_and_report_again(real, tmp_path):
    """An older batch's folder (no report.md, none in its marker) gains them by --resume,
    with the same numbers bit for bit."""
    import shutil

    folder = tmp_path / "old"
    shutil.copytree(real[0], folder)
    summary_before = (folder / "summary.json").read_bytes()
    report_before = (folder / "report.md").read_bytes()
    (folder / "report.md").unlink()
    mark = json.loads((folder / ".postcrash.json").read_text())
    mark["files"].remove("report.md")
    (folder / ".postcrash.json").write_text(json.dumps(mark))
    r = run_cli("batch", real[0].parent / "experiment.toml", "-o", folder, "--resume")
    assert r.returncode == 0, r.stderr
    assert (folder / "summary.json").read_bytes() == summary_before
    assert (folder / "report.md").read_bytes() == report_before
    assert "report.md" in json.loads((folder / ".postcrash.json").read_text())["files"]


def test_impacts_on_wrecks_are_counted_by_how_long_they_were_in_sight():
    """Every impact record on a standing wreck counts; those whose striker had the wreck ahead
    in a lane it covers for 2 s or more count again; an impact on no wreck (null) does not."""
    import json

    import pyarrow as pa

    from postcrash.batch.report import wreck_impacts

    runs = [[{"wreck_in_sight_s": None}, {"wreck_in_sight_s": 0.4}],
            [{"wreck_in_sight_s": 2.0}, {"wreck_in_sight_s": 7.5}, {"wreck_in_sight_s": 1.99}],
            []]
    table = pa.table({"collisions_json": [json.dumps(r) for r in runs] + [None]})
    assert wreck_impacts(table) == {"impacts_on_wrecks": 4, "impacts_on_wrecks_in_sight_2s": 2}
    assert wreck_impacts(pa.table({"x": [1]})) == {}
