import math

import pytest

from postcrash.contacts import CONTACT_MERGE_S, ContactLog
from postcrash.geometry import corners, gap, overlap


def test_rectangles_overlap_and_gap():
    a = corners(0.0, 0.0, 0.0, 4.0, 2.0)
    assert overlap(a, corners(3.9, 0.0, 0.0, 4.0, 2.0))
    assert not overlap(a, corners(4.5, 0.0, 0.0, 4.0, 2.0))
    assert gap(a, corners(4.5, 0.0, 0.0, 4.0, 2.0)) == pytest.approx(0.5)
    assert gap(a, corners(0.0, 3.0, 0.0, 4.0, 2.0)) == pytest.approx(1.0)
    # A rectangle turned 45° whose corner points at a's side: the gap is corner to side.
    b = corners(0.0, 1.0 + 0.3 + math.sqrt(2.0), math.pi / 4, 2.0, 2.0)
    assert gap(a, b) == pytest.approx(0.3)
    # Side by side 0.5 m apart, and one turned enough that a corner crosses over.
    assert not overlap(a, corners(0.0, 2.5, 0.0, 4.0, 2.0))
    assert overlap(a, corners(0.0, 2.5, 0.4, 4.0, 2.0))


def test_contact_log_counts_each_collision_once_and_merges_flicker():
    log = ContactLog()
    ego = (0.0, 0.0, 0.0, 4.0, 2.0)
    far = ("far", 30.0, 0.0, 0.0, 4.0, 2.0)
    near = ("near", 3.0, 0.0, 0.0, 4.0, 2.0)
    log.observe(0.0, ego, [far])
    assert log.min_gap_m == pytest.approx(26.0)
    log.observe(0.1, ego, [far, near])
    log.observe(0.2, ego, [far])  # out of contact for one step
    log.observe(0.3, ego, [far, near])  # the same sideswipe
    log.observe(0.3 + CONTACT_MERGE_S + 0.2, ego, [near])  # a new one
    log.observe(2.0, ego, [], reported=["rear"])  # the host saw one we could not
    record = log.record()
    assert record["secondary_collisions"] == 3
    assert [e["vehicle"] for e in record["secondary_collision_events"]] == ["near", "near", "rear"]
    assert record["min_gap_m"] == 0.0


def test_no_vehicle_no_gap():
    assert ContactLog().record() == {"secondary_collisions": 0, "secondary_collision_events": [],
                                     "min_gap_m": None}
