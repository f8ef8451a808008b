"""The ``postcrash`` command line: run, check, video, batch, tune, optimal, paper."""

from __future__ import annotations

import argparse
import os
import sys
import traceback
from collections.abc import Sequence
from pathlib import Path

from postcrash.errors import InputError

EXIT_OK, EXIT_FAILURE, EXIT_BAD_INPUT = 0, 1, 2


_EXAMPLES = """\
examples, one a command (from the repository's root):
  postcrash run scenarios/sumo_case1.toml -o out/sumo_case1 --compare feedback
  postcrash check scenarios/sumo_pileup.toml --set collision.time=150
  postcrash video scenarios/highway_case1.toml -o out/highway_case1.mp4
  postcrash batch scenarios/experiments/controllers.toml -o out/controllers --workers 2
  postcrash tune scenarios/paper_case2_generalized.toml -o out/tuned
  postcrash optimal scenarios/side_impact.toml -o out/oracle
  postcrash paper -o out/paper

A folder postcrash writes must be new, empty or its own earlier output: it never deletes a
file it did not write (--overwrite replaces another postcrash command's output).
"""


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="postcrash", description="Post-collision recovery of an ego vehicle: the paper's "
        "generalized single-track model and heuristic recovery law.", epilog=_EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    sets = {"action": "append", "default": [], "metavar": "SECTION.KEY=VALUE",
            "help": "override a scenario key; the value is read as TOML (repeatable)"}
    overwrite = ("replace a previous output of another postcrash command in the folder "
                 "(a folder holding files postcrash did not write is never touched)")

    run = sub.add_parser("run", help="run one scenario and write its run folder")
    run.add_argument("scenario", type=Path)
    run.add_argument("-o", "--output", type=Path, required=True, help="run folder to write")
    run.add_argument("--set", dest="sets", **sets)
    run.add_argument("--overwrite", action="store_true", help=overwrite)
    run.add_argument("--compare", metavar="KIND[,KIND]",
                     help="also run the same scenario (the same traffic and impact) under these "
                     "control kinds: DIR/<kind>/ a run each, DIR/run.png all of them")

    check = sub.add_parser("check", help="validate a scenario without running it")
    check.add_argument("scenario", type=Path)
    check.add_argument("--set", dest="sets", **sets)

    video = sub.add_parser(
        "video", help="record a SUMO or highway-env scenario as an MP4, headless",
        description="Record a scenario as an MP4, headless. highway-env: the whole episode, a "
        "frame every simulation step. SUMO: a top-down view following the struck vehicle from "
        "5 s before its impact to 2 s after its recovery, a frame every SUMO step.")
    video.add_argument("scenario", type=Path)
    video.add_argument("-o", "--output", type=Path, required=True, help="the .mp4 to write")
    video.add_argument("--set", dest="sets", **sets)
    video.add_argument("--overwrite", action="store_true",
                       help="replace an MP4 postcrash wrote (never a file it did not write)")

    batch = sub.add_parser("batch", help="run an experiment: many runs, locally or on Dask")
    batch.add_argument("experiment", type=Path)
    batch.add_argument("-o", "--output", type=Path, required=True, help="folder to write")
    batch.add_argument("--workers", type=int, default=1,
                       help="processes (host backends), threads (model backend), or the "
                       "LocalCluster's workers with --dask local")
    batch.add_argument("--dask", metavar="ADDRESS|local",
                       help="run on the Dask scheduler at tcp://HOST:PORT, or a LocalCluster")
    batch.add_argument("--resume", action="store_true",
                       help="finish an interrupted experiment in its folder")
    batch.add_argument("--overwrite", action="store_true",
                       help="start again in a folder that holds a previous batch's runs "
                       "(deletes only what postcrash wrote there)")

    tune = sub.add_parser(
        "tune", help="tune the paper's law for a scenario's impact (control.kind = tuned)",
        description="Optimise the paper's heuristic law (Table 2's form) for the scenario's "
        "impact on its model (control.design_model if given), starting from its [control] "
        "law, as control.kind = \"tuned\" "
        "does at the impact. The impact is collision.vx0, vy0, wz0 on the path Y = 0 for any "
        "backend: a SUMO or highway-env scenario is tuned as the model backend would run it. "
        "Writes DIR/control.toml (a [control] table to paste into the scenario), "
        "DIR/tune.json and DIR/convergence.png.")
    tune.add_argument("scenario", type=Path)
    tune.add_argument("-o", "--output", type=Path, required=True, help="folder to write")
    tune.add_argument("--set", dest="sets", **sets)
    tune.add_argument("--overwrite", action="store_true", help=overwrite)

    optimal = sub.add_parser(
        "optimal", help="the optimal-control oracle for a scenario's impact (model backend)",
        description="Solve the recovery as an optimal-control problem on the scenario's own "
        "model, tyres, limits and actuators (CasADi, IPOPT): first the least peak lateral "
        "deviation, then the earliest recovery with it, from the scenario's controller's run. "
        "Writes DIR/trajectory.parquet (a run's columns), DIR/optimal.json and "
        "DIR/optimal.png (the optimum beside the scenario's controller).")
    optimal.add_argument("scenario", type=Path)
    optimal.add_argument("-o", "--output", type=Path, required=True, help="folder to write")
    optimal.add_argument("--set", dest="sets", **sets)
    optimal.add_argument("--overwrite", action="store_true", help=overwrite)

    paper = sub.add_parser("paper", help="reproduce the paper's Cases 1 and 2 (Figs. 2-6)")
    paper.add_argument("-o", "--output", type=Path, required=True, help="folder to write")
    paper.add_argument("--overwrite", action="store_true", help=overwrite)
    return parser


def entry() -> None:
    """The ``postcrash`` command: ``main``, then out of the process at once. Everything a
    command writes is closed by then (its workers, a Dask cluster and warm processes ended);
    the interpreter's own teardown (numba's kernels, matplotlib, libsumo) writes nothing and
    took half a second of every run."""
    status = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)


def main(argv: Sequence[str] | None = None) -> int:
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # argparse exits 2 on bad usage already, 0 for --help
        return int(e.code or 0)
    try:
        status = _dispatch(args)
        _Compiling.report()
        return status
    except InputError as e:
        print(f"postcrash: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"postcrash: interrupted; {_after_interrupt(args)}", file=sys.stderr)
        return 130
    except Exception:
        traceback.print_exc()
        print("postcrash: internal failure (the traceback above); nothing was written",
              file=sys.stderr)
        return EXIT_FAILURE


def _after_interrupt(args: argparse.Namespace) -> str:
    """What an interrupted command left, and the command that continues it."""
    if args.command == "batch":
        workers = f" --workers {args.workers}" if args.workers != 1 else ""
        dask = f" --dask {args.dask}" if args.dask else ""
        return (f"the finished runs are kept in {args.output}: `postcrash batch "
                f"{args.experiment} -o {args.output}{workers}{dask} --resume` continues")
    if getattr(args, "output", None) is not None:
        return f"nothing was written ({args.output} is as it was)"
    return "nothing was written"


def _impacts(m: dict, collisions: list[dict] | None) -> str:
    """The run's impacts in words: the injected one, then each later one."""
    rows = collisions or []
    primary = [r for r in rows if r["impact"] == "primary"]
    later = [r for r in rows if r["impact"] != "primary"]
    first = "the striker's impact" if primary else "the injected impact"
    if primary:
        first += f" (delta-V {primary[0]['a_delta_v_mps']:.1f} m/s)"
    if not later:
        return f"{first}, no later impact"
    ego = m.get("vehicle", "ego")

    def one(r: dict) -> str:
        a, b = r["vehicle_a"], r["vehicle_b"]
        who = f"with {b if a == ego else a}" if ego in (a, b) else f"between {a} and {b}"
        return f"{who} at {r['time_s']:.2f} s"

    shown = ", ".join(one(r) for r in later[:3]) + (", ..." if len(later) > 3 else "")
    text = (f"{first}, then {len(later)} secondary impact{'s' if len(later) != 1 else ''} "
            f"({shown})")
    if "vehicles_involved" in m:
        text += (f"; {m['vehicles_involved']} vehicles involved, expected MAIS 3+ occupants "
                 f"{m['expected_mais3_occupants']:.2f}")
    return text


def _summary(name: str, m: dict, collisions: list[dict] | None = None) -> str:
    """A run's outcome in one line: recovered or not, the peak, its impacts and its status."""
    if "recovered" not in m:
        return f"{name}: status {m['status']}"
    ttr = m["time_to_recovery_s"]
    recovered = {True: "recovered", False: "not recovered", None: "recovery unknown"}
    text = (f"{name}: {recovered[m['recovered']]}"
            + (f" after {ttr:.2f} s" if ttr is not None else "")
            + f", peak lateral deviation {m['peak_lateral_deviation_m']:.3f} m")
    if "impacts" in m or collisions is not None:
        text += "; " + _impacts(m, collisions)
    elif "secondary_collisions" in m:
        text += f"; secondary collisions {m['secondary_collisions']}"
    return text + f"; status {m['status']}"


_COMPILING = ("postcrash: compiling the kernels of this run's model, tyres and controller, "
              "once; later runs load them from the cache")


class _Compiling:
    """Say so when numba compiles, rather than sit silent, and say how long it took when the
    command is done: the first run of a model, tyres and control kind compiles their kernels;
    every later run loads them from numba's cache, and numba's compile event (raised only when
    the cache has no code for the function) stays silent."""

    said = False
    depth = 0
    started = 0.0
    seconds = 0.0

    @classmethod
    def listen(cls) -> None:
        import time

        from numba.core import event

        class Listener(event.Listener):
            def on_start(self, ev):
                if not cls.said:
                    cls.said = True
                    print(_COMPILING, file=sys.stderr, flush=True)
                if cls.depth == 0:
                    cls.started = time.perf_counter()
                cls.depth += 1

            def on_end(self, ev):
                cls.depth -= 1
                if cls.depth == 0:
                    cls.seconds += time.perf_counter() - cls.started

        event.register("numba:compile", Listener())

    @classmethod
    def report(cls) -> None:
        if cls.said:
            print(f"postcrash: the kernels compiled in {cls.seconds:.1f} s, once: later runs "
                  "load them from the cache", file=sys.stderr, flush=True)


_say_if_compiling = _Compiling.listen


def _seconds(step: float) -> str:
    """A step in s, as a fraction where it is one (1/1200 s, not 0.000833333 s)."""
    import math

    per_second = round(1.0 / step)
    if f"{step:g}" != repr(step) and math.isclose(per_second * step, 1.0, rel_tol=1e-12):
        return f"1/{per_second} s"
    return f"{step:g} s"


_PROGRESS_EVERY_S = 5.0
_last_progress = [float("-inf")]


def _progress(t: float, duration: float, left_s: float) -> None:
    """A long run's progress line, every few seconds."""
    import time

    now = time.monotonic()
    if now - _last_progress[0] >= _PROGRESS_EVERY_S:
        _last_progress[0] = now
        print(f"postcrash: {t:.4g} of {duration:g} s simulated, about {left_s:.0f} s left",
              file=sys.stderr, flush=True)


def _dispatch(args: argparse.Namespace) -> int:
    # Imported here so that `postcrash --help` and bad usage answer without compiling kernels.
    from postcrash.scenario import load_scenario

    if args.command == "check":
        scenario = load_scenario(args.scenario, args.sets)
        if scenario.backend == "sumo":  # the window's fit in SUMO's end, as run checks it
            from postcrash.sumo.window import check_windows, end_named

            check_windows(scenario, scenario.sumo.end_s, scenario.sumo.step,
                          end_named(scenario), str(args.scenario))
        print(f"{args.scenario}: ok: {scenario.name!r}, backend {scenario.backend}, "
              f"{scenario.duration:g} s at {_seconds(scenario.substep)} sub-steps")
        return EXIT_OK
    if args.command == "run":
        from postcrash.outputs import claim
        from postcrash.runner import run_to

        scenario = load_scenario(args.scenario, args.sets)
        claim(args.output, "run", args.overwrite)
        if args.compare:
            from postcrash.compare import compare_to, kinds_of

            kinds = kinds_of(scenario, args.compare)
            scenarios = {k: load_scenario(args.scenario, [*args.sets, f"control.kind={k}"])
                         for k in kinds}
            _say_if_compiling()
            results = compare_to(scenarios, args.output, str(args.scenario), _progress,
                                 args.overwrite)
            width = max(map(len, results))
            for kind, result in results.items():
                print(_summary(f"{scenario.name} {kind:{width}s}", result.metrics,
                               result.collisions))
            print(f"-> {args.output} (run.png: both; " + ", ".join(f"{k}/" for k in results)
                  + ": each run's folder)")
            return EXIT_OK
        _say_if_compiling()
        result = run_to(scenario, args.output, str(args.scenario), _progress, args.overwrite)
        print(_summary(scenario.name, result.metrics, result.collisions)
              + f" -> {args.output}")
        return EXIT_OK
    if args.command == "video":
        from postcrash.outputs import claim_video, output_video

        scenario = load_scenario(args.scenario, args.sets)
        if scenario.backend not in ("sumo", "highway"):
            raise InputError(f"{args.scenario}: backend = {scenario.backend!r}: expected "
                             "'sumo' or 'highway' (the model backend has no traffic to show)")
        claim_video(args.output, args.overwrite)
        _say_if_compiling()
        with output_video(args.output, args.overwrite) as partial:
            if scenario.backend == "sumo":
                from postcrash.sumo.video import record_sumo_video

                frames, seconds, metrics, collisions = record_sumo_video(
                    scenario, partial, str(args.scenario))
            else:
                from postcrash.highway.run import record_video

                frames, seconds, metrics, collisions = record_video(
                    scenario, partial, source=str(args.scenario))
        print(_summary(scenario.name, metrics, collisions)
              + f"; {frames} frames, {seconds:.1f} s -> {args.output}")
        return EXIT_OK
    if args.command == "batch":
        _say_if_compiling()
        from postcrash.batch import run_batch
        from postcrash.batch.tables import group_lines, interval

        s = run_batch(args.experiment, args.output, args.workers, args.dask, args.resume,
                      args.overwrite)
        fraction = s["recovered_fraction"]
        ci = s["intervals"]["recovered_fraction"]["ci95"]
        print(f"{s['runs']} runs ({s['errors']} errors), recovered "
              + (f"{fraction:.1%}" if fraction is not None else "-")
              + (f" (95 % CI {interval(ci, 100.0, 1)} %)" if ci else "")
              + f", worst {s['worst_run_id']} -> {args.output}")
        for line in group_lines(s):
            print(f"  {line}")
        return EXIT_OK
    if args.command == "tune":
        _say_if_compiling()
        from postcrash.control.tune import control_toml
        from postcrash.outputs import claim, output_dir, write_json
        from postcrash.plots import plot_convergence
        from postcrash.runner import model_takeover

        scenario = load_scenario(args.scenario, [*args.sets, "control.kind=tuned"])
        claim(args.output, "tune", args.overwrite)
        # The model backend's run of the impact: "tuned" tunes at its start, then it runs the
        # law it found at the scenario's sub-step.
        run = model_takeover(scenario)
        run.advance(scenario.duration)
        tuning, metrics = run.tuning, run.metrics()
        tuned_on = scenario.control.design_model or scenario.model.name
        with output_dir(args.output, "tune", args.overwrite) as folder:
            (folder / "control.toml").write_text(control_toml(tuning, scenario.name),
                                                 encoding="utf-8")
            write_json(folder / "tune.json", {
                "scenario": scenario.name, "model": tuned_on,
                "impact": {"vx0": run.start.vx, "vy0": run.start.vy, "wz0": run.start.wz},
                **tuning.record(), "run": {"model": scenario.model.name, **metrics}})
            plot_convergence(tuning.history, tuning.cost_start, scenario.duration,
                             f"{scenario.name}: tuning on {tuned_on}",
                             folder / "convergence.png")
        print(f"{scenario.name}: cost {tuning.cost_start:.3f} s -> {tuning.cost:.3f} s in "
              f"{tuning.evaluations} runs, {tuning.generations} generations, "
              f"{tuning.wall_s:.2f} s; " + _summary("run at the scenario's sub-step", metrics)
              + f" -> {args.output}")
        return EXIT_OK
    if args.command == "optimal":
        scenario = load_scenario(args.scenario, args.sets)
        if scenario.backend != "model":
            raise InputError(f"{args.scenario}: backend = {scenario.backend!r}: expected "
                             "'model' (the oracle solves the model backend's recovery; "
                             "--set backend=model takes the scenario's collision.vx0, vy0, wz0 "
                             "or striker on the path Y = 0)")
        from postcrash.outputs import claim

        claim(args.output, "optimal", args.overwrite)
        _say_if_compiling()
        from postcrash.optimal import solve, write_optimal

        result = solve(scenario)
        write_optimal(result, args.output, args.overwrite)
        r, warm = result.record, result.record["warm_start"]
        ttr = r["time_to_recovery_s"]
        print(f"{scenario.name}: oracle {r['status']} in {r['solve_s']:.1f} s, peak lateral "
              f"deviation {r['peak_lateral_deviation_m']:.3f} m ({warm['control']}: "
              f"{warm['peak_lateral_deviation_m']:.3f} m), recoverable "
              f"{ {True: 'yes', False: 'no', None: 'unknown'}[r['recoverable']]}"
              + (f" after {ttr:.2f} s" if ttr is not None else "") + f" -> {args.output}")
        return EXIT_OK
    if args.command == "paper":
        from postcrash.outputs import claim

        claim(args.output, "paper", args.overwrite)
        _say_if_compiling()
        from postcrash.paper import reproduce

        for result in reproduce(args.output, args.overwrite):
            m = result.metrics
            print(f"{result.scenario.name:42s} recovered {'yes' if m['recovered'] else 'no ':3s} "
                  f"peak |e_y| {m['peak_lateral_deviation_m']:7.3f} m  "
                  f"final e_y {m['final_lateral_error_m']:8.3f} m")
        print(f"figures, metrics.md and runs/ -> {args.output}")
        return EXIT_OK
    raise AssertionError(args.command)


if __name__ == "__main__":
    sys.exit(main())
