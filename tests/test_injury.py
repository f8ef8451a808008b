"""The MAIS 3+ risk curves reproduce Augenstein et al. 2003's published check values."""

import pytest

from postcrash.injury import MPH, direction, mais3_risk


@pytest.mark.parametrize(("pdof", "expected"), [
    (0.0, 0.389), (350.0, 0.389),  # frontal
    (270.0, 0.838),  # near side: a force from the left
    (90.0, 0.478),  # far side
    (180.0, 0.199),  # rear
    (None, 0.427),  # any direction
])
def test_the_papers_check_values_at_30_mph(pdof, expected):
    assert mais3_risk(30.0 * MPH, pdof) == pytest.approx(expected, abs=5e-4)


def test_the_directions_split_at_the_quadrant_bounds():
    assert [direction(a) for a in (44.9, 45.0, 134.9, 135.0, 224.9, 225.0, 314.9, 315.0)] == [
        "frontal", "far_side", "far_side", "rear", "rear", "near_side", "near_side", "frontal"]


def test_the_risk_rises_with_delta_v():
    risks = [mais3_risk(dv, 270.0) for dv in (0.0, 5.0, 10.0, 20.0)]
    assert risks == sorted(risks) and risks[0] < 0.02 < 0.9 < risks[-1]
