"""Activation profiles and saccade metrics, without FE: closed forms and invariants."""
import numpy as np
import pytest

from eye_orbit_core import movements
from eye_orbit_core.saccade import (EDGE, ActivationProfile, PulseStep, agonist_antagonist,
                                    main_sequence_duration, paper_ramp)


def test_pulse_step_levels_and_continuity():
    s = PulseStep(0.2, t0=0.01, pulse=0.9, t1=0.04, step=0.5, tau=0.01)
    assert s(0.0) == pytest.approx(0.2)
    assert s(0.01 + EDGE) == pytest.approx(0.9)
    assert s(0.039) == pytest.approx(0.9)
    assert s(0.04) == pytest.approx(0.9)               # the slide starts at the pulse level
    assert s(0.05) == pytest.approx(0.5 + 0.4 * np.exp(-1.0))
    assert s(1.0) == pytest.approx(0.5, abs=1e-12)
    t = np.linspace(0, 0.2, 20001)
    a = np.array([s(x) for x in t])
    assert np.max(np.abs(np.diff(a))) < 0.01           # no jumps anywhere (step 1e-5 s)
    assert abs(s(s.settled()) - 0.5) <= 1.0001e-4


def test_pulse_step_without_slide_is_smooth():
    s = PulseStep(0.3, t0=0.0, pulse=0.0, t1=0.02, step=0.35, tau=0.0)   # an inhibited antagonist
    assert s(0.01) == 0.0
    assert s(0.02 + 0.5 * EDGE) == pytest.approx(0.175)
    assert s(0.02 + EDGE) == pytest.approx(0.35)


def test_profile_round_trips_through_json_data():
    p = ActivationProfile({"MR": PulseStep(0.2, 0.0, 0.8, 0.03, 0.4, 0.01), "LR": PulseStep(0.3)},
                          {"kind": "test"})
    q = ActivationProfile.from_dict(p.to_dict())
    for t in (0.0, 0.001, 0.02, 0.035, 0.2):
        assert q(t) == p(t)
    assert q.end == p.end


def test_paper_ramp():
    p = paper_ramp({"LR": 0.3, "MR": 0.2, "SR": 0.25, "IR": 0.25}, t0=0.005)
    assert p(0.0)["MR"] == pytest.approx(0.1129)
    assert p(0.015)["MR"] == pytest.approx(0.1129 + 0.5 * (0.5 - 0.1129))
    assert p(0.1)["MR"] == pytest.approx(0.5)
    assert p(0.1)["LR"] == 0.3
    assert p.end == pytest.approx(0.025)


def test_agonists_follow_the_orbit_frame():
    # +yaw is to the subject's left; the LR of the left eye abducts it to the left
    assert agonist_antagonist("left", "left") == ("LR", "MR")
    assert agonist_antagonist("right", "left") == ("MR", "LR")
    assert agonist_antagonist("left", "right") == ("MR", "LR")
    assert agonist_antagonist("up") == ("SR", "IR")
    with pytest.raises(ValueError, match="direction"):
        agonist_antagonist("forward")


def test_main_sequence_duration_is_carpenters_line_in_seconds():
    """reference_values.yaml main_sequence_shape: about 2.2 ms/deg x A + 21 ms; element-wise
    on arrays (the main-sequence plot passes its amplitude axis)."""
    a = np.array([5.0, 10.0, 14.0, 30.0])
    assert np.allclose(main_sequence_duration(a), (2.2 * a + 21.0) * 1e-3, rtol=1e-12)


def test_movement_metrics_of_a_minimum_jerk_saccade():
    """A minimum-jerk movement of amplitude A over T has peak speed 1.875 A / T."""
    t = np.arange(0.0, 0.3, 1e-4)
    A, T = np.radians(14.0), 0.05
    x = np.clip((t - 0.1) / T, 0, 1)
    yaw = -A * (10 * x ** 3 - 15 * x ** 4 + 6 * x ** 5)
    los = movements.line_of_sight_from_fick(np.stack([yaw, 0 * yaw], 1))
    force = {"MR": 0.1 + 0.3 * np.exp(-((t - 0.12) / 0.01) ** 2)}
    (m,) = movements.detect(t, los, forces=force)
    assert m["direction"] == "right"
    assert m["peak_velocity_deg_s"] == pytest.approx(1.875 * 14.0 / T, rel=1e-3)
    # 5 % of peak speed is reached at x where 30 x^2 (1 - x)^2 = 0.05 * 1.875: x = 0.0592
    assert m["duration_ms"] == pytest.approx(50.0 * (1 - 2 * 0.0592), abs=0.2)
    assert 13.5 < m["amplitude_deg"] < 14.0
    assert m["peak_force_N"]["MR"] == pytest.approx(0.4, abs=1e-3)
    # symmetric profile: the peak halfway between onset and offset
    assert m["acceleration_fraction"] == pytest.approx(0.5, abs=0.01)


def test_acceleration_fraction_of_a_skewed_profile():
    """Speed rising over 10 ms and falling over 30 ms (piecewise linear): the peak at a quarter
    of the movement, onset and offset at 5 % of it."""
    t = np.arange(0.0, 0.2, 1e-4)
    v = np.interp(t, [0.05, 0.06, 0.09], [0.0, 1.0, 0.0])  # rad/s, shape only
    yaw = np.cumsum(v) * 1e-4 * 10.0
    (m,) = movements.detect(t, movements.line_of_sight_from_fick(np.stack([yaw, 0 * yaw], 1)))
    assert m["acceleration_fraction"] == pytest.approx(0.25, abs=0.01)


def test_two_movements_are_two():
    t = np.arange(0.0, 0.6, 1e-3)
    yaw = np.radians(10) * (np.clip((t - 0.1) / 0.04, 0, 1) - np.clip((t - 0.4) / 0.04, 0, 1))
    moves = movements.detect(t, movements.line_of_sight_from_fick(np.stack([yaw, 0 * yaw], 1)))
    assert [m["direction"] for m in moves] == ["left", "right"]
    assert all(abs(m["amplitude_deg"] - 10) < 0.5 for m in moves)


def test_no_movement_in_drift():
    t = np.arange(0.0, 1.0, 1e-3)
    yaw = np.radians(5.0) * t  # 5 deg/s drift
    assert movements.detect(t, movements.line_of_sight_from_fick(np.stack([yaw, 0 * yaw], 1))) == []


def _saccade_then(t, back_deg, tau=0.1, t_end=0.1):
    """A 10 deg saccade to the left over 40 ms ending at t_end, then an exponential drift back."""
    yaw = 10.0 * np.clip((t - (t_end - 0.04)) / 0.04, 0, 1) - back_deg * (1 - np.exp(-np.clip(t - t_end, 0, None) / tau))
    return movements.line_of_sight_from_fick(np.stack([np.radians(yaw), 0 * yaw], 1))


def test_post_saccadic_drift_is_the_largest_excursion_in_the_window():
    t = np.arange(0.0, 0.6, 1e-3)
    drift, covered = movements.drift(t, _saccade_then(t, 0.8), 0.1)
    assert covered == pytest.approx(0.3)
    assert drift == pytest.approx(0.8 * (1 - np.exp(-3.0)), rel=1e-6)
    # a series that ends 0.2 s after the offset covers only that much
    t = np.arange(0.0, 0.3005, 1e-3)
    drift, covered = movements.drift(t, _saccade_then(t, 0.8), 0.1)
    assert covered == pytest.approx(0.2) and drift == pytest.approx(0.8 * (1 - np.exp(-2.0)), rel=1e-6)
    assert movements.drift(t, _saccade_then(t, 0.0), 0.1)[0] == pytest.approx(0.0, abs=1e-9)
