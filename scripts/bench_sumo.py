"""Benchmark of the SUMO host: the cost of the takeover, and libsumo against TraCI.

Runs one SUMO scenario (default scenarios/sumo_case1.toml: 3.5 km motorway, 5100 veh/h, the
paper's Case 1 impact at 140 s, 1 ms RK4 sub-steps) four ways, interleaved in rounds so that a
busy spell on a shared machine hits each alike, and prints, side by side:

- the wall time of the simulation with the takeover and without it (the same scenario with
  ``collision.enabled = false``), and their ratio (target: at most 1.15), with every contact
  resolved as an impact (DESIGN §3.9, the default) and with contacts off
  (``contacts.enabled = false``: the vehicles pass through each other);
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


VARIANTS = {"baseline": ["collision.enabled=false"],
            "no contacts": ["contacts.enabled=false"], "takeover": []}


def timed_run(scenario_path: Path, variant: str, interface: str) -> tuple[float, Path]:
    sets = [*VARIANTS[variant], f"sumo.interface={interface}"]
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
    parser.add_argument("--libsumo-only", action="store_true", help="skip TraCI")
    args = parser.parse_args()
    interfaces = ("libsumo",) if args.libsumo_only else ("libsumo", "traci")
    scenario = load_scenario(args.scenario)
    best: dict[tuple[str, str], float] = {}
    folder = None
    for _ in range(args.repeats):
        for interface in interfaces:
            for variant in VARIANTS:
                wall, folder_run = timed_run(args.scenario, variant, interface)
                key = (interface, variant)
                best[key] = min(best.get(key, wall), wall)
                folder = folder_run if variant == "takeover" and interface == "libsumo" \
                    else folder
    at_once, in_all = vehicle_counts(folder)
    sim_s = scenario.sumo.end_s
    print(f"postcrash SUMO benchmark: {args.scenario.name}, {sim_s:g} s simulated at "
          f"{scenario.sumo.step:g} s steps, impact at {scenario.collisions()[0].time:g} s "
          f"for {scenario.duration:g} s, RK4 sub-step {scenario.substep * 1e3:g} ms")
    print(f"  vehicles: {at_once} at once at most, {in_all} in all; best of {args.repeats} "
          "interleaved rounds\n")
    print(f"{'interface':10s} {'baseline [s]':>13s} {'no contacts':>12s} {'ratio':>7s} "
          f"{'takeover [s]':>13s} {'ratio':>7s}  target")
    for interface in interfaces:
        base, ghost, take = (best[interface, v] for v in VARIANTS)
        ratio = take / base
        verdict = "PASS" if ratio <= TARGET_OVERHEAD else "FAIL"
        print(f"{interface:10s} {base:13.2f} {ghost:12.2f} {ghost / base:7.3f} {take:13.2f} "
              f"{ratio:7.3f}  <= {TARGET_OVERHEAD} {verdict}")
    lib_cost = best["libsumo", "takeover"] - best["libsumo", "baseline"]
    print(f"\nthe takeover's own cost (takeover - baseline), libsumo: {lib_cost:.2f} s")
    if "traci" in interfaces:
        traci_cost = best["traci", "takeover"] - best["traci", "baseline"]
        print(f"libsumo speed-up over TraCI: baseline "
              f"{best['traci', 'baseline'] / best['libsumo', 'baseline']:.2f}x, takeover "
              f"{best['traci', 'takeover'] / best['libsumo', 'takeover']:.2f}x; the takeover's "
              f"own cost through TraCI: {traci_cost:.2f} s")
    print(f"simulated seconds per wall second (libsumo, takeover): "
          f"{sim_s / best['libsumo', 'takeover']:.1f}")


if __name__ == "__main__":
    main()
