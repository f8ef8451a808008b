"""A small network of our own for the SUMO tests: 900 m, three lanes of 3.2 m."""

from pathlib import Path

import pytest

from postcrash.sumo.host import netconvert

NODES = """<nodes>
    <node id="a" x="0.0" y="0.0"/>
    <node id="b" x="900.0" y="0.0"/>
</nodes>
"""
EDGES = """<edges>
    <edge id="road" from="a" to="b" numLanes="3" width="3.2" speed="33.0"/>
</edges>
"""
# The ego in the middle lane with "buddy" beside it on the left, both at 30 m/s with no speed
# spread and no lane changes; "early" leaves the network at 3 s.
ROUTES = """<routes>
    <vType id="steady" length="4.5" width="1.8" sigma="0.0" maxSpeed="30.0" speedFactor="1.0"
           lcStrategic="-1" lcKeepRight="0" lcSpeedGain="0" latAlignment="center"/>
    <route id="r" edges="road"/>
    <vehicle id="early" type="steady" route="r" depart="0.0" departLane="0" departSpeed="30"
             arrivalPos="80"/>
    <vehicle id="ego" type="steady" route="r" depart="2.0" departLane="1" departSpeed="30"/>
    <vehicle id="buddy" type="steady" route="r" depart="2.0" departLane="2" departSpeed="30"/>
</routes>
"""


@pytest.fixture(scope="session")
def side_by_side(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("net")
    (folder / "small.nod.xml").write_text(NODES)
    (folder / "small.edg.xml").write_text(EDGES)
    (folder / "small.rou.xml").write_text(ROUTES)
    netconvert(folder / "small.nod.xml", folder / "small.edg.xml", folder / "small.net.xml")
    return folder


def write_scenario(tmp_path: Path, nets: Path, *, name: str, vehicle: str = "ego",
                   time: float = 10.0, vy0: float = 0.0, wz0: float = 0.0,
                   kind: str = "heuristic", network: str | None = None, gui: bool = False,
                   control: str = "") -> Path:
    network = network or str(nets / "small.net.xml")
    path = tmp_path / f"{name}.toml"
    path.write_text(f"""
name = "{name}"
backend = "sumo"
duration = 10.0
[sumo]
network = "{network}"
routes = "{nets / 'small.rou.xml'}"
end = 40.0
seed = 1
gui = {str(gui).lower()}
[collision]
vehicle = "{vehicle}"
time = {time}
vy0 = {vy0}
wz0 = {wz0}
[control]
kind = "{kind}"
preset = "paper-case1-generalized"
{control}
""")
    return path
