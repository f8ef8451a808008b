"""A video of a SUMO run (``postcrash video`` on a SUMO scenario): a top-down animation of the
run folder's FCD, the camera on the struck vehicle, from a few seconds before the impact to a
little after postcrash hands it back.

One frame a SUMO step, played at real time. The figure is drawn once; each frame only moves the
vehicles, the trail, the markers and the captions, and the frames go straight to ffmpeg.
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from postcrash.errors import InputError
from postcrash.scenario import Scenario
from postcrash.sumo.footage import (
    Fcd,
    Rotation,
    ego_heading,
    lateral_errors,
    read_fcd,
    road_shapes,
    secondary_contacts,
    vtype_sizes,
)

FRAME_PX = (1440, 480)  # width, height: even, and whole H.264 macroblocks (16 px)
WINDOW_M = (96.0, 32.0)  # the camera's view around the ego, the frame's aspect
PX_PER_M = FRAME_PX[0] / WINDOW_M[0]
DPI = 100
BEFORE_S = 5.0  # the video starts this long before the impact
AFTER_S = 2.0  # and ends this long after postcrash's recovery window
MAX_FRAME_DT = 0.1  # s of simulated time a frame, at most
FLASH_S = 1.0  # an impact or a secondary collision flashes this long
MARKING_M = (6.0, 12.0)  # dashed lane line: line, gap (a German motorway's)
MARKING_WIDTH_M = 0.15

# Colours as 0-255 RGB, so that a test can look for them in the decoded frames.
GRASS = (196, 214, 176)
ROAD = (92, 92, 96)
SIDEWALK = (170, 170, 170)
MARKING = (255, 255, 255)
TRAFFIC = (110, 160, 210)
TRAFFIC_EDGE = (20, 40, 70)
EGO = (220, 20, 20)
EGO_EDGE_SUMO = (40, 0, 0)  # SUMO drives the ego
EGO_EDGE_POSTCRASH = (255, 215, 0)  # postcrash drives it: a thick yellow outline
TRAIL = (255, 140, 0)
IMPACT = (255, 230, 0)
SECONDARY = (200, 0, 200)


def _rgb(colour: tuple[int, int, int], alpha: float = 1.0) -> tuple[float, float, float, float]:
    return (colour[0] / 255, colour[1] / 255, colour[2] / 255, alpha)


def _boxes(cx: np.ndarray, cy: np.ndarray, psi: np.ndarray, length: np.ndarray,
           width: np.ndarray, front: float = 0.5, back: float = -0.5) -> np.ndarray:
    """Oriented rectangles (n, 4, 2) from ``back`` to ``front`` (fractions of the length)."""
    c, s = np.cos(psi), np.sin(psi)
    along = np.array([front, back, back, front])[None, :] * length[:, None]
    across = np.array([0.5, 0.5, -0.5, -0.5])[None, :] * width[:, None]
    x = cx[:, None] + along * c[:, None] - across * s[:, None]
    y = cy[:, None] + along * s[:, None] + across * c[:, None]
    return np.stack([x, y], axis=-1)


class _Scene:
    """The figure, drawn once: the road and the static captions; ``frame(k)`` moves the rest to
    FCD step k and returns the picture (height, width, 3) as bytes."""

    def __init__(self, folder: Path, fcd: Fcd, road, *, ego: str, impact_time: float,
                 duration: float, title: str, struck: bool) -> None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.collections import LineCollection, PolyCollection

        self.fcd, self.impact_time, self.duration, self.struck = fcd, impact_time, duration, struck
        self.is_ego = fcd.ids == ego
        rows = np.flatnonzero(self.is_ego)
        self.ego_t, self.ego_x, self.ego_y = fcd.t[rows], fcd.cx[rows], fcd.cy[rows]
        at = rows[int(np.argmin(np.abs(self.ego_t - impact_time)))]
        self.impact_xy = (float(fcd.cx[at]), float(fcd.cy[at]))
        self.contacts = secondary_contacts(folder, fcd, ego, impact_time) if struck else []
        self.lateral = lateral_errors(folder) if struck else None
        self.camera = (float(self.ego_x[0]), float(self.ego_y[0]))

        surface, sidewalks, solid, dashed = road
        pt_per_m = PX_PER_M * 72.0 / DPI
        self.fig = fig = plt.figure(figsize=(FRAME_PX[0] / DPI, FRAME_PX[1] / DPI), dpi=DPI,
                                    facecolor=_rgb(GRASS))
        self.ax = ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
        ax.set_axis_off()
        ax.set_autoscale_on(False)
        # The edge in the road's own colour closes the hairline seams between lanes.
        ax.add_collection(PolyCollection(surface, facecolors=_rgb(ROAD), edgecolors=_rgb(ROAD),
                                         linewidths=1.0, zorder=1))
        ax.add_collection(PolyCollection(sidewalks, facecolors=_rgb(SIDEWALK),
                                         edgecolors="none", zorder=1))
        line_pt = MARKING_WIDTH_M * pt_per_m
        ax.add_collection(LineCollection(solid, colors=_rgb(MARKING), linewidths=line_pt,
                                         zorder=2))
        # Dash patterns are in line widths.
        dash = (0.0, tuple(m * pt_per_m / line_pt for m in MARKING_M))
        ax.add_collection(LineCollection(dashed, colors=_rgb(MARKING), linewidths=line_pt,
                                         linestyles=[dash], zorder=2))
        self.trail, = ax.plot([], [], color=_rgb(TRAIL), lw=2.0, zorder=3,
                              solid_capstyle="round")
        self.traffic = PolyCollection([], facecolors=_rgb(TRAFFIC),
                                      edgecolors=_rgb(TRAFFIC_EDGE), linewidths=0.8, zorder=6)
        self.ego_box = PolyCollection([], facecolors=_rgb(EGO), zorder=6)
        # A dark windscreen shows which way each vehicle faces.
        self.screens = PolyCollection([], facecolors=(0.0, 0.0, 0.0, 0.45), edgecolors="none",
                                      zorder=7)
        for artist in (self.traffic, self.ego_box, self.screens):
            ax.add_collection(artist)
        # Markers lie on the road, under the vehicles.
        self.impact_flash, = ax.plot(*self.impact_xy, marker="*", ms=60, color=_rgb(IMPACT),
                                     mec=_rgb((120, 60, 0)), ls="none", zorder=5)
        self.impact_mark, = ax.plot(*self.impact_xy, marker="X", ms=12, color=_rgb(IMPACT),
                                    mec="k", ls="none", zorder=5)
        label_box = {"boxstyle": "round,pad=0.3", "facecolor": (1, 1, 1, 0.85),
                     "edgecolor": "none"}
        # Labels sit off the road: below the impact, above a secondary collision.
        self.impact_label = ax.annotate(
            "impact", self.impact_xy, xytext=(0, -95), textcoords="offset pixels", fontsize=11,
            fontweight="bold", ha="center", va="top", zorder=9, bbox=label_box,
            annotation_clip=False, arrowprops={"arrowstyle": "-", "color": "k", "lw": 1.0})
        self.marks = []
        for c in self.contacts:
            ring, = ax.plot(c.x, c.y, marker="o", ms=14, mfc="none", mec=_rgb(SECONDARY),
                            mew=3.0, ls="none", zorder=5)
            glow, = ax.plot(c.x, c.y, marker="o", ms=40, mfc=_rgb(SECONDARY, 0.35),
                            mec=_rgb(SECONDARY), mew=2.0, ls="none", zorder=5)
            label = ax.annotate(
                f"secondary collision: {c.partner} ({c.time - impact_time:+.1f} s)",
                (c.x, c.y), xytext=(0, 95), textcoords="offset pixels", color=_rgb(SECONDARY),
                fontsize=11, fontweight="bold", ha="center", va="bottom", zorder=9,
                bbox=label_box, annotation_clip=False,
                arrowprops={"arrowstyle": "-", "color": _rgb(SECONDARY), "lw": 1.0})
            self.marks.append((c, ring, glow, label))
        self.box = {"boxstyle": "round,pad=0.35", "facecolor": (0, 0, 0, 0.6),
                    "edgecolor": "none"}
        self.clock = fig.text(0.008, 0.895, "", color="w", fontsize=12, va="top", ha="left",
                              family="monospace", bbox=self.box)
        self.phase = fig.text(0.992, 0.975, "", color="w", fontsize=13, fontweight="bold",
                              va="top", ha="right", bbox=self.box)
        self.readout = fig.text(0.992, 0.895, "", color="w", fontsize=12, va="top", ha="right",
                                family="monospace", bbox=self.box)
        self.overlay = _overlay(title, ego, struck, bool(self.contacts), self.box)

    def frame(self, k: int) -> bytes:
        fcd, t = self.fcd, float(self.fcd.steps[k])
        rows = fcd.rows(k)
        here = self.is_ego[rows]
        if here.any():
            i = rows.start + int(np.flatnonzero(here)[0])
            self.camera = (float(fcd.cx[i]), float(fcd.cy[i]))
        half_w, half_h = 0.5 * WINDOW_M[0], 0.5 * WINDOW_M[1]
        self.ax.set_xlim(self.camera[0] - half_w, self.camera[0] + half_w)
        self.ax.set_ylim(self.camera[1] - half_h, self.camera[1] + half_h)
        pose = (fcd.cx[rows], fcd.cy[rows], fcd.psi[rows], fcd.length[rows], fcd.width[rows])
        boxes = _boxes(*pose)
        self.traffic.set_verts(boxes[~here])
        self.ego_box.set_verts(boxes[here])
        self.screens.set_verts(_boxes(*pose, front=0.35, back=0.15))
        since = t - self.impact_time
        driven = self.struck and -1e-9 <= since <= self.duration + 1e-9
        self.ego_box.set_edgecolor(_rgb(EGO_EDGE_POSTCRASH if driven else EGO_EDGE_SUMO))
        self.ego_box.set_linewidth(3.5 if driven else 1.0)
        past = self.ego_t <= t + 1e-9
        self.trail.set_data(self.ego_x[past], self.ego_y[past])
        hit = self.struck and since >= -1e-9
        for artist in (self.impact_mark, self.impact_label):
            artist.set_visible(hit)
        self.impact_flash.set_visible(hit and since < FLASH_S)
        self.impact_flash.set_alpha(min(1.0, max(0.2, 1.0 - 0.8 * since / FLASH_S)))
        seen = 0
        for c, ring, glow, label in self.marks:
            shown = t >= c.time - 1e-9
            seen += shown
            for artist in (ring, label):
                artist.set_visible(shown)
            glow.set_visible(shown and t < c.time + FLASH_S)
        self.clock.set_text(
            f"t - t_impact = {since:+.1f} s  (SUMO {t:.1f} s)" if self.struck
            else f"t - {self.impact_time:g} s = {since:+.1f} s  (SUMO {t:.1f} s)")
        self.phase.set_text(_phase(self.struck, bool(here.any()), since, self.duration, seen))
        # While postcrash drives, the caption takes the ego's outline colour.
        self.phase.set_color("k" if driven else "w")
        self.phase.get_bbox_patch().set_facecolor(
            _rgb(EGO_EDGE_POSTCRASH, 0.9) if driven else self.box["facecolor"])
        self.readout.set_visible(driven and self.lateral is not None)
        self.readout.set_text(_readout(self.lateral, since))
        self.fig.canvas.draw()
        picture = np.asarray(self.fig.canvas.buffer_rgba())[:, :, :3]
        over, keep = self.overlay
        return ((picture * keep + over) // 255).astype(np.uint8).tobytes()

    def close(self) -> None:
        import matplotlib.pyplot as plt

        plt.close(self.fig)


def _overlay(title: str, ego: str, struck: bool, contacts: bool,
             box: dict) -> tuple[np.ndarray, np.ndarray]:
    """The captions that never change (title, legend, scale bar), drawn once on a transparent
    figure, as (colour x alpha, 255 - alpha) to blend into every frame: text is most of the
    drawing time, and these are most of the text."""
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    fig = plt.figure(figsize=(FRAME_PX[0] / DPI, FRAME_PX[1] / DPI), dpi=DPI,
                     facecolor=(0, 0, 0, 0))
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.set_axis_off()
    fig.text(0.008, 0.975, title, color="w", fontsize=13, fontweight="bold", va="top",
             ha="left", bbox=box)
    handles = [Patch(facecolor=_rgb(EGO), edgecolor=_rgb(EGO_EDGE_SUMO),
                     label=f"{ego}: SUMO drives")]
    if struck:
        handles.append(Patch(facecolor=_rgb(EGO), edgecolor=_rgb(EGO_EDGE_POSTCRASH),
                             linewidth=2.5, label=f"{ego}: postcrash drives"))
    handles += [Patch(facecolor=_rgb(TRAFFIC), edgecolor=_rgb(TRAFFIC_EDGE), label="traffic"),
                Line2D([], [], color=_rgb(TRAIL), lw=2.0, label=f"{ego}'s path")]
    if struck:
        handles.append(Line2D([], [], marker="X", color=_rgb(IMPACT), mec="k", ls="none",
                              label="impact"))
    if contacts:
        handles.append(Line2D([], [], marker="o", mfc="none", mec=_rgb(SECONDARY), mew=2.0,
                              ls="none", label="secondary collision"))
    ax.legend(handles=handles, loc="lower left", ncol=len(handles), fontsize=10,
              framealpha=0.8)
    bar = 10.0 / WINDOW_M[0]  # a 10 m scale bar, bottom right, in axes fractions
    ax.plot([0.975 - bar, 0.975], [0.06, 0.06], color="k", lw=3, transform=ax.transAxes)
    ax.text(0.975 - bar / 2, 0.075, "10 m", ha="center", va="bottom", fontsize=10,
            transform=ax.transAxes)
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba()).astype(np.uint32)
    plt.close(fig)
    alpha = rgba[:, :, 3:]
    return rgba[:, :, :3] * alpha, 255 - alpha


def render_video(folder: Path, network: Path, target: Path, *, ego: str, impact_time: float,
                 duration: float, step_length: float, title: str = "",
                 routes: Sequence[Path] = (), struck: bool = True) -> tuple[int, float]:
    """Render a SUMO run folder (``fcd.parquet``, ``collisions.xml``; ``metrics.json`` and
    ``trajectory.parquet`` when there) to ``target`` (MP4, H.264), the camera on ``ego``, from
    ``impact_time - 5 s`` to ``impact_time + duration + 2 s`` (within the FCD's times). Vehicle
    sizes come from the vTypes in ``routes`` (5 m x 1.8 m otherwise). ``struck = False``: a
    baseline run, the same window with no impact. One frame a SUMO step, at least 10 frames a
    simulated second (a longer step is shown that many times), played at real time. Written
    beside the target and moved into place whole; returns the video's frames and seconds."""
    import imageio_ffmpeg

    folder, target = Path(folder), Path(target)
    fcd_path = folder / "fcd.parquet"
    if not fcd_path.exists():
        raise InputError(f"{folder}: expected a SUMO run folder with fcd.parquet")
    table = read_fcd(fcd_path)
    rotation = Rotation(ego_heading(table, fcd_path, ego, impact_time))
    lo, hi = impact_time - BEFORE_S, impact_time + duration + AFTER_S
    fcd = Fcd(table, lo, hi, rotation, vtype_sizes(routes))
    on_ego = fcd.ids == ego
    if not on_ego.any():
        raise InputError(f"{fcd_path}: vehicle {ego!r}: expected it in the FCD between "
                         f"{lo:g} s and {hi:g} s")
    x, y = fcd.cx[on_ego], fcd.cy[on_ego]
    margin = math.hypot(*WINDOW_M)
    road = road_shapes(network, rotation, (x.min() - margin, y.min() - margin, x.max() + margin,
                                     y.max() + margin))
    scene = _Scene(folder, fcd, road, ego=ego, impact_time=impact_time, duration=duration,
                   title=title or folder.name, struck=struck)
    repeat = max(1, math.ceil(step_length / MAX_FRAME_DT - 1e-9))
    tmp = target.with_name(f".{target.name}.partial-{os.getpid()}.mp4")
    writer = imageio_ffmpeg.write_frames(str(tmp), FRAME_PX, fps=repeat / step_length,
                                         codec="libx264", pix_fmt_out="yuv420p",
                                         macro_block_size=16, ffmpeg_log_level="error")
    try:
        writer.send(None)
        for k in range(len(fcd.steps)):
            picture = scene.frame(k)
            for _ in range(repeat):
                writer.send(picture)
        writer.close()
        frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(tmp))
        os.replace(tmp, target)
    except BaseException:
        writer.close()
        tmp.unlink(missing_ok=True)
        raise
    finally:
        scene.close()
    return frames, seconds


def _phase(struck: bool, present: bool, since: float, duration: float, contacts: int) -> str:
    if not present:
        return "the ego is out of the simulation"
    if not struck:
        return "baseline: no impact, SUMO drives"
    if since < -1e-9:
        return "SUMO drives, before the impact"
    text = (f"postcrash drives: {since:4.1f} of {duration:g} s" if since <= duration + 1e-9
            else "after postcrash's recovery window")
    return text + (f"   secondary collisions: {contacts}" if contacts else "")


def _readout(lateral: tuple[np.ndarray, np.ndarray] | None, since: float) -> str:
    if lateral is None:
        return ""
    t, e_y = lateral
    return f"lateral error e_y = {float(np.interp(since, t, e_y)):+5.2f} m"


def _network(scenario: Scenario) -> Path:
    """The scenario's SUMO network (.net.xml): its own, or its configuration's."""
    return Path(scenario.sumo.net_file)


def _routes(scenario: Scenario) -> list[Path]:
    return [Path(p) for p in scenario.sumo.route_files]


def record_sumo_video(scenario: Scenario, target: Path, source: str = "scenario"
                      ) -> tuple[int, float, dict, list[dict] | None]:
    """Run a SUMO scenario (in a temporary folder) and render it to ``target``; returns the
    video's frames and seconds, and the run's metrics and impacts. The video shows the struck
    vehicle from 5 s before its impact to 2 s after its recovery window. A run without the
    impact (``collision.enabled = false``, a baseline) shows the same window around the
    vehicle and time the scenario names, so that the two videos can be compared side by side."""
    from postcrash.runner import STATUS_NO_IMPACT, run_scenario, write_run

    with tempfile.TemporaryDirectory(prefix="postcrash-video-") as tmp:
        folder = Path(tmp)
        result = run_scenario(scenario, folder, source)
        write_run(result, folder)
        m = result.metrics
        struck = m.get("status") != STATUS_NO_IMPACT
        if struck:
            ego, impact_time = str(m["vehicle"]), float(m["impact_time_s"])
        else:
            first = (scenario.collision if not isinstance(scenario.collision, list)
                     else scenario.collision[0])
            ego, impact_time = first.vehicle, first.time
        frames, seconds = render_video(folder, _network(scenario), target, ego=ego,
                                       impact_time=impact_time, duration=scenario.duration,
                                       step_length=scenario.sumo.step, title=scenario.name,
                                       routes=_routes(scenario), struck=struck)
        return frames, seconds, m, result.collisions
