"""Make the documentation's figures (docs/figures/) from runs and experiments, not by hand.

    python scripts/docs_figures.py [--only NAME ...]

Each figure is the output of a postcrash command (a control kind's is drawn here from its run's
trajectory), copied into docs/figures/ and, above 300 KB, reduced to a palette PNG. The runs
are small (a few minutes on one core in all): the paper's cases, Case 1 under each control kind,
two SUMO runs, and the controllers experiment without its `tuned` kind (whose 2000 impacts take
about 17 min at 0.5 s a run), on one worker; the side impacts' first 200 under every kind (2
workers) beside the oracle's records of them (docs/figures/side_impacts_oracle.jsonl: made by
scripts/bench_optimal.py, hours on one core, and kept in the repository; the impacts it lacks
are solved and added); and the
multiple-event study (``--only study``:
scenarios/experiments/multi_event.toml, 1040 SUMO runs on 2 workers, its paired table into
docs/impacts.md). The figures' numbers go to docs/figures/figures.json, which the pages quote.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
from PIL import Image

REPO = Path(__file__).resolve().parent.parent
FIGURES = REPO / "docs" / "figures"
MAX_BYTES = 300_000

# The controllers experiment (scenarios/experiments/controllers.toml) but its tuned kind: the
# same 2000 impacts, drawn by the same seed, for the other four kinds.
CONTROLLERS = """\
base = "{base}"
runs = 2000
seed = 2024

[vary]
"collision.vy0" = {{uniform = [0.0, 20.0]}}
"collision.wz0" = {{uniform = [-0.4, 0.4]}}
"control.kind" = {{grid = ["none", "brake", "heuristic", "feedback"]}}
"""

# scenarios/experiments/side_impacts.toml with the oracle's 200 impacts a kind instead of 2000,
# and the oracle's records of them: scripts/bench_optimal.py's, kept in the repository (a solve
# takes 20 s to 10 min: a new checkout should not make them again).
SIDE_IMPACTS_RUNS = 200
ORACLE_RECORDS = FIGURES / "side_impacts_oracle.jsonl"
LANE_M = 3.2  # m: "within 3.2 m", a narrow lane (the batch summary's lane is the road's)


def postcrash(*args: str) -> None:
    command = [sys.executable, "-m", "postcrash", *map(str, args)]
    print("$ postcrash", " ".join(map(str, args)), flush=True)
    start = time.monotonic()
    subprocess.run(command, check=True, cwd=REPO)
    print(f"  {time.monotonic() - start:.0f} s", flush=True)


def keep(source: Path, name: str) -> None:
    """Copy a figure into docs/figures/, a palette PNG if it is too big."""
    target = FIGURES / name
    shutil.copyfile(source, target)
    if target.stat().st_size > MAX_BYTES:
        Image.open(target).convert("RGB").quantize(colors=128).save(target, optimize=True)
    print(f"  docs/figures/{name}: {target.stat().st_size // 1000} KB", flush=True)


def paper(tmp: Path, numbers: dict) -> None:
    postcrash("paper", "-o", tmp / "paper")
    keep(tmp / "paper" / "fig2_inputs.png", "paper_fig2_inputs.png")
    for png in sorted((tmp / "paper").glob("fig*_case*_path.png")):
        keep(png, f"paper_{png.name}")


def sumo(tmp: Path, numbers: dict) -> None:
    """The README's main job (the paper's law and the feedback controller on the same impact
    in the same traffic), its single run, and the feedback controller on a .sumocfg of the
    user's (the TraCI-loop example's scenario)."""
    fields = ("recovered", "time_to_recovery_s", "peak_lateral_deviation_m", "status",
              "impacts", "secondary_impacts", "vehicles_involved", "expected_mais3_occupants")
    postcrash("run", "scenarios/sumo_case1.toml", "-o", tmp / "main", "--compare", "feedback")
    keep(tmp / "main" / "run.png", "sumo_case1_compare.png")
    comparison = json.loads((tmp / "main" / "comparison.json").read_text())
    numbers["sumo_case1_compare"] = {kind: {k: run["metrics"][k] for k in fields}
                                     for kind, run in comparison.items()}
    for name in ("sumo_case1", "sumo_config"):
        postcrash("run", f"scenarios/{name}.toml", "-o", tmp / name)
        keep(tmp / name / "run.png", f"{name}_run.png")
        metrics = json.loads((tmp / name / "metrics.json").read_text())
        numbers[name] = {k: metrics[k] for k in ("recovered", "time_to_recovery_s",
                                                 "peak_lateral_deviation_m",
                                                 "secondary_collisions")}


# A figure a control kind: the paper's Case 1 (model backend) under it, beside no control; and
# the wheel brakes (ESC) on and off after scenarios/side_impact.toml's striker hits 1.5 m ahead
# of the CG, which spins the ego. A figure: (scenario, its lines: (run, label, --set values)).
CASE1 = "scenarios/paper_case1_generalized.toml"
SPIN = ["collision.striker.offset_m=1.5"]
KIND_FIGURES = {
    "none": (CASE1, [("none", "none", ["control.kind=none"])]),
    "heuristic": (CASE1, [("heuristic", "heuristic (Case 1 preset)", [])]),
    "brake": (CASE1, [("brake", "brake", ["control.kind=brake"])]),
    "feedback": (CASE1, [("feedback", "feedback", ["control.kind=feedback"])]),
    "tuned": (CASE1, [("tuned", "tuned (from the Case 1 preset)", ["control.kind=tuned"])]),
    "wheel_brakes": ("scenarios/side_impact.toml", [
        ("spin_esc", "feedback, ESC", SPIN),
        ("spin_no_wheel_brakes", "feedback, no wheel brakes",
         [*SPIN, "control.wheel_brakes=false"])]),
}
KIND_FIELDS = ("recovered", "time_to_recovery_s", "peak_lateral_deviation_m",
               "peak_yaw_rate_rad_s", "max_steer_rad", "status")


def kinds(tmp: Path, numbers: dict) -> None:
    """A run a control kind: its lateral error and its steering (the wheel brakes' figure:
    its yaw rate) against time, Case 1's uncontrolled run beneath in grey."""
    import pyarrow.parquet as pq

    from postcrash.plots import plt

    runs: dict[str, tuple[dict, dict]] = {}
    for scenario, lines in KIND_FIGURES.values():
        for name, _, sets in lines:
            folder = tmp / "kinds" / name
            postcrash("run", scenario, "-o", folder, *[a for v in sets for a in ("--set", v)])
            runs[name] = (pq.read_table(folder / "trajectory.parquet").to_pydict(),
                          json.loads((folder / "metrics.json").read_text()))
    numbers["kinds"] = {name: {k: m[k] for k in KIND_FIELDS} for name, (_, m) in runs.items()}
    for figure, (scenario, lines) in KIND_FIGURES.items():
        spin = scenario != CASE1
        fig, (ax_e, ax_s) = plt.subplots(1, 2, figsize=(11, 3.6))
        if not spin and figure != "none":
            tr = runs["none"][0]
            ax_e.plot(tr["t"], tr["lateral_error"], color="0.6", lw=1, label="none")
        for name, label, _ in lines:
            tr, m = runs[name]
            when = m["time_to_recovery_s"]
            verdict = f"recovered at {when:.2f} s" if m["recovered"] else "not recovered"
            line, = ax_e.plot(tr["t"], tr["lateral_error"], label=f"{label}: {verdict}, "
                              f"peak {m['peak_lateral_deviation_m']:.2f} m")
            second = tr["wz"] if spin else [d * 57.29578 for d in tr["steer"]]
            ax_s.plot(tr["t"], second, color=line.get_color(), label=label)
            if m["recovered"]:
                ax_e.axvline(when, color=line.get_color(), lw=0.8, ls=":")
        if spin:  # the run without wheel brakes slides on for 100 m
            ax_e.set_ylim(-6, 6)
            title = "wheel brakes: a striker 1.5 m ahead of the CG (side_impact.toml)"
        else:
            title = f"control.kind = {figure!r}: the paper's Case 1"
        ax_e.set(xlabel="t since the impact [s]", ylabel="lateral error e_y [m]", title=title)
        ax_s.set(xlabel="t since the impact [s]",
                 ylabel="yaw rate wz [rad/s]" if spin else "steering δ [deg]",
                 title="yaw rate" if spin else "steering")
        for ax in (ax_e, ax_s):
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(tmp / f"kind_{figure}.png", dpi=100)
        plt.close(fig)
        keep(tmp / f"kind_{figure}.png", f"controllers_kind_{figure}.png")


def controllers(tmp: Path, numbers: dict) -> None:
    experiment = tmp / "controllers.toml"
    base = REPO / "scenarios" / "paper_case2_generalized.toml"
    experiment.write_text(CONTROLLERS.format(base=base.as_posix()))
    postcrash("batch", experiment, "-o", tmp / "controllers", "--workers", "1")
    keep(tmp / "controllers" / "recovered_fraction.png", "controllers_recovered_fraction.png")
    keep(tmp / "controllers" / "recovery_map.png", "controllers_recovery_map.png")
    numbers["controllers"] = groups(tmp / "controllers" / "summary.json")


def side_impacts(tmp: Path, numbers: dict) -> None:
    source = REPO / "scenarios" / "experiments" / "side_impacts.toml"
    text = source.read_text(encoding="utf-8")
    text = text.replace('base = "../side_impact.toml"',
                        f'base = "{(REPO / "scenarios" / "side_impact.toml").as_posix()}"')
    text = text.replace("runs = 2000", f"runs = {SIDE_IMPACTS_RUNS}")
    experiment = tmp / "side_impacts.toml"
    experiment.write_text(text)
    postcrash("batch", experiment, "-o", tmp / "side_impacts", "--workers", "2")
    if np.isnan(oracle_peaks(SIDE_IMPACTS_RUNS)).any():  # the impacts it lacks, added
        command = [sys.executable, str(REPO / "scripts" / "bench_optimal.py"), "--no-paper",
                   "--impacts", str(SIDE_IMPACTS_RUNS), "--out", str(ORACLE_RECORDS), "--append"]
        print("$", " ".join(command[1:]), flush=True)
        subprocess.run(command, check=True, cwd=REPO)
    table = pq.read_table(tmp / "side_impacts" / "results.parquet")
    numbers["side_impacts"] = by_delta_v(table, oracle_peaks(SIDE_IMPACTS_RUNS),
                                         FIGURES / "side_impacts_by_delta_v.png")


def oracle_peaks(runs: int) -> np.ndarray:
    """The oracle's peak lateral deviation of each of the first ``runs`` side impacts, by
    sample (its records are the feedback's runs of the 2000-run experiment: index 6000 + the
    sample); NaN where it has none."""
    peaks = np.full(runs, np.nan)
    if not ORACLE_RECORDS.exists():
        return peaks
    for line in ORACLE_RECORDS.read_text(encoding="utf-8").splitlines():
        record = json.loads(line)
        sample = int(record["label"].split("-")[1]) % 2000
        if sample < runs:
            peaks[sample] = record["peak_lateral_deviation_m"]
    return peaks


def by_delta_v(table, oracle: np.ndarray, path: Path) -> dict:
    """The share of impacts whose peak deviation is within 3.2 m and its median, by the impact's
    delta-V (bins of 2 m/s), a line a control kind and one for the oracle, on the same impacts:
    one figure, and its numbers."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = len(oracle)
    kinds = list(dict.fromkeys(table["control.kind"].to_pylist()))
    index = table["index"].to_numpy()
    kind_of = np.array(table["control.kind"].to_pylist())
    peak = table["peak_lateral_deviation_m"].to_numpy(zero_copy_only=False)
    dv = table["delta_v_mps"].to_numpy(zero_copy_only=False)
    samples = index % runs
    delta_v = np.full(runs, np.nan)
    delta_v[samples] = dv
    lines = {}
    for kind in kinds:
        here = kind_of == kind
        line = np.full(runs, np.nan)
        line[samples[here]] = peak[here]
        lines[kind] = line
    have = np.isfinite(oracle)
    lines["oracle"] = oracle
    edges = np.arange(0.0, 2.0 * np.ceil(np.nanmax(delta_v) / 2.0) + 1.0, 2.0)
    bins = np.digitize(delta_v, edges) - 1
    fig, (a, b, c) = plt.subplots(3, 1, figsize=(9, 9), sharex=True, layout="constrained",
                                  gridspec_kw={"height_ratios": [3, 2, 1]})
    centres = 0.5 * (edges[:-1] + edges[1:])
    record = {"impacts": int(have.sum()), "bins_mps": edges.tolist(), "kinds": {}}
    for i, (kind, line) in enumerate(lines.items()):
        share, median = [], []
        for k in range(len(centres)):
            mine = (bins == k) & have
            values = line[mine]
            share.append(100.0 * float(np.mean(values <= LANE_M)) if mine.any() else np.nan)
            median.append(float(np.median(values)) if mine.any() else np.nan)
        style = dict(color="black", ls="--", lw=2.0) if kind == "oracle" else \
            dict(color=f"C{i}", lw=1.6)
        a.plot(centres, share, marker="o", ms=4, label=kind, **style)
        b.plot(centres, median, marker="o", ms=4, **style)
        values = line[have]
        record["kinds"][kind] = {
            "within_3_2_m_fraction": float(np.mean(values <= LANE_M)),
            "median_peak_m": float(np.median(values)),
            "within_3_2_m_by_bin_percent": [None if np.isnan(v) else round(v, 1) for v in share]}
    n = np.array([int(((bins == k) & have).sum()) for k in range(len(centres))])
    c.bar(centres, n, width=1.8, color="0.6")
    a.set(ylabel=f"peak lateral deviation ≤ {LANE_M:g} m [%]", ylim=(-2, 102),
          title=f"{int(have.sum())} side impacts (side_impacts.toml), each under every kind "
                "and the oracle")
    a.legend(fontsize=8)
    b.set(ylabel="median peak lateral deviation [m]", yscale="log")
    c.set(xlabel="delta-V [m/s] (bins of 2 m/s = 7.2 km/h)", ylabel="impacts a bin")
    for ax in (a, b):
        ax.grid(color="0.9")
    top = a.secondary_xaxis("top", functions=(lambda v: v * 3.6, lambda v: v / 3.6))
    top.set_xlabel("delta-V [km/h]")
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return record


# The study's tables go into docs/impacts.md between these lines.
STUDY_BEGIN = "<!-- study: made by python scripts/docs_figures.py --only study -->"
STUDY_END = "<!-- /study -->"
STUDY_FOLDER = REPO / "out" / "docs" / "multi_event"  # kept: the command resumes it


def study(tmp: Path, numbers: dict) -> None:
    """scenarios/experiments/multi_event.toml whole (1040 SUMO runs, 2 workers; resumed where
    an earlier call left it), its report's tables into docs/impacts.md."""
    source = REPO / "scenarios" / "experiments" / "multi_event.toml"
    text = source.read_text(encoding="utf-8").replace(
        'base = "../sumo_multi_event.toml"',
        f'base = "{(REPO / "scenarios" / "sumo_multi_event.toml").as_posix()}"')
    STUDY_FOLDER.parent.mkdir(parents=True, exist_ok=True)
    experiment = STUDY_FOLDER.parent / "multi_event.toml"
    experiment.write_text(text, encoding="utf-8")
    again = ["--resume"] if (STUDY_FOLDER / "experiment.json").exists() else []
    postcrash("batch", experiment, "-o", STUDY_FOLDER, "--workers", "2", *again)
    report = (STUDY_FOLDER / "report.md").read_text(encoding="utf-8")
    tables = report.split("\n", 1)[1].replace("\n## ", "\n### ").strip()
    page = REPO / "docs" / "impacts.md"
    text = page.read_text(encoding="utf-8")
    before, rest = text.split(STUDY_BEGIN)
    _, after = rest.split(STUDY_END)
    page.write_text(f"{before}{STUDY_BEGIN}\n\n{tables}\n\n{STUDY_END}{after}",
                    encoding="utf-8")
    summary = json.loads((STUDY_FOLDER / "summary.json").read_text())
    numbers["multi_event"] = {
        ", ".join(f"{v}" for v in g["point"].values()):
        {"runs": g["runs"], "followed_by_secondary_impact_fraction":
         g.get("followed_by_secondary_impact_fraction"),
         "expected_mais3_occupants_per_impact": g.get("expected_mais3_occupants_per_impact"),
         "impacts_on_wrecks": g.get("impacts_on_wrecks"),
         "impacts_on_wrecks_in_sight_2s": g.get("impacts_on_wrecks_in_sight_2s")}
        for g in summary["groups"]}


def groups(path: Path) -> dict:
    """Each grid point's runs and recovered fraction, from a batch's summary.json."""
    summary = json.loads(path.read_text())
    return {", ".join(f"{v}" for v in g["point"].values()):
            {"runs": g["runs"], "recovered_fraction": g["recovered_fraction"],
             "time_to_recovery_p50_s": g["time_to_recovery_s"]["p50"]}
            for g in summary["groups"]}


STEPS = {"paper": paper, "kinds": kinds, "sumo": sumo, "controllers": controllers,
         "side_impacts": side_impacts, "study": study}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", choices=list(STEPS), default=list(STEPS))
    args = parser.parse_args()
    FIGURES.mkdir(parents=True, exist_ok=True)
    record = FIGURES / "figures.json"
    numbers = json.loads(record.read_text()) if record.exists() else {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.only:
            STEPS[name](Path(tmp), numbers)
            record.write_text(json.dumps(numbers, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main()
