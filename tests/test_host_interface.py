"""The smallest host, docs/development.md's "Writing a host": two cars on a straight road,
plain Python objects, no simulator. Car "a" is struck; postcrash drives it into car "b", the
scene resolves the contact and takes "b" over too; the outcomes and metrics come out. The
example runs as printed, and its host is driven further here."""

import subprocess
import sys

import pytest

from .docs_blocks import HOST_EXAMPLE, section_block


@pytest.fixture(scope="module")
def example() -> dict:
    """The example's namespace, its classes and its run of 3 s."""
    namespace: dict = {"__name__": "example"}
    exec(compile(section_block(*HOST_EXAMPLE)[1], HOST_EXAMPLE[0], "exec"), namespace)
    return namespace


def run(example: dict, steps: int, **scenario):
    road = example["Road"]([example["Car"]("a", 0.0, 0.0, 25.0),
                            example["Car"]("b", 12.0, 0.0, 15.0)],
                           example["from_keywords"]({"name": "two-cars", **scenario}, "test"))
    road.strike("a", vy=1.0, wz=0.3)
    for _ in range(steps):
        road.step()
    return road


def test_the_example_runs_and_prints_what_the_page_says(tmp_path):
    section, code = section_block(*HOST_EXAMPLE)
    script = tmp_path / "example.py"
    script.write_text(code, encoding="utf-8")
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                       cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0] == "impacts: 1, vehicles involved: 2"
    assert "```text\n" + "\n".join(lines) + "\n```" in section
    host = code[code.index("class Car:"):code.index("\n\n\nscenario = ")]
    assert f"The host is {len(host.splitlines())} lines" in section
    assert f"the whole example {len(code.splitlines())}." in section


def test_the_struck_car_runs_into_the_other_and_both_are_recorded(example):
    crash = example["road"].crash
    assert set(crash.struck) == {"b"}  # "a" ran into "b": the scene took "b" over
    first = crash.scene.records[0]
    assert (first["vehicle_a"], first["vehicle_b"], first["impact"]) == ("a", "b", "secondary")
    assert 9.0 < first["closing_speed_mps"] < 11.0  # 25 against 15 m/s, a little sideways
    assert crash.struck["b"].takeover.start.vx > 15.0  # pushed on by the impulse
    summary = crash.summary("a")
    assert summary["impacts"] == summary["secondary_collisions"] == 1
    assert summary["vehicles_involved"] == 2 and summary["expected_mais3_occupants"] > 0.0
    assert [v["vehicle"] for v in summary["vehicles"]] == ["b"]
    metrics = crash.ego.metrics()
    assert (metrics["vehicle"], metrics["outcome"], metrics["status"]) == ("a", "driving", "ok")


def test_braked_both_are_handed_back_and_the_host_drives_them_on(example):
    road = run(example, 80, duration=5.0, control={"kind": "brake"},
               contacts={"control": {"kind": "brake"}})
    vehicles = road.crash.vehicles()
    assert [(d.vid, d.outcome, d.driving) for d in vehicles] == [
        ("a", "handed_back", False), ("b", "handed_back", False)]
    for d in vehicles:  # on from where postcrash left it, at its speed
        assert road.cars[d.vid].x > d.takeover.state.x
        assert road.cars[d.vid].speed == d.takeover.state.vx > 0.0


def test_a_car_held_as_a_wreck_stands_still_where_it_came_to_rest(example):
    road = run(example, 30, duration=3.0)
    ego = road.crash.ego
    ego.hold()  # as settle does once a car not drivable comes to rest
    x = road.cars["a"].x
    for _ in range(5):
        road.step()
    assert ego.outcome == "stopped_on_road" and not ego.driving
    assert road.cars["a"].x == x and road.cars["a"].speed == 0.0
