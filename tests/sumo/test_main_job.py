"""The README's main job runs as printed, prints what the README quotes, and its printed
counts, metrics.json, collisions.parquet and run.png tell one story."""

import json
import re
import shlex

import pyarrow.parquet as pq
import pytest

from ..conftest import REPO, run_cli
from ..docs_blocks import blocks

README = REPO / "README.md"


def _main_job() -> list[str]:
    """The postcrash part of the README's first command, as printed."""
    first = blocks(README)[0].code.splitlines()[0]
    command = first.split(" && ")[-1]
    assert command.startswith(".venv/bin/postcrash run "), command
    return shlex.split(command)[1:]


def _quoted_output() -> str:
    """The README's text block of what the main job prints."""
    text = README.read_text(encoding="utf-8")
    section = text[text.index("The main job prints"):]
    return next(b.code for b in blocks(README) if b.language == "text" and b.code in section)


@pytest.fixture(scope="module")
def main_job(tmp_path_factory):
    cwd = tmp_path_factory.mktemp("user")
    for name in ("scenarios", "networks"):
        (cwd / name).symlink_to(REPO / name)
    r = run_cli(*_main_job(), cwd=cwd)
    assert r.returncode == 0, r.stderr
    return cwd / "out" / "sumo_case1", r


def test_it_prints_what_the_readme_quotes(main_job):
    _, r = main_job
    assert r.stdout == _quoted_output()


def test_no_sumo_collision_warning_reaches_the_console(main_job):
    _, r = main_job
    assert "collision with vehicle" not in r.stderr


def test_the_printed_counts_are_the_records_and_the_plot(main_job):
    folder, r = main_job
    comparison = json.loads((folder / "comparison.json").read_text())
    assert list(comparison) == ["heuristic", "feedback"]
    lines = r.stdout.splitlines()
    for kind, line in zip(comparison, lines, strict=False):
        metrics = json.loads((folder / kind / "metrics.json").read_text())
        rows = pq.read_table(folder / kind / "collisions.parquet").to_pylist()
        later = [x for x in rows if x["impact"] != "primary"]
        printed = int(re.search(r"then (\d+) secondary impacts?", line).group(1))
        assert printed == len(later) == metrics["secondary_impacts"] > 0
        assert comparison[kind]["metrics"] == metrics
        plotted = comparison[kind]["plotted_impacts"]
        assert plotted == [{k: x[k] for k in ("time_s", "vehicle_a", "vehicle_b")}
                           for x in later]
        # The impulses' pulse on its own (the tyres' lateral acceleration is apart from it).
        ego_dv = max(x[f"{n}_delta_v_mps"] for x in rows for n in "ab"
                     if x[f"vehicle_{n}"] == "ego")
        assert metrics["peak_impact_accel_g"] == pytest.approx(ego_dv / (0.2 * 9.80665))
        for x in later:  # each one named in the line, with its time
            other = x["vehicle_b"] if x["vehicle_a"] == "ego" else x["vehicle_a"]
            assert f"with {other} at {x['time_s']:.2f} s" in line
    assert (folder / "run.png").stat().st_size > 20_000


def _same_run(recorded: dict, metrics: dict) -> bool:
    """Whether the recorded numbers are this run's, each float to 1e-9 of itself: the same code
    gives the same run bit for bit on one machine, but not on two. Measured: this run's
    peak lateral deviation read 1.710231931859152 m on the machine that made figures.json
    and 1.710231931859144 m on another (an AMD EPYC), the same wheels and lock; numpy's
    AVX-512 kernels and the numba kernels' target CPU were not the cause. A changed
    result moves far more than 1e-9."""
    return {k: pytest.approx(v, rel=1e-9, abs=1e-12) if isinstance(v, float) else v
            for k, v in recorded.items()} == {k: metrics[k] for k in recorded}


def test_the_docs_figures_numbers_are_this_run_s(main_job):
    """docs/figures/figures.json (scripts/docs_figures.py --only sumo) is this run."""
    folder, _ = main_job
    recorded = json.loads((REPO / "docs" / "figures" / "figures.json").read_text())
    for kind, numbers in recorded["sumo_case1_compare"].items():
        metrics = json.loads((folder / kind / "metrics.json").read_text())
        assert _same_run(numbers, metrics), (kind, numbers, metrics)
    # The single run of docs/sumo.md's figure is the heuristic's run of the main job.
    heuristic = json.loads((folder / "heuristic" / "metrics.json").read_text())
    assert _same_run(recorded["sumo_case1"], heuristic)
