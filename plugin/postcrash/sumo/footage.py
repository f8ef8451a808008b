"""What a SUMO run's video shows, read from its folder: the FCD rows in the camera's frame,
the road around the ego (from the network, by sumolib), the vehicles' sizes (from the routes'
vTypes), the ego's contacts and its lateral error. ``video`` draws them."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from postcrash.contacts import CONTACT_MERGE_S
from postcrash.errors import InputError
from postcrash.plots import offset_polyline

DEFAULT_SIZE_M = (5.0, 1.8)  # length, width: SUMO's default vType


@dataclass(frozen=True)
class Contact:
    """A secondary collision of the ego: when, with whom, and where (between the two)."""

    time: float
    partner: str
    x: float
    y: float


class Fcd:
    """The FCD rows of the video's window, ordered by time, positions in the camera's frame."""

    def __init__(self, table, lo: float, hi: float, rotation: Rotation,
                 sizes: dict[str, tuple[float, float]]) -> None:
        import pyarrow.compute as pc

        t_all = table["timestep_time"].to_numpy()
        in_window = pc.and_(pc.greater_equal(table["timestep_time"], lo - 1e-9),
                            pc.less_equal(table["timestep_time"], hi + 1e-9))
        # A step without vehicles is a row of nulls but for the time: it still is a step.
        self.steps = np.unique(t_all[(t_all >= lo - 1e-9) & (t_all <= hi + 1e-9)])
        d = table.filter(pc.and_(in_window, pc.is_valid(table["vehicle_id"]))).to_pydict()
        order = np.argsort(np.asarray(d["timestep_time"]), kind="stable")
        self.t = np.asarray(d["timestep_time"], dtype=np.float64)[order]
        self.ids = np.asarray(d["vehicle_id"], dtype=object)[order]
        types = [d["vehicle_type"][i] or "" for i in order]
        # SUMO names a vehicle's own copy of its type "type@vehicle".
        size = np.array([sizes.get(k.split("@")[0], DEFAULT_SIZE_M) for k in types]).reshape(-1, 2)
        self.length, self.width = size[:, 0], size[:, 1]
        psi = np.radians(90.0 - np.asarray(d["vehicle_angle"], dtype=np.float64)[order])
        fx, fy = rotation.apply(np.asarray(d["vehicle_x"], dtype=np.float64)[order],
                                np.asarray(d["vehicle_y"], dtype=np.float64)[order])
        self.psi = psi - rotation.angle
        # FCD positions are the front bumper's centre (DESIGN §2): the rectangle's centre is
        # half a length behind it.
        self.cx = fx - 0.5 * self.length * np.cos(self.psi)
        self.cy = fy - 0.5 * self.length * np.sin(self.psi)
        self.start = np.searchsorted(self.t, self.steps - 1e-9)
        self.stop = np.searchsorted(self.t, self.steps + 1e-9)

    def rows(self, k: int) -> slice:
        return slice(int(self.start[k]), int(self.stop[k]))

    def find(self, vid: str, t: float) -> int | None:
        k = int(np.argmin(np.abs(self.steps - t))) if len(self.steps) else 0
        rows = self.rows(k)
        hits = np.flatnonzero(self.ids[rows] == vid)
        return rows.start + int(hits[0]) if len(hits) else None


@dataclass(frozen=True)
class Rotation:
    """The camera's one turn for the whole video: the ego drives left to right at the impact.
    (A north-up view would show a north-bound road for the frame's height only.)"""

    angle: float  # rad, counter-clockwise: the world turned by -angle

    def apply(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c, s = math.cos(self.angle), math.sin(self.angle)
        return c * x + s * y, -s * x + c * y


def read_fcd(path: Path):
    import pyarrow.parquet as pq

    return pq.read_table(path, columns=["timestep_time", "vehicle_id", "vehicle_x", "vehicle_y",
                                        "vehicle_angle", "vehicle_type"])


def ego_heading(table, path: Path, ego: str, at: float) -> float:
    """The ego's heading (rad) in the FCD step nearest ``at``."""
    import pyarrow.compute as pc

    rows = table.filter(pc.equal(table["vehicle_id"], ego))
    if rows.num_rows == 0:
        raise InputError(f"{path}: vehicle {ego!r}: expected it in the FCD, and it is not there")
    t = rows["timestep_time"].to_numpy()
    angle = float(rows["vehicle_angle"].to_numpy()[int(np.argmin(np.abs(t - at)))])
    psi = math.radians(90.0 - angle)
    return math.atan2(math.sin(psi), math.cos(psi))


def vtype_sizes(routes: Sequence[Path]) -> dict[str, tuple[float, float]]:
    """Length and width of each vType in the route files (SUMO's defaults where unset)."""
    sizes: dict[str, tuple[float, float]] = {}
    for path in routes:
        for vtype in ET.parse(path).getroot().iter("vType"):
            sizes[vtype.get("id", "")] = (float(vtype.get("length", DEFAULT_SIZE_M[0])),
                                          float(vtype.get("width", DEFAULT_SIZE_M[1])))
    return sizes


def road_shapes(network: Path, rotation: Rotation, box: tuple[float, float, float, float]):
    """The road's polygons (surface, sidewalks) and lane lines (solid, dashed) inside ``box``
    (x0, y0, x1, y1, camera frame): lanes of edges and of junctions, and the junctions."""
    import sumolib

    net = sumolib.net.readNet(str(network), withInternal=True)
    x0, y0, x1, y1 = box

    def turned(points) -> np.ndarray:
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        return np.column_stack(rotation.apply(p[:, 0], p[:, 1]))

    def near(p: np.ndarray) -> bool:
        return bool(p[:, 0].max() >= x0 and p[:, 0].min() <= x1
                    and p[:, 1].max() >= y0 and p[:, 1].min() <= y1)

    surface, sidewalks, solid, dashed = [], [], [], []
    for node in net.getNodes():
        shape = turned(node.getShape())
        if len(shape) >= 3 and near(shape):
            surface.append(shape)
    for edge in net.getEdges():
        lanes = edge.getLanes()
        internal = edge.getFunction() == "internal"
        for i, lane in enumerate(lanes):
            centre = turned(lane.getShape())
            if len(centre) < 2 or not near(centre):
                continue
            half = 0.5 * lane.getWidth()
            left, right = offset_polyline(centre, half), offset_polyline(centre, -half)
            walk = lane.allows("pedestrian") and not lane.allows("passenger")
            (sidewalks if walk else surface).append(np.vstack([left, right[::-1]]))
            if internal or walk:  # no lines across a junction, nor on a sidewalk
                continue
            if i == 0 or not lanes[i - 1].allows("passenger"):
                solid.append(right)
            (solid if i == len(lanes) - 1 else dashed).append(left)
    return surface, sidewalks, solid, dashed


def secondary_contacts(folder: Path, fcd: Fcd, ego: str, since: float) -> list[Contact]:
    """The ego's collisions after the impact, postcrash's (metrics.json's
    ``secondary_collision_events``, when the folder has it; SUMO's own lane-based warnings in
    collisions.xml are not postcrash's contacts), one entry a collision (contacts with the
    same vehicle within ``CONTACT_MERGE_S`` are one), placed between the two vehicles'
    centres."""
    import json

    found: list[tuple[float, str]] = []
    metrics = folder / "metrics.json"
    if metrics.exists():
        record = json.loads(metrics.read_text(encoding="utf-8"))
        if record.get("vehicle") == ego:
            found += [(e["time_s"], e["vehicle"])
                      for e in record.get("secondary_collision_events", [])
                      if e["time_s"] >= since - 1e-9]
    contacts: list[Contact] = []
    last: dict[str, float] = {}
    for t, partner in sorted(found):
        if t - last.get(partner, -math.inf) <= CONTACT_MERGE_S:
            last[partner] = t
            continue
        last[partner] = t
        a, b = fcd.find(ego, t), fcd.find(partner, t)
        if a is None:
            continue
        x, y = (fcd.cx[a], fcd.cy[a]) if b is None else (0.5 * (fcd.cx[a] + fcd.cx[b]),
                                                        0.5 * (fcd.cy[a] + fcd.cy[b]))
        contacts.append(Contact(t, partner, float(x), float(y)))
    return contacts


def lateral_errors(folder: Path) -> tuple[np.ndarray, np.ndarray] | None:
    """The ego's lateral error against t since the impact, when the folder has its trajectory."""
    path = folder / "trajectory.parquet"
    if not path.exists():
        return None
    import pyarrow.parquet as pq

    table = pq.read_table(path, columns=["t", "lateral_error"])
    return table["t"].to_numpy(), table["lateral_error"].to_numpy()
