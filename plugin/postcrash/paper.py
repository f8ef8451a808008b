"""Reproduce the paper: its two cases on both models, with and without control (Figs. 2-6)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from postcrash.outputs import output_dir, write_json
from postcrash.plots import Curve, plot_inputs, plot_paths, plot_states
from postcrash.runner import RunResult, run_scenario, write_run
from postcrash.scenario import Scenario, validate

# Impact of each case at vx0 = 30 m/s: (vy0 [m/s], wz0 [rad/s]).
CASES = {1: (20.0, 0.0), 2: (10.0, 0.35)}
MODELS = {"generalized": "generalized", "reference": "reference_3dof"}
# The paper's legend suffixes: g/m the generalized/reference (MATLAB) model, _c with control.
LEGEND = {("generalized", True): "g_c", ("generalized", False): "g",
          ("reference", True): "m_c", ("reference", False): "m"}

# max |e_y| over t in [10 s, 20 s] with control, from an independent implementation (DOP853,
# rtol 1e-10) of the same readings of the paper (DESIGN §3.2); the reproduction is checked
# against them in the report.
DESIGN_MAX_EY_10_20 = {(1, "generalized"): 0.10, (1, "reference"): 0.14,
                       (2, "generalized"): 0.23, (2, "reference"): 0.41}
CHECK_WINDOW_S = (10.0, 20.0)


def scenario_name(case: int, model: str, controlled: bool) -> str:
    return f"paper-case{case}-{model}" + ("" if controlled else "-uncontrolled")


def paper_scenario(case: int, model: str, controlled: bool) -> Scenario:
    vy0, wz0 = CASES[case]
    control = {"preset": f"paper-case{case}-{model}"}
    if not controlled:
        control["kind"] = "none"
    return validate({
        "name": scenario_name(case, model, controlled),
        "model": {"name": MODELS[model]},
        "collision": {"vx0": 30.0, "vy0": vy0, "wz0": wz0},
        "control": control,
    }, f"paper case {case}")


def max_abs_in_window(trajectory: dict[str, np.ndarray], key: str,
                      window: tuple[float, float]) -> float:
    t = trajectory["t"]
    inside = (t >= window[0] - 1e-9) & (t <= window[1] + 1e-9)
    return float(np.abs(trajectory[key][inside]).max())


def reproduce(target: Path, overwrite: bool = False) -> list[RunResult]:
    runs: dict[tuple[int, str, bool], RunResult] = {}
    for case in CASES:
        for model in MODELS:
            for controlled in (True, False):
                scenario = paper_scenario(case, model, controlled)
                runs[case, model, controlled] = run_scenario(scenario)
    with output_dir(target, "paper", overwrite) as folder:
        for (case, model, controlled), result in runs.items():
            run_folder = folder / "runs" / scenario_name(case, model, controlled)
            run_folder.mkdir(parents=True)
            write_run(result, run_folder)
        _figures(runs, folder)
        rows = _report_rows(runs)
        (folder / "metrics.md").write_text(_markdown(rows), encoding="utf-8")
        write_json(folder / "summary.json", rows)
    return list(runs.values())


def _figures(runs: dict, folder: Path) -> None:
    styles = {"generalized": "-", "reference": "--"}
    inputs = [Curve(f"Case {case}, {LEGEND[model, True]}", runs[case, model, True].trajectory,
                    styles[model]) for case in CASES for model in MODELS]
    plot_inputs(inputs, "Fig. 2: steering and tractive-force functions, Cases 1 and 2",
                folder / "fig2_inputs.png")
    figure = {1: (3, 4), 2: (5, 6)}
    for case, (fig_states, fig_path) in figure.items():
        vy0, wz0 = CASES[case]
        impact = f"vx0 = 30 m/s, vy0 = {vy0:g} m/s, wz0 = {wz0:g} rad/s"
        curves = [Curve(LEGEND[model, controlled], runs[case, model, controlled].trajectory,
                        styles[model] if controlled else ":")
                  for model in MODELS for controlled in (False, True)]
        plot_states(curves, f"Fig. {fig_states}: Case {case} states ({impact})",
                    folder / f"fig{fig_states}_case{case}_states.png")
        plot_paths(curves, f"Fig. {fig_path}: Case {case} post-collision path ({impact})",
                   folder / f"fig{fig_path}_case{case}_path.png")


def _report_rows(runs: dict) -> list[dict]:
    rows = []
    for (case, model, controlled), result in runs.items():
        m = result.metrics
        row = {"run": result.scenario.name, "case": case, "model": MODELS[model],
               "control": "heuristic" if controlled else "none",
               "max_abs_ey_10_20_m": max_abs_in_window(result.trajectory, "lateral_error",
                                                        CHECK_WINDOW_S),
               "y_end_m": float(result.trajectory["y"][-1]),
               "psi_end_rad": float(result.trajectory["psi"][-1]), **m}
        if controlled:
            row["design_max_abs_ey_10_20_m"] = DESIGN_MAX_EY_10_20[case, model]
        rows.append(row)
    return rows


def _fmt(v: object) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _markdown(rows: list[dict]) -> str:
    header = ["run", "model", "control", "recovered", "time to recovery [s]",
              "peak \\|e_y\\| [m]", "max \\|e_y\\| 10-20 s [m]", "DESIGN §3.2 [m]", "y(20 s) [m]",
              "ψ(20 s) [rad]", "peak wz [rad/s]", "peak sideslip [rad]", "min speed [m/s]",
              "max δs [rad]", "max δs rate [rad/s]", "max F_xt [N]", "status"]
    keys = ["run", "model", "control", "recovered", "time_to_recovery_s",
            "peak_lateral_deviation_m", "max_abs_ey_10_20_m", "design_max_abs_ey_10_20_m",
            "y_end_m", "psi_end_rad", "peak_yaw_rate_rad_s", "peak_sideslip_rad",
            "min_speed_mps", "max_steer_rad", "max_steer_rate_rad_s", "max_tractive_force_n",
            "status"]
    lines = ["# Paper reproduction: recovery metrics of every run", "",
             "vx0 = 30 m/s; Case 1: vy0 = 20 m/s, wz0 = 0; Case 2: vy0 = 10 m/s, "
             "wz0 = 0.35 rad/s. RK4 at 1 ms, logged every 10 ms. Recovery: |e_y| <= 0.5 m, "
             "|e_psi| <= 2 deg, |wz| <= 0.05 rad/s, held >= 2 s.", "",
             "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        lines.append("| " + " | ".join(_fmt(row.get(k)) for k in keys) + " |")
    return "\n".join(lines) + "\n"
