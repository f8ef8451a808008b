"""postcrash run and postcrash video on the highway-env scenarios, as a user runs them."""

import importlib.util
import json
import os
import subprocess
import sys

import imageio.v2 as imageio
import numpy as np
import pyarrow.parquet as pq
import pytest

from postcrash.outputs import is_postcrash_video
from postcrash.scenario import load_scenario

from ..conftest import SCENARIOS, run_cli

TAKEOVER_COLOR = np.array([230, 120, 0])

LANE_HALF_WIDTH_M = 2.0  # highway-env's lanes are 4 m wide


@pytest.mark.parametrize("case", ["highway_case1", "highway_case2"])
def test_run_pushes_the_ego_off_and_it_recovers(tmp_path, case):
    """Without a car in its way (contacts off: highway_case1's ego otherwise runs into one;
    tests/highway/test_contacts.py) the paper's law recovers the ego in highway-env."""
    r = run_cli("run", SCENARIOS / f"{case}.toml", "-o", tmp_path / "run", "--set",
                "contacts.enabled=false")
    assert r.returncode == 0, r.stderr
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    e_y = np.asarray(pq.read_table(tmp_path / "run" / "trajectory.parquet")
                     .column("lateral_error").to_numpy())
    assert np.abs(e_y).max() >= 1.5 and abs(e_y[-1]) <= 0.5
    assert metrics["recovered"] is True
    assert metrics["vx0_mps"] == pytest.approx(30.0, abs=0.05)
    assert metrics["back_in_original_lane"] is True


def test_video_shows_the_whole_episode(tmp_path):
    scenario = SCENARIOS / "highway_case1.toml"
    out = tmp_path / "out.mp4"
    # As on a server or in CI, without a session's XDG_RUNTIME_DIR: SDL would complain.
    env = {k: v for k, v in os.environ.items() if k != "XDG_RUNTIME_DIR"}
    # Contacts off: the episode runs to its end (with them the ego hits a car and leaves
    # the road).
    r = subprocess.run([sys.executable, "-m", "postcrash", "video", str(scenario), "-o",
                        str(out), "--set", "contacts.enabled=false"], capture_output=True,
                       text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""
    s = load_scenario(scenario)
    episode_s = s.collision.time + s.duration
    fps = s.highway.simulation_frequency
    reader = imageio.get_reader(out)
    assert reader.get_meta_data()["fps"] == fps
    # None blank: every frame shows the road and vehicles, not one flat colour.
    spread = [float(frame.std()) for frame in reader]
    reader.close()
    assert len(spread) >= episode_s * fps
    assert min(spread) > 5.0  # a blank frame is one flat colour, std 0
    # The ego leaves its lane and comes back in the episode the video shows.
    run = tmp_path / "run"
    assert run_cli("run", scenario, "-o", run, "--set", "contacts.enabled=false").returncode == 0
    e_y = pq.read_table(run / "trajectory.parquet").column("lateral_error").to_numpy()
    assert e_y.max() > LANE_HALF_WIDTH_M and abs(e_y[-1]) < 0.5
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out.mp4")]


def test_roundabout_scenario_recovers_and_its_video_shows_the_takeover(tmp_path):
    scenario = SCENARIOS / "highway_roundabout.toml"
    r = run_cli("run", scenario, "-o", tmp_path / "run")
    assert r.returncode == 0, r.stderr
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["recovered"] is True and metrics["status"] == "ok"
    assert metrics["lane_at_impact"][:2] == ["se", "ex"]  # on the ring
    assert metrics["vx0_mps"] == pytest.approx(8.0, abs=0.5)
    out = tmp_path / "rb.mp4"
    r = run_cli("video", scenario, "-o", out)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert is_postcrash_video(out)  # so a later `postcrash video -o` may replace it
    s = load_scenario(scenario)
    reader = imageio.get_reader(out)
    assert reader.get_meta_data()["fps"] == 15  # roundabout-v0's frames, real time
    def orange(frame):  # pixels of the taken-over ego (video compression blurs the colour)
        return int((np.abs(frame.astype(np.int16) - TAKEOVER_COLOR).max(axis=2) < 40).sum())

    counts = [orange(frame) for frame in reader]
    reader.close()
    impact = round(s.collision.time * 15)
    assert len(counts) >= impact + s.duration * 15
    assert counts[impact - 5] == 0
    assert min(counts[impact + 2:]) > 20


def test_video_needs_a_host_scenario(tmp_path):
    r = run_cli("video", SCENARIOS / "paper_case1_generalized.toml", "-o", tmp_path / "x.mp4")
    assert r.returncode == 2 and "expected 'sumo' or 'highway'" in r.stderr
    r = run_cli("video", SCENARIOS / "highway_case1.toml", "-o", tmp_path / "x.avi")
    assert r.returncode == 2 and ".mp4" in r.stderr
    assert list(tmp_path.iterdir()) == []


def test_bad_highway_input_exits_2(tmp_path):
    for sets, needle in [(["highway.simulation_frequency=7"], "highway.simulation_frequency"),
                         (["highway.policy_frequency=3"], "highway.policy_frequency"),
                         (["collision.time=5.05"], "collision.time"),
                         (["highway.lanes"], "section.key=value")]:
        args = [a for s in sets for a in ("--set", s)]
        r = run_cli("run", SCENARIOS / "highway_case1.toml", "-o", tmp_path / "o", *args)
        assert r.returncode == 2 and needle in r.stderr, (sets, r.stderr)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", ["run", "check"])
def test_an_unknown_environment_exits_2_naming_the_closest(tmp_path, command):
    out = ["-o", tmp_path / "x"] if command == "run" else []
    for name, names in [("nope-v0", ["'highway-fast-v0'", "'roundabout-v0'"]),
                        ("roundabot-v0", ["the closest: 'roundabout-v0'"])]:
        r = run_cli(command, SCENARIOS / "highway_case1.toml", *out, "--set",
                    f"highway.env={name}")
        assert r.returncode == 2, r.stderr
        assert f"highway.env = '{name}': expected an environment registered" in r.stderr
        assert all(n in r.stderr for n in names), r.stderr
        assert "Traceback" not in r.stderr and "internal failure" not in r.stderr
    assert list(tmp_path.iterdir()) == []


def test_random_road_runs_with_noise_and_exits_2_naming_it_without(tmp_path):
    r = run_cli("run", SCENARIOS / "highway_case1.toml", "-o", tmp_path / "x", "--set",
                "highway.env=random-road-v0", "--set", "duration=2.0", "--set",
                "collision.time=1.0", "--set", "collision.vy0=1.0")
    if importlib.util.find_spec("noise") is None:
        assert r.returncode == 2, r.stderr
        assert ("highway.env = 'random-road-v0': expected the package 'noise' installed (pip "
                "install noise)") in r.stderr
        assert "Traceback" not in r.stderr
        assert list(tmp_path.iterdir()) == []
    else:  # the ego at 30 m/s on its generated road: a completed run, whatever its status
        assert r.returncode == 0, r.stderr
        metrics = json.loads((tmp_path / "x" / "metrics.json").read_text())
        assert metrics["impact_time_s"] == 1.0 and metrics["vx0_mps"] == pytest.approx(30.0)
        assert metrics["status"] in ("ok", "left_road"), metrics["status"]


def test_with_no_substep_the_run_says_the_one_that_fits_its_frame(tmp_path):
    """highway_roundabout without its substep: roundabout-v0's 15 Hz frames take 1/1200 s."""
    text = (SCENARIOS / "highway_roundabout.toml").read_text()
    scenario = tmp_path / "roundabout.toml"
    scenario.write_text("\n".join(line for line in text.splitlines()
                                  if not line.startswith("substep")))
    r = run_cli("check", scenario)
    assert r.returncode == 0 and "4 s at 1/1200 s sub-steps" in r.stdout, r.stdout + r.stderr
    r = run_cli("run", scenario, "-o", tmp_path / "run")
    assert r.returncode == 0, r.stderr
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["substep_s"] == 1 / 1200 and metrics["recovered"] is True
    assert json.loads((tmp_path / "run" / "scenario.json").read_text())["substep"] == 1 / 1200


def test_an_impact_past_the_episode_is_exit_2_before_anything_runs(tmp_path):
    # It ran 116 s and scored a crashed, frozen ego: recovered, vx0_mps 2e-323.
    r = run_cli("run", SCENARIOS / "highway_case1.toml", "-o", tmp_path / "d", "--set",
                "collision.time=1000")
    assert r.returncode == 2, r.stderr
    assert "collision.time = 1000: expected an impact inside highway-fast-v0's episode (30 s" \
        in r.stderr and "at most 29 s" in r.stderr
    assert not (tmp_path / "d").exists()


def test_run_drives_the_mpc_kind_in_highway_env(tmp_path):
    """``control.kind = "mpc"`` in highway-env: the planner at 10 Hz over the 20 s, and it
    recovers the ego of highway_case1 (the contacts off, as above)."""
    r = run_cli("run", SCENARIOS / "highway_case1.toml", "-o", tmp_path / "run", "--set",
                "contacts.enabled=false", "--set", "control.kind=mpc")
    assert r.returncode == 0, r.stderr
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["mpc_updates"] == 200 and metrics["mpc_fallbacks"] == 0
    assert metrics["recovered"] is True and metrics["back_in_original_lane"] is True
    assert metrics["peak_lateral_deviation_m"] < 3.2
