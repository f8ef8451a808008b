import math

import numpy as np
import pytest

from postcrash.metrics import (
    Thresholds,
    as_record,
    plain,
    recovery_metrics,
    time_to_recovery,
    verdict,
)

DEFAULT = Thresholds()
T = np.arange(1001) / 100.0  # 0 .. 10 s every 10 ms; T[300] == 3.0 exactly


def trajectory(inside_from: float = 3.0, *, t: np.ndarray = T) -> dict[str, np.ndarray]:
    """A run outside all three thresholds before ``inside_from`` and well inside after it."""
    outside = t < inside_from
    return {
        "t": t,
        "lateral_error": np.where(outside, 1.2, 0.1),
        "heading_error": np.where(outside, math.radians(5.0), math.radians(0.5)),
        "wz": np.where(outside, 0.3, -0.01),
    }


def ttr(tr: dict[str, np.ndarray], thresholds: Thresholds = DEFAULT):
    return time_to_recovery(tr["t"], tr["lateral_error"], tr["heading_error"], tr["wz"],
                            thresholds)


def test_defaults_are_design_section_4():
    assert DEFAULT == Thresholds(lateral_error_m=0.5, heading_error_deg=2.0, yaw_rate_rad_s=0.05,
                                 hold_s=2.0)


def test_inside_from_three_seconds_to_the_end():
    recovered, time = ttr(trajectory(3.0))
    assert bool(recovered) is True
    assert time == 3.0


def test_leaving_again_at_the_end_is_no_recovery():
    tr = trajectory(3.0)
    tr["lateral_error"][-1] = 0.8
    recovered, time = ttr(tr)
    assert not recovered
    assert math.isnan(time)


def test_a_later_excursion_moves_the_recovery_time():
    tr = trajectory(3.0)
    tr["wz"][500] = 0.2  # t = 5.0 s
    recovered, time = ttr(tr)
    assert recovered
    assert time == 5.01


def test_shorter_than_the_hold_is_no_recovery():
    recovered, time = ttr(trajectory(8.5))  # 1.5 s inside, hold 2 s
    assert not recovered and math.isnan(time)
    recovered, time = ttr(trajectory(8.5), Thresholds(hold_s=1.5))
    assert recovered and time == 8.5


def test_exactly_the_hold_time_counts():
    recovered, time = ttr(trajectory(8.0))
    assert recovered and time == 8.0


def test_inside_from_the_start():
    recovered, time = ttr(trajectory(-1.0))
    assert recovered
    assert time == 0.0


def test_never_inside():
    recovered, time = ttr(trajectory(20.0))
    assert not recovered and math.isnan(time)


@pytest.mark.parametrize("key,bad,good", [
    ("lateral_error", 0.51, 0.5),
    ("lateral_error", -0.51, -0.5),
    ("heading_error", math.radians(2.05), math.radians(1.95)),
    ("heading_error", -math.radians(2.05), -math.radians(1.95)),
    ("heading_error", 1.0, 0.03),  # 1 rad is far outside 2 degrees
    ("wz", 0.051, 0.05),
    ("wz", -0.051, -0.049),
])
def test_each_threshold_breaks_recovery_on_its_own(key, bad, good):
    tr = trajectory(3.0)
    tr[key][-50:] = good
    recovered, time = ttr(tr)
    assert recovered and time == 3.0
    tr[key][-50:] = bad
    recovered, time = ttr(tr)
    assert not recovered and math.isnan(time)


def test_thresholds_are_configurable():
    tr = trajectory(3.0)
    tr["lateral_error"][-50:] = 0.7
    assert not ttr(tr)[0]
    assert ttr(tr, Thresholds(lateral_error_m=0.8))[0]
    tr = trajectory(3.0)
    tr["heading_error"][-50:] = math.radians(3.0)
    assert not ttr(tr)[0]
    assert ttr(tr, Thresholds(heading_error_deg=4.0))[0]
    tr = trajectory(3.0)
    tr["wz"][-50:] = 0.08
    assert not ttr(tr)[0]
    assert ttr(tr, Thresholds(yaw_rate_rad_s=0.1))[0]


def full_run(t: np.ndarray) -> dict[str, np.ndarray]:
    n = len(t)
    tr = trajectory(3.0, t=t)
    tr["vx"] = np.linspace(30.0, 25.0, n)
    tr["vy"] = np.linspace(-3.0, 1.0, n)
    tr["steer"] = np.zeros(n)
    tr["force"] = np.full(n, 441.0)
    return tr


def metrics_of(tr: dict[str, np.ndarray], thresholds: Thresholds = DEFAULT):
    return recovery_metrics(tr["t"], tr["vx"], tr["vy"], tr["wz"], tr["steer"], tr["force"],
                            tr["lateral_error"], tr["heading_error"], thresholds)


def test_peaks():
    t = np.array([0.0, 0.5, 1.0, 2.0, 4.0])
    tr = {
        "t": t,
        "vx": np.array([30.0, 20.0, 2.0, 3.0, 10.0]),
        "vy": np.array([5.0, -20.0, 1.5, 0.0, 0.0]),
        "wz": np.array([0.1, -0.7, 0.2, 0.0, 0.0]),
        "steer": np.array([0.0, 0.1, -0.2, -0.1, 0.3]),
        "force": np.array([441.0, -1500.0, 900.0, 0.0, 441.0]),
        "lateral_error": np.array([0.0, 2.0, -3.5, 0.1, 0.2]),
        "heading_error": np.array([0.0, 0.1, -0.4, 0.0, 0.01]),
    }
    m = metrics_of(tr)
    assert m["peak_lateral_deviation_m"] == 3.5
    assert m["final_lateral_error_m"] == 0.2
    assert m["final_heading_error_rad"] == 0.01
    assert m["peak_yaw_rate_rad_s"] == 0.7
    assert m["peak_sideslip_rad"] == pytest.approx(abs(math.atan2(-20.0, 20.0)), rel=1e-15)
    assert m["min_speed_mps"] == pytest.approx(2.5, rel=1e-15)  # hypot(2, 1.5)
    assert m["max_steer_rad"] == 0.3
    # |diff(steer)/diff(t)| = 0.2, 0.6, 0.1, 0.2: the largest is over the 0.5 s step
    assert m["max_steer_rate_rad_s"] == pytest.approx(0.6, rel=1e-12)
    assert m["max_tractive_force_n"] == 1500.0


def test_sideslip_uses_atan2_not_atan():
    # Moving backwards and sideways: atan2 gives 3π/4, vy/vx alone would give π/4.
    t = np.array([0.0, 1.0, 2.0])
    tr = full_run(t)
    tr["vx"] = np.array([10.0, -1.0, 10.0])
    tr["vy"] = np.array([0.0, 1.0, 0.0])
    assert metrics_of(tr)["peak_sideslip_rad"] == pytest.approx(3 * math.pi / 4, rel=1e-15)


def test_peak_lateral_deviation_counts_the_right_side():
    tr = full_run(T)
    tr["lateral_error"] = np.where(T < 3.0, -0.9, 0.2)
    tr["lateral_error"][10] = -1.7
    m = metrics_of(tr)
    assert m["peak_lateral_deviation_m"] == 1.7
    assert m["final_lateral_error_m"] == 0.2


def test_batch_is_the_same_as_row_by_row():
    rows = []
    for k, inside_from in enumerate((3.0, 8.5, -1.0, 5.0)):
        tr = full_run(T)
        tr.update(trajectory(inside_from))
        tr["vy"] = tr["vy"] * (k + 1)
        tr["steer"] = 0.01 * k * np.sin(T)
        tr["force"] = tr["force"] + 100.0 * k
        rows.append(tr)
    rows[1]["lateral_error"][-1] = 0.9  # and one that leaves at the end
    batch = {key: np.stack([r[key] for r in rows]) for key in rows[0]}
    batch["t"] = np.broadcast_to(T, batch["vx"].shape)
    together = metrics_of(batch)
    for i, tr in enumerate(rows):
        alone = metrics_of(tr)
        for key, value in alone.items():
            assert together[key].shape == (len(rows),), key
            np.testing.assert_array_equal(together[key][i], value, err_msg=f"{key} run {i}")
    np.testing.assert_array_equal(together["recovered"], [True, False, True, True])
    np.testing.assert_array_equal(together["time_to_recovery_s"], [3.0, np.nan, 0.0, 5.0])


def test_a_single_sample_run():
    t = np.array([0.0])
    tr = full_run(t)
    m = metrics_of(tr)
    assert m["max_steer_rate_rad_s"] == 0.0
    assert not m["recovered"]


def test_as_record_gives_plain_python_values():
    record = as_record(metrics_of(full_run(T)))
    assert record["recovered"] is True
    assert type(record["time_to_recovery_s"]) is float and record["time_to_recovery_s"] == 3.0
    for key, value in record.items():
        assert type(value) in (bool, float), key
    assert type(record["peak_lateral_deviation_m"]) is float


def test_as_record_turns_nan_into_none():
    tr = full_run(T)
    tr["lateral_error"][-1] = 3.0
    record = as_record(metrics_of(tr))
    assert record["recovered"] is False
    assert record["time_to_recovery_s"] is None
    assert record["final_lateral_error_m"] == 3.0
    assert as_record({"a": np.float64("nan"), "b": np.int64(3), "c": np.bool_(False)}) == {
        "a": None, "b": 3, "c": False}
    assert type(as_record({"b": np.int64(3)})["b"]) is int


def test_held_s_is_how_long_the_thresholds_hold_at_the_end():
    assert metrics_of(full_run(T))["held_s"] == pytest.approx(7.0)
    tr = full_run(T)
    tr["lateral_error"][-1] = 3.0
    assert metrics_of(tr)["held_s"] == 0.0
    tr = full_run(T)
    tr["lateral_error"][899] = 3.0  # out at 8.99 s, inside for the last 1.00 s
    m = metrics_of(tr)
    assert not m["recovered"] and m["held_s"] == pytest.approx(1.0)


FINAL_INSIDE = (0.1, 0.001, 0.0)


def test_verdict_recovered_is_true_without_a_reason():
    assert verdict(True, 7.0, 10.0, DEFAULT, FINAL_INSIDE) == (True, None)


def test_verdict_is_null_where_the_window_cannot_show_the_hold():
    # Shorter than hold_s: no run in it can be recovered.
    recovered, why = verdict(False, 1.5, 1.5, DEFAULT, FINAL_INSIDE)
    assert recovered is None and "shorter than hold_s (2 s)" in why
    # Inside the thresholds at the end, for less than hold_s.
    recovered, why = verdict(False, 1.38, 6.0, DEFAULT, FINAL_INSIDE)
    assert recovered is None and "for the last 1.38 s" in why
    # Struck again 0.5 s before the end, outside the thresholds after it.
    recovered, why = verdict(False, 0.0, 8.0, DEFAULT, (0.0, 0.04, 0.0), last_impact_s=7.5)
    assert recovered is None and "struck again at 7.50 s" in why and "0.50 s before" in why


def test_verdict_is_false_outside_the_thresholds_naming_them():
    recovered, why = verdict(False, 0.0, 8.0, DEFAULT, (-0.8, math.radians(2.5), 0.01),
                             last_impact_s=1.0)
    assert recovered is False
    assert "|e_y| 0.8 m > 0.5" in why and "|e_psi| 2.5 deg > 2" in why and "yaw" not in why


def test_plain_gives_python_values_and_no_subnormals():
    record = plain({"vx0_mps": 2e-323, "a": np.float64(-4e-320), "b": [np.int64(3), (1.5,)],
                    "c": {"d": np.bool_(True), "e": 1e-300}, "f": None, "g": "ok"})
    assert record == {"vx0_mps": 0.0, "a": 0.0, "b": [3, [1.5]], "c": {"d": True, "e": 1e-300},
                      "f": None, "g": "ok"}
    assert type(record["a"]) is float and type(record["c"]["d"]) is bool
