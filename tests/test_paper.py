import json

import pytest

from postcrash.paper import DESIGN_MAX_EY_10_20

PNG = b"\x89PNG\r\n\x1a\n"
FIGURES = ["fig2_inputs.png", "fig3_case1_states.png", "fig4_case1_path.png",
           "fig5_case2_states.png", "fig6_case2_path.png"]


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    from .conftest import run_cli

    out = tmp_path_factory.mktemp("paper") / "out"
    r = run_cli("paper", "-o", out)
    assert r.returncode == 0, r.stderr
    return out


def rows(paper):
    return {row["run"]: row for row in json.loads((paper / "summary.json").read_text())}


def test_controlled_runs_reproduce_design_figures(paper):
    by_name = rows(paper)
    for (case, model), expected in DESIGN_MAX_EY_10_20.items():
        row = by_name[f"paper-case{case}-{model}"]
        assert row["recovered"] is True
        assert abs(row["max_abs_ey_10_20_m"] - expected) <= 0.05


def test_uncontrolled_runs_behave_as_the_paper_says(paper):
    by_name = rows(paper)
    for model in ("generalized", "reference"):
        case1 = by_name[f"paper-case1-{model}-uncontrolled"]
        assert abs(case1["psi_end_rad"]) < 1e-3
        assert 2.1 < case1["y_end_m"] < 2.4
        assert case1["recovered"] is False
        case2 = by_name[f"paper-case2-{model}-uncontrolled"]
        assert abs(case2["y_end_m"]) > 10.0


def test_figures_table_and_run_folders(paper):
    for name in FIGURES:
        data = (paper / name).read_bytes()
        assert data.startswith(PNG) and len(data) > 20_000, name
    table = (paper / "metrics.md").read_text()
    assert table.count("\n| paper-case") == 8
    runs = sorted(p.name for p in (paper / "runs").iterdir())
    assert len(runs) == 8
    for run in runs:
        assert (paper / "runs" / run / "metrics.json").exists()
        assert (paper / "runs" / run / "trajectory.parquet").exists()
