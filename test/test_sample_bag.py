"""The shipped sample bag (bags/saccade_10deg_right_coarse.mcap): a run of `make demo
ARGS=--backend=fe` (eye_dynamics on the coarse FE model, calibrated set, driven by
saccade_generator). Docs use it; these tests keep it readable and meaningful.

Both bags were recorded on one machine (an AMD EPYC), where replaying them reproduced their gaze
exactly (0 rad). On another processor the same core rounds differently (BLAS, CHOLMOD, numba's
parallel sums), so these tests assert what holds on any machine: the analysis against the
documented figures, and the replay of the short seed bag within `eye-orbit replay`'s tolerance.
Bit-identity is asserted where recording and replay share a machine: test_offline.py and
test_demo.py replay bags recorded in the same session (docs/testing.md).
"""
from pathlib import Path

import numpy as np
import pytest

from eye_orbit_ros.mcap_log import read_bag
from eye_orbit_core.analysis import analyze
from eye_orbit_core.replay import replay

BAG = Path(__file__).resolve().parents[1] / "bags" / "saccade_10deg_right_coarse.mcap"
TOPICS = ["/eye_dynamics/joint_states", "/eye_dynamics/gaze", "/eye_dynamics/gaze_direction",
          "/eye_dynamics/muscle_states", "/eye_dynamics/muscle_forces", "/clock", "/diagnostics",
          "/eye_dynamics/activations"]


@pytest.fixture(scope="module")
def bag():
    return read_bag(BAG)


def test_complete_with_every_topic_and_metadata(bag):
    assert not bag.truncated, bag.message
    for topic in TOPICS:
        assert bag.topics.get(topic), f"{topic} missing from the sample bag"
    md = bag.eye_orbit()
    assert md["model"] == "coarse" and md["parameter_set"] == "calibrated"
    assert float(md["dt"]) == pytest.approx(1e-3)
    # every state topic once per step (output_rate_hz 1000), from t = 0
    n = len(bag.topics["/eye_dynamics/gaze"])
    assert n == len(bag.topics["/eye_dynamics/joint_states"]) == len(bag.topics["/eye_dynamics/muscle_forces"])
    times = [t for t, _ in bag.topics["/eye_dynamics/gaze"]]
    assert times[0] == 0 and np.all(np.diff(times) > 0)


def test_values_are_finite_and_consistent(bag):
    for _, m in bag.topics["/eye_dynamics/joint_states"]:
        assert len(m.position) == len(m.velocity) == len(m.effort) == 3
        assert np.all(np.isfinite(m.position)) and np.all(np.isfinite(m.effort))
    for (_, q), (_, d) in zip(bag.topics["/eye_dynamics/gaze"], bag.topics["/eye_dynamics/gaze_direction"]):
        x, y, z, w = q.quaternion.x, q.quaternion.y, q.quaternion.z, q.quaternion.w
        assert x * x + y * y + z * z + w * w == pytest.approx(1.0, abs=1e-9)
        # the line of sight is the rotated x axis
        los = [1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)]
        assert np.allclose(los, [d.vector.x, d.vector.y, d.vector.z], atol=1e-9)


def test_analysis_finds_the_saccade(bag, tmp_path):
    summary = analyze(BAG, tmp_path, log=lambda s: None)
    moves = summary["movements"]
    assert len(moves) == 1
    m = moves[0]
    assert m["direction"] == "right"           # toward the nose of the left eye: the MR's action
    assert 9.0 < m["amplitude_deg"] < 11.0     # requested 10 deg (within 1 deg, docs/validation.md)
    assert m["peak_force_N"]["MR"] > m["peak_force_N"]["LR"]
    assert (tmp_path / "summary.json").is_file() and (tmp_path / "gaze_angles.png").is_file()


def test_seed_sample_is_the_papers_ramp(tmp_path):
    """bags/saccade_paper_ramp_seed_coarse.mcap (`make demo ARGS="--backend=fe --parameter-set seed --mode
    paper_ramp"`): the paper's MR ramp increment on the seed set, a saccade toward the nose
    that is far faster than a human one (docs/validation.md)."""
    seed_bag = BAG.parent / "saccade_paper_ramp_seed_coarse.mcap"
    b = read_bag(seed_bag)
    assert not b.truncated and b.eye_orbit()["parameter_set"] == "seed"
    (m,) = analyze(seed_bag, tmp_path, log=lambda s: None)["movements"]
    assert m["direction"] == "right"
    assert 15.0 < m["amplitude_deg"] < 17.0 and m["duration_ms"] < 25.0


@pytest.mark.slow
def test_seed_sample_replays_within_the_replay_tolerance_on_any_machine():
    """173 steps (recorded 2026-12-23 on an AMD EPYC, where it replays at 0 rad). An earlier
    recording replayed on an Intel Xeon at 1.5e-13 rad (largest at t = 0.127 s, rms 5.6e-14);
    `eye-orbit replay`'s tolerance, 1e-9 rad, is four orders above that."""
    r = replay(BAG.parent / "saccade_paper_ramp_seed_coarse.mcap", log=lambda s: None)
    assert r["samples"] == 174 and r["commands_applied"] > 0, r
    assert r["tolerance_rad"] == 1e-9 and r["passed"], r
