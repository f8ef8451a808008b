"""Running a highway-env scenario: an episode for ``postcrash run``, a video for
``postcrash video``.

``[highway] env`` picks the environment (default ``highway-fast-v0``, as postcrash's highway:
``postcrash.highway.defaults``). Of the [highway] keys that are highway-env config keys
(lanes_count, vehicles_count, vehicles_density, simulation_frequency, policy_frequency,
initial_lane_id), an environment gets those its own config has; the others are dropped (a
roundabout has no lanes_count), so one scenario runs on several environments with ``--set
highway.env=...``. ``config = {...}`` is passed on as it is.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import gymnasium
import numpy as np

from postcrash.highway import defaults as fast_highway
from postcrash.highway import making
from postcrash.highway.injection import CollisionInjection, env_idle_action, injection
from postcrash.scenario import HighwaySection, Scenario


def highway_section(scenario: Scenario) -> HighwaySection:
    return scenario.highway or HighwaySection()


# A video of the highway shows the ego's path as a trail, large enough to see a 2 m excursion;
# other environments keep their own view (a roundabout, an intersection fit their screen).
HIGHWAY_VIDEO_CONFIG = {"screen_width": 900, "screen_height": 240, "scaling": 8.0}
VIDEO_CONFIG = {"show_trajectories": True}


def make_env(scenario: Scenario, render_mode: str | None = None, overrides: dict | None = None,
             source: str = "scenario") -> CollisionInjection:
    """The scenario's environment, wrapped; ``source`` names the scenario in errors. Its
    episode steps on past the ego's recovery until every vehicle postcrash drives has come to
    the end of its window (or to the environment's own end, its config's ``duration``): a
    run's wrecks are on its road (``CollisionInjection.for_scenario``)."""
    hw = highway_section(scenario)
    scene = fast_highway.HIGHWAY_SCENE if hw.env == fast_highway.BASE_ENV else {}
    unset = {key: value for key, value in scene.items() if getattr(hw, key) is None}
    if unset:
        scenario = scenario.model_copy(update={"highway": hw.model_copy(update=unset)})
    base = making.make(hw.env, source, config=making.env_config(hw, overrides),
                       render_mode=render_mode)
    return CollisionInjection.for_scenario(base, scenario, source, step_on=True)


def idle_action(env: gymnasium.Env):
    """What ``run_episode`` sends: for an agent a zero action ("no control"), else the
    environment's idle action (the ego under its own behaviour up to the impact)."""
    wrapper = injection(env)
    if wrapper.options.action_mode == "agent":
        return np.zeros(2, dtype=np.float32)
    return env_idle_action(wrapper.env.unwrapped)


def run_episode(env: gymnasium.Env, seed: int) -> dict:
    """One episode with the idle action; the last step's info."""
    env.reset(seed=seed)
    action = idle_action(env)
    while True:
        _, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return info


def private_runtime_dir() -> None:
    """SDL (pygame, rendering off screen) complains on stderr when XDG_RUNTIME_DIR is unset or
    not a private folder of the user's: give it one, for this process, before pygame starts.
    (SDL_VIDEODRIVER=dummy would silence it too, and render blank frames: DESIGN §6.)"""
    current = os.environ.get("XDG_RUNTIME_DIR")
    if current and _private_dir(current):
        return
    folder = tempfile.mkdtemp(prefix="postcrash-xdg-")
    os.chmod(folder, 0o700)
    os.environ["XDG_RUNTIME_DIR"] = folder


def _private_dir(path: str) -> bool:
    try:
        st = os.stat(path)
    except OSError:
        return False
    return os.path.isdir(path) and st.st_uid == os.getuid() and st.st_mode & 0o077 == 0


def record_video(scenario: Scenario, target: Path,
                 source: str = "scenario") -> tuple[int, float, dict, list[dict] | None]:
    """Record one episode to ``target`` (MP4), a frame every simulation step, in real time;
    returns the video's frames and seconds, and the episode's recovery record and impacts.
    Written beside the target and moved into place whole."""
    private_runtime_dir()
    import imageio_ffmpeg
    from gymnasium.wrappers import RecordVideo

    hw = highway_section(scenario)
    overrides = {**VIDEO_CONFIG,
                 **(HIGHWAY_VIDEO_CONFIG if hw.env == fast_highway.BASE_ENV else {})}
    env = make_env(scenario, render_mode="rgb_array", overrides=overrides, source=source)
    with tempfile.TemporaryDirectory(dir=target.parent, prefix=f".{target.name}.") as tmp:
        recorder = RecordVideo(env, video_folder=str(Path(tmp) / "video"), name_prefix="episode",
                               episode_trigger=lambda _: True, disable_logger=True)
        # highway-env hands its intermediate frames to the wrapper: every simulation step.
        env.unwrapped.set_record_video_wrapper(recorder)
        recorder.frames_per_sec = env.unwrapped.config["simulation_frequency"]  # real time
        info = run_episode(recorder, hw.seed)
        collisions = env.collisions() if env.takeover is not None else None
        recorder.close()
        videos = sorted((Path(tmp) / "video").glob("*.mp4"))
        if not videos:
            raise RuntimeError("gymnasium's RecordVideo wrote no video")
        frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(videos[0]))
        shutil.move(str(videos[0]), target)
    return frames, seconds, info.get("recovery") or {"status": "no_impact"}, collisions
