"""Running a highway-env scenario: an episode for ``postcrash run``, a video for
``postcrash video``."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import gymnasium
import numpy as np

from postcrash.highway import ENV_ID
from postcrash.scenario import HighwaySection, Scenario


def highway_section(scenario: Scenario) -> HighwaySection:
    return scenario.highway or HighwaySection()


# A video shows the ego's path as a trail, large enough to see a 2 m excursion.
VIDEO_CONFIG = {"show_trajectories": True, "screen_width": 900, "screen_height": 240,
                "scaling": 8.0}


def env_config(scenario: Scenario, defaults: dict | None = None) -> dict:
    """The environment's config for a scenario: ``defaults``, then its [highway] section (the
    pass-through ``config`` table first) and the physics."""
    hw, c = highway_section(scenario), scenario.collision
    return {
        **(defaults or {}),
        **hw.config,
        "lanes_count": hw.lanes_count,
        "vehicles_count": hw.vehicles_count,
        "vehicles_density": hw.vehicles_density,
        "simulation_frequency": hw.simulation_frequency,
        "policy_frequency": hw.policy_frequency,
        "initial_lane_id": hw.initial_lane_id,
        "ego_speed": hw.ego_speed,
        "action_mode": hw.action_mode,
        "collision": {"time": c.time, "vy0": c.vy0, "wz0": c.wz0, "enabled": c.enabled},
        "recovery_duration": scenario.duration,
        "substep": scenario.substep,
        "log_interval": scenario.log_interval,
        "vehicle": scenario.vehicle.model_dump(exclude_none=True),
        "model": scenario.model.model_dump(),
        "control": scenario.control.model_dump(exclude_none=True),
        "metrics": scenario.metrics.model_dump(),
    }


def make_env(scenario: Scenario, render_mode: str | None = None,
             defaults: dict | None = None) -> gymnasium.Env:
    return gymnasium.make(ENV_ID, config=env_config(scenario, defaults), render_mode=render_mode)


def run_episode(env: gymnasium.Env, seed: int) -> dict:
    """One episode with a zero action (the heuristic ignores it; for an agent it is "no
    control"); the last step's info."""
    env.reset(seed=seed)
    action = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)
    while True:
        _, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return info


def record_video(scenario: Scenario, target: Path) -> tuple[int, float]:
    """Record one episode to ``target`` (MP4), a frame every simulation step; returns the
    video's frames and seconds. Written beside the target and moved into place whole."""
    import imageio_ffmpeg
    from gymnasium.wrappers import RecordVideo

    env = make_env(scenario, render_mode="rgb_array", defaults=VIDEO_CONFIG)
    with tempfile.TemporaryDirectory(dir=target.parent, prefix=f".{target.name}.") as tmp:
        recorder = RecordVideo(env, video_folder=str(Path(tmp) / "video"), name_prefix="episode",
                               episode_trigger=lambda _: True, disable_logger=True)
        # highway-env hands its intermediate frames to the wrapper: every simulation step.
        env.unwrapped.set_record_video_wrapper(recorder)
        run_episode(recorder, highway_section(scenario).seed)
        recorder.close()
        videos = sorted((Path(tmp) / "video").glob("*.mp4"))
        if not videos:
            raise RuntimeError("gymnasium's RecordVideo wrote no video")
        frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(videos[0]))
        shutil.move(str(videos[0]), target)
    return frames, seconds
