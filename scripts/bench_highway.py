"""Benchmark of the highway-env environment: how much faster than real time an episode runs
without rendering, and what rendering and encoding a video cost per simulated second.

Runs scenarios/highway_case1.toml (20 vehicles, 10 Hz frames, 1 ms RK4 sub-steps, the paper's
Case 1 impact at 5 s, 20 s of recovery) in one process, interleaved in rounds so that a busy
spell on a shared machine hits each alike; each figure is the best of ``--repeats``. The kernel
is loaded before timing (once a process).

Run:  python scripts/bench_highway.py [--scenario scenarios/highway_case1.toml] [--repeats 3]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from postcrash.highway.run import highway_section, make_env, record_video, run_episode
from postcrash.scenario import load_scenario

REPO = Path(__file__).resolve().parent.parent
TARGET_REAL_TIME = 10.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=REPO / "scenarios" / "highway_case1.toml")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    seed = highway_section(scenario).seed
    episode_s = scenario.collision.time + scenario.duration
    env = make_env(scenario)
    run_episode(env, seed)  # warm-up: imports, the kernel
    plain, video, frames = [], [], 0
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeats):
            start = time.perf_counter()
            run_episode(env, seed)
            plain.append(time.perf_counter() - start)
            start = time.perf_counter()
            frames, *_ = record_video(scenario, Path(tmp) / "episode.mp4")
            video.append(time.perf_counter() - start)
    best_plain, best_video = min(plain), min(video)
    ratio = episode_s / best_plain
    render_per_s = (best_video - best_plain) / episode_s
    hw = highway_section(scenario)
    print(f"postcrash highway-env benchmark: {args.scenario.name}, {episode_s:g} s episodes, "
          f"{hw.vehicles_count} vehicles, {hw.simulation_frequency} Hz frames, "
          f"{hw.policy_frequency} Hz policy, sub-step {scenario.substep * 1e3:g} ms; best of "
          f"{args.repeats}\n")
    print(f"no rendering       {best_plain:7.2f} s wall  {ratio:6.1f} simulated s per wall s  "
          f"target >= {TARGET_REAL_TIME:g}: {'PASS' if ratio >= TARGET_REAL_TIME else 'FAIL'}")
    print(f"video (MP4)        {best_video:7.2f} s wall  {frames} frames at "
          f"{hw.simulation_frequency} fps")
    print(f"render + encode    {render_per_s:7.3f} s wall per simulated s "
          f"({1e3 * (best_video - best_plain) / max(frames, 1):.1f} ms a frame)")


if __name__ == "__main__":
    main()
