"""Whatever SUMO does with a vehicle postcrash reads (taken off the road, arrived at its
route's end), the run ends with a record saying what happened, never a traceback."""

import json
import subprocess
import sys

import pyarrow.parquet as pq

from ..conftest import REPO, SCENARIOS, run_cli

# multi_event.toml's run 16-000079: the ego, wholly off the road 4.7 s after its impact, is
# taken out of SUMO while car_l.62, struck and driven by postcrash, still has it among the
# neighbours SUMO reported for that step.
RUN_16_000079 = ["sumo.seed=9", "collision.striker.speed=11.525370604128298",
                 "collision.striker.heading_deg=-111.98013662991502",
                 "collision.striker.mass=1227.5190410258283",
                 "collision.striker.offset_m=-1.1404907877449864", "control.kind=brake"]


def test_a_vehicle_taken_off_the_road_is_not_read_again(tmp_path):
    out = tmp_path / "run"
    sets = [a for s in RUN_16_000079 for a in ("--set", s)]
    r = run_cli("run", SCENARIOS / "sumo_multi_event.toml", "-o", out, *sets)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "left_road" and metrics["outcome"] == "left_road"
    assert metrics["left_road_s"] is not None
    rows = pq.read_table(out / "collisions.parquet").to_pylist()
    assert [(row["impact"], row["vehicle_b"]) for row in rows] == [
        ("primary", "striker"), ("secondary", "car_l.62")]
    assert metrics["impacts"] == len(rows) == 2
    # The car struck, driven on by postcrash after the ego left, has its record too.
    (struck,) = metrics["vehicles"]
    assert struck["vehicle"] == "car_l.62" and struck["outcome"] is not None


HANDED_BACK = """
import json, sys
import libsumo
import postcrash.sumo
from postcrash.sumo.host import binary

net = sys.argv[1]
libsumo.start([binary("sumo"), "-n", f"{net}/small.net.xml", "-r", f"{net}/small.rou.xml",
               "--collision.action", "warn", "--no-step-log", "true", "--no-warnings", "true"])
recovery = postcrash.sumo.attach(libsumo, "ego", 10.0, duration=3.0,
                                 collision={"vy0": 0.5}, control={"kind": "feedback"})
while "ego" not in libsumo.simulation.getArrivedIDList():
    libsumo.simulationStep()
before = recovery.metrics()
label = libsumo.simulation.getTime() - libsumo.simulation.getDeltaT()
recovery.run.observe(label)  # as a recovery still listening (a wreck held) does
after = recovery.metrics()
recovery.close()
libsumo.close()
print(json.dumps({"before": [before["outcome"], before["status"]],
                  "after": [after["outcome"], after["status"]], "t": label}))
"""


def test_a_car_handed_back_keeps_its_record_at_its_route_s_end(tmp_path, side_by_side):
    """SUMO drives a recovered car to its route's end: that is not leaving the network."""
    script = tmp_path / "handed_back.py"
    script.write_text(HANDED_BACK)
    r = subprocess.run([sys.executable, str(script), str(side_by_side)], cwd=REPO,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    seen = json.loads(r.stdout.splitlines()[-1])
    assert seen["before"][0] == "handed_back" and seen["t"] > 13.0
    assert seen["after"] == seen["before"]
