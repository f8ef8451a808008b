"""postcrash video on a SUMO scenario: the frames show the road, the ego where the run put it,
pushed out of its lane and back; render_video on FCDs made by hand, where every pose is known."""

import imageio_ffmpeg
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from postcrash.errors import InputError
from postcrash.runner import model_takeover
from postcrash.scenario import load_scenario
from postcrash.sumo import video
from postcrash.sumo.host import netconvert
from postcrash.sumo.video import EGO, EGO_EDGE_POSTCRASH, ROAD, render_video

from ..conftest import SCENARIOS, run_cli
from .conftest import ROUTES

ROAD_WIDTH_M = 9.6  # both networks: three lanes of 3.2 m, the ego's lane in the middle
ROWS = slice(100, 400)  # where the road's edges can be: not the captions at the top and bottom
LANE_HALF_WIDTH_M = 1.6


def frames(path):
    """The video's fps and its frames, one at a time (a whole video does not fit in memory)."""
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    width, height = meta["size"]
    return meta["fps"], (np.frombuffer(raw, np.uint8).reshape(height, width, 3)
                         for raw in reader)


def near(frame, colour, tolerance):
    return (np.abs(frame.astype(np.int16) - np.array(colour)) < tolerance).all(axis=2)


def measure(frame):
    """From the pixels alone: the ego's centre left of the middle lane's centreline (m, from
    the rows of the road's two solid edge lines) and the pixels a metre (from their distance)."""
    white = frame[ROWS].min(axis=2) > 200
    lines = np.flatnonzero(white.mean(axis=1) > 0.5) + ROWS.start
    groups = np.split(lines, np.flatnonzero(np.diff(lines) > 1) + 1)
    assert len(groups) == 2, f"expected the road's two edge lines, found rows {lines}"
    top, bottom = (float(g.mean()) for g in groups)
    # The legend's ego swatches are below ROWS.
    ego_rows = np.nonzero(near(frame[ROWS], EGO, 50))[0] + ROWS.start
    assert len(ego_rows) > 300, "the ego is not in the frame"
    px_per_m = (bottom - top) / ROAD_WIDTH_M
    return (0.5 * (top + bottom) - ego_rows.mean()) / px_per_m, px_per_m


def check_frame(frame):
    """Not blank: varied, mostly road and verge, the ego in its colour."""
    assert frame.std() > 20.0
    assert near(frame, ROAD, 20).mean() > 0.15
    assert near(frame[ROWS], EGO, 50).sum() > 300  # not the legend's swatches


@pytest.fixture(scope="module")
def case1(tmp_path_factory):
    """``postcrash video`` on sumo_case1 as a user runs it (SUMO ends at 165 s, after the
    video's window), and the lateral error of the same impact on the model backend. Contacts
    are off: with them the ego hits car_l.61 in the next lane, which the model backend does
    not have."""
    out = tmp_path_factory.mktemp("video") / "out.mp4"
    r = run_cli("video", SCENARIOS / "sumo_case1.toml", "-o", out, "--set", "sumo.end=165.0",
                "--set", "contacts.enabled=false")
    assert r.returncode == 0, r.stderr
    scenario = load_scenario(SCENARIOS / "sumo_case1.toml")
    # On a straight lane the takeover in SUMO is the model backend's run (both start at 30 m/s
    # with the impact's vy0, on a straight path): what the video must show, independently.
    takeover = model_takeover(scenario)
    takeover.advance(scenario.duration)
    trajectory = takeover.trajectory()
    return r.stdout, out, scenario, trajectory["t"], trajectory["lateral_error"]


def test_the_video_shows_the_ego_pushed_out_of_its_lane_and_back(case1):
    stdout, out, scenario, t_model, e_y_model = case1
    duration = scenario.duration
    window_s = video.BEFORE_S + duration + video.AFTER_S
    fps, decoded = frames(out)
    assert fps == pytest.approx(1.0 / scenario.sumo.step_length)
    offsets = []
    for k, frame in enumerate(decoded):
        check_frame(frame)
        offset, px_per_m = measure(frame)
        assert px_per_m == pytest.approx(video.PX_PER_M, rel=0.03)
        offsets.append(offset)
        since = -video.BEFORE_S + k * scenario.sumo.step_length
        # SUMO drives it in its lane's centre before the impact and after the handback.
        expected = float(np.interp(since, t_model, e_y_model)) if 0 <= since <= duration else 0
        assert offset == pytest.approx(expected, abs=0.25), f"frame {k}, {since:+.1f} s"
    assert len(offsets) >= round(window_s * 10)
    assert f"{len(offsets)} frames" in stdout
    offsets = np.asarray(offsets)
    # Out of its lane (its centre past the lane line) and back to the centre.
    assert offsets.max() > LANE_HALF_WIDTH_M + 0.3
    assert abs(offsets[-1]) < 0.2
    peak = int(np.argmax(offsets))
    assert video.BEFORE_S < peak * scenario.sumo.step_length < video.BEFORE_S + 3.0
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]


def test_video_of_a_model_scenario_exits_2(tmp_path):
    r = run_cli("video", SCENARIOS / "paper_case1_generalized.toml", "-o", tmp_path / "x.mp4")
    assert r.returncode == 2 and "expected 'sumo' or 'highway'" in r.stderr
    assert list(tmp_path.iterdir()) == []


# render_video on FCDs made by hand: the ego's poses are exactly known.
IMPACT_S, DURATION_S, STEP_S = 3.0, 3.0, 0.2
PEAK_M = 2.5


def lateral(t):
    """The made-up excursion: left and back while "postcrash drives"."""
    inside = (t >= IMPACT_S) & (t <= IMPACT_S + DURATION_S)
    return np.where(inside, PEAK_M * np.sin(np.pi * (t - IMPACT_S) / DURATION_S), 0.0)


@pytest.fixture(scope="module", params=["east", "north"])
def handmade(request, tmp_path_factory):
    """A 900 m three-lane road driven east or north, and an FCD on it: the ego in the middle
    lane, 10 m behind a truck in the right lane; a 0.2 s step."""
    folder = tmp_path_factory.mktemp(request.param)
    east = request.param == "east"
    end = "900.0" if east else "0.0", "0.0" if east else "900.0"
    (folder / "n.nod.xml").write_text(f'<nodes><node id="a" x="0" y="0"/>'
                                      f'<node id="b" x="{end[0]}" y="{end[1]}"/></nodes>')
    (folder / "n.edg.xml").write_text('<edges><edge id="road" from="a" to="b" numLanes="3" '
                                      'width="3.2" speed="33.0"/></edges>')
    netconvert(folder / "n.nod.xml", folder / "n.edg.xml", folder / "n.net.xml")
    (folder / "n.rou.xml").write_text(ROUTES.replace(
        "<route ", '<vType id="truck" length="12.0" width="2.5"/>\n    <route '))
    t = np.round(np.arange(0.0, 9.0 + 1e-9, STEP_S), 9)
    along = 50.0 + 30.0 * t  # the ego's front bumper
    # Lanes lie right of the road's axis: the middle lane's centre is 4.8 m to its right.
    right_of_axis = 4.8 - lateral(t)
    n = len(t)
    x = np.concatenate([along, along + 10.0]) if east else np.concatenate([right_of_axis,
                                                                           np.full(n, 8.0)])
    y = np.concatenate([-right_of_axis, np.full(n, -8.0)]) if east else np.concatenate(
        [along, along + 10.0])
    pq.write_table(pa.table({
        "timestep_time": np.concatenate([t, t]),
        "vehicle_id": ["ego"] * n + ["lorry"] * n,
        "vehicle_x": x, "vehicle_y": y,
        "vehicle_angle": np.full(2 * n, 90.0 if east else 0.0, dtype=np.float32),
        "vehicle_type": ["steady@ego"] * n + ["truck"] * n,
    }), folder / "fcd.parquet")
    return folder


def outlined(frame):
    """Whether the ego has postcrash's yellow outline (or the impact's yellow marker is in view:
    it is out of view 1.6 s after the impact, at 30 m/s)."""
    return near(frame[ROWS], EGO_EDGE_POSTCRASH, 40).sum() > 300


def test_render_video_puts_the_ego_where_the_fcd_says(handmade, tmp_path):
    target = tmp_path / "v.mp4"
    frames_n, seconds = render_video(handmade, handmade / "n.net.xml", target, ego="ego",
                                     impact_time=IMPACT_S, duration=DURATION_S,
                                     step_length=STEP_S, routes=[handmade / "n.rou.xml"])
    # 0 s to 8 s (3 s - 5 s clipped to the FCD's start): 41 steps, each shown twice.
    steps = round((IMPACT_S + DURATION_S + video.AFTER_S) / STEP_S) + 1
    assert (frames_n, seconds) == (2 * steps, pytest.approx(2 * steps / 10.0))
    fps, decoded = frames(target)
    assert fps == 10.0
    offsets = []
    for k, frame in enumerate(decoded):
        check_frame(frame)
        offset, px_per_m = measure(frame)
        t = (k // 2) * STEP_S
        expected = float(lateral(np.array([t]))[0])
        assert offset == pytest.approx(expected, abs=0.15), f"frame {k}"
        assert outlined(frame) == (IMPACT_S <= t <= IMPACT_S + DURATION_S + 1e-9), f"frame {k}"
        offsets.append(offset)
        if k == 0:
            # The truck, 12 m x 2.5 m from its vType, 10 m ahead: its length in pixels.
            cols = np.flatnonzero(near(frame[ROWS], video.TRAFFIC, 40).any(axis=0))
            assert (cols.max() - cols.min()) / px_per_m == pytest.approx(12.0, abs=0.5)
    assert max(offsets) == pytest.approx(PEAK_M, abs=0.15)


def test_a_baseline_has_no_impact_and_no_postcrash(handmade, tmp_path):
    target = tmp_path / "v.mp4"
    render_video(handmade, handmade / "n.net.xml", target, ego="ego", impact_time=IMPACT_S,
                 duration=DURATION_S, step_length=STEP_S, struck=False)
    _, decoded = frames(target)
    assert not any(outlined(frame) for frame in decoded)


def test_render_video_refuses_an_absent_ego_and_writes_nothing(handmade, tmp_path):
    with pytest.raises(InputError, match="'nobody'"):
        render_video(handmade, handmade / "n.net.xml", tmp_path / "v.mp4", ego="nobody",
                     impact_time=IMPACT_S, duration=DURATION_S, step_length=STEP_S)
    assert list(tmp_path.iterdir()) == []


def test_a_failure_while_rendering_leaves_no_file(handmade, tmp_path, monkeypatch):
    def broken(self, k):
        raise RuntimeError("boom")

    monkeypatch.setattr(video._Scene, "frame", broken)
    with pytest.raises(RuntimeError, match="boom"):
        render_video(handmade, handmade / "n.net.xml", tmp_path / "v.mp4", ego="ego",
                     impact_time=IMPACT_S, duration=DURATION_S, step_length=STEP_S)
    assert list(tmp_path.iterdir()) == []
