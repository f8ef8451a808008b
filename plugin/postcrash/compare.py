"""One scenario under several controllers: the same traffic and the same impact, a run each,
and one figure of them all (``postcrash run SCENARIO -o DIR --compare KIND``)."""

from __future__ import annotations

import typing
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from postcrash.errors import InputError
from postcrash.outputs import output_dir, write_json
from postcrash.runner import RunResult, run_scenario, write_run
from postcrash.scenario import ControlSection, Scenario

# The kinds a scenario's [control] takes, from its schema.
KINDS = typing.get_args(ControlSection.model_fields["kind"].annotation)


def kinds_of(scenario: Scenario, text: str) -> list[str]:
    """The control kinds ``--compare`` names, the scenario's own first."""
    named = [k.strip() for k in text.split(",") if k.strip()]
    for kind in named:
        if kind not in KINDS:
            raise InputError(f"--compare {text}: {kind!r} is not a control kind; expected a "
                             f"comma-separated list of {', '.join(KINDS)}")
    kinds = list(dict.fromkeys([scenario.control.kind, *named]))
    if len(kinds) < 2:
        raise InputError(f"--compare {text}: the scenario's own kind is {kinds[0]!r}; expected "
                         "another kind to compare it with")
    return kinds


def compare_to(scenarios: Mapping[str, Scenario], target: Path, source: str = "scenario",
               progress=None, overwrite: bool = False) -> dict[str, RunResult]:
    """Run each scenario into ``target/<kind>/`` and draw them in ``target/run.png``, all or
    nothing; ``comparison.json`` holds each run's metrics and the impacts its plot marks, by
    kind."""
    results: dict[str, RunResult] = {}
    with output_dir(target, "run", overwrite) as folder:
        for kind, scenario in scenarios.items():
            (folder / kind).mkdir()
            results[kind] = run_scenario(scenario, folder / kind, source, progress)
            write_run(results[kind], folder / kind)
        name = next(iter(scenarios.values())).name
        marked = plot_comparison(results, f"{name}: the same impact in the same traffic",
                                 folder / "run.png")
        write_json(folder / "comparison.json", {
            kind: {"metrics": r.metrics, "plotted_impacts": marked[kind]}
            for kind, r in results.items()})
    return results


def _path_line(trajectory: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The reference path under a run: its position less the lateral error along the path's
    normal (the path's heading is the body's less the heading error)."""
    psi_path = trajectory["psi"] - trajectory["heading_error"]
    e_y = trajectory["lateral_error"]
    return trajectory["x"] + e_y * np.sin(psi_path), trajectory["y"] - e_y * np.cos(psi_path)


def plot_comparison(results: Mapping[str, RunResult], title: str,
                    path: Path) -> dict[str, list[dict]]:
    """Each run's lateral error against time and its path seen from above, the reference
    path beneath, and every impact after the injected one marked where it was (and, the
    struck vehicle's, when). Returns the impacts it marked, by kind: collisions.parquet's."""
    from postcrash.plots import plt

    fig, (ax_t, ax_xy) = plt.subplots(2, 1, figsize=(12, 8))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    marked: dict[str, list[dict]] = {kind: [] for kind in results}
    longest = max((r.trajectory for r in results.values() if r.trajectory is not None),
                  key=lambda tr: len(tr["t"]), default=None)
    if longest is not None:
        px, py = _path_line(longest)
        ax_xy.plot(px, py, color="0.4", lw=0.8, ls=":", label="reference path")
    for i, ((kind, result), colour) in enumerate(zip(results.items(), colours, strict=False)):
        tr, m = result.trajectory, result.metrics
        size = 14 - 4 * min(i, 2)  # the first run's marks larger, so none hides another's
        if tr is None:
            continue
        verdict = {True: "recovered", False: "not recovered", None: "unknown"}[m["recovered"]]
        label = (f"{kind}: {verdict}, peak {m['peak_lateral_deviation_m']:.2f} m, "
                 f"{m['status']}")
        ax_t.plot(tr["t"], tr["lateral_error"], color=colour, label=label)
        ax_xy.plot(tr["x"], tr["y"], color=colour, label=kind)
        ax_t.plot(tr["t"][0], tr["lateral_error"][0], "*", ms=size + 4, color=colour)
        ax_xy.plot(tr["x"][0], tr["y"][0], "*", ms=size + 4, color=colour)
        vehicle = m.get("vehicle", "ego")
        t0 = m.get("impact_time_s") or 0.0
        for row in result.collisions or []:
            if row["impact"] == "primary":
                continue
            marked[kind].append({k: row[k] for k in ("time_s", "vehicle_a", "vehicle_b")})
            ax_xy.plot(row["contact_x"], row["contact_y"], "X", ms=size, color=colour,
                       markeredgecolor="k")
            if vehicle not in (row["vehicle_a"], row["vehicle_b"]):
                continue
            t = row["time_s"] - t0
            e = float(np.interp(t, tr["t"], tr["lateral_error"]))
            other = row["vehicle_b"] if row["vehicle_a"] == vehicle else row["vehicle_a"]
            ax_t.plot(t, e, "X", ms=size, color=colour, markeredgecolor="k")
            ax_t.annotate(other, (t, e), xytext=(6, 6), textcoords="offset points", fontsize=8)
    ax_t.plot([], [], "k*", ms=10, ls="none", label="the injected impact")
    ax_t.plot([], [], "X", ms=9, color="w", markeredgecolor="k", ls="none",
              label="a secondary impact (postcrash's contacts)")
    ax_t.set(xlabel="t since the impact [s]", ylabel="lateral error e_y [m]", title=title)
    ax_xy.set(xlabel="x [m]", ylabel="y [m]", title="the struck vehicle's path from above")
    for ax in (ax_t, ax_xy):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return marked
