"""Benchmark of the SUMO host: the cost of the takeover, and libsumo against TraCI.

Runs one SUMO scenario (default scenarios/sumo_case1.toml: 3.5 km motorway, 5100 veh/h, the
paper's Case 1 impact at 140 s, 1 ms RK4 sub-steps) four ways, interleaved in rounds so that a
busy spell on a shared machine hits each alike, and prints, side by side:

- the wall time of the simulation with the takeover and without it (the same scenario with
  ``collision.enabled = false``), and their ratio (target: at most 1.15);
- the same through TraCI (a SUMO process and a socket) instead of libsumo, and libsumo's
  speed-up over it.

Each figure is the best of ``--repeats`` rounds and covers the whole simulation, SUMO's own FCD,
collision and SSM outputs included; the run folder's metrics and plot are not timed.

Run:  python scripts/bench_sumo.py [--scenario scenarios/sumo_case1.toml] [--repeats 3]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import pyarrow.compute as pc
import pyarrow.parquet as pq

from postcrash.scenario import load_scenario
from postcrash.sumo.run import run_sumo

REPO = Path(__file__).resolve().parent.parent
TARGET_OVERHEAD = 1.15


def timed_run(scenario_path: Path, impact: bool, interface: str) -> tuple[float, Path]:
    sets = [f"collision.enabled={str(impact).lower()}", f"sumo.interface={interface}"]
    scenario = load_scenario(scenario_path, sets)
    folder = Path(tempfile.mkdtemp(prefix="bench_sumo_"))
    start = time.perf_counter()
    run_sumo(scenario, folder, str(scenario_path))
    return time.perf_counter() - start, folder


def vehicle_counts(folder: Path) -> tuple[int, int]:
    """(most vehicles at once, vehicles in all) from SUMO's FCD output."""
    fcd = pq.read_table(folder / "fcd.parquet", columns=["timestep_time", "vehicle_id"])
    fcd = fcd.filter(pc.is_valid(fcd["vehicle_id"]))
    per_step = fcd.group_by("timestep_time").aggregate([("vehicle_id", "count")])
    return int(pc.max(per_step["vehicle_id_count"]).as_py()), len(pc.unique(fcd["vehicle_id"]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=REPO / "scenarios" / "sumo_case1.toml")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    best: dict[tuple[str, bool], float] = {}
    folder = None
    for _ in range(args.repeats):
        for interface in ("libsumo", "traci"):
            for impact in (False, True):
                wall, folder_run = timed_run(args.scenario, impact, interface)
                key = (interface, impact)
                best[key] = min(best.get(key, wall), wall)
                folder = folder_run if impact and interface == "libsumo" else folder
    at_once, in_all = vehicle_counts(folder)
    sim_s = scenario.sumo.end_s
    print(f"postcrash SUMO benchmark: {args.scenario.name}, {sim_s:g} s simulated at "
          f"{scenario.sumo.step:g} s steps, impact at {scenario.collisions()[0].time:g} s "
          f"for {scenario.duration:g} s, RK4 sub-step {scenario.substep * 1e3:g} ms")
    print(f"  vehicles: {at_once} at once at most, {in_all} in all; best of {args.repeats} "
          "interleaved rounds\n")
    print(f"{'interface':10s} {'baseline [s]':>13s} {'takeover [s]':>13s} {'ratio':>7s}  target")
    for interface in ("libsumo", "traci"):
        base, take = best[interface, False], best[interface, True]
        ratio = take / base
        verdict = "PASS" if ratio <= TARGET_OVERHEAD else "FAIL"
        print(f"{interface:10s} {base:13.2f} {take:13.2f} {ratio:7.3f}  "
              f"<= {TARGET_OVERHEAD} {verdict}")
    lib_cost = best["libsumo", True] - best["libsumo", False]
    traci_cost = best["traci", True] - best["traci", False]
    print(f"\nlibsumo speed-up over TraCI: baseline "
          f"{best['traci', False] / best['libsumo', False]:.2f}x, takeover "
          f"{best['traci', True] / best['libsumo', True]:.2f}x; the takeover's own cost "
          f"(takeover - baseline): libsumo {lib_cost:.2f} s, TraCI {traci_cost:.2f} s")
    print(f"simulated seconds per wall second (libsumo, takeover): "
          f"{sim_s / best['libsumo', True]:.1f}")


if __name__ == "__main__":
    main()
