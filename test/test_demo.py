"""The README's run command end to end on the FE model: `make demo ARGS=--backend=fe`
(eye_orbit_ros/demo.py: saccade_generator and eye_dynamics as separate processes through the
installed executables, the planner's 10 deg saccade toward the nose on the calibrated set, the
bag analysed); it is the command that recorded bags/saccade_10deg_right_coarse.mcap (docs/validation.md: 9.91 deg
right in 74 ms at 382 deg/s).

What the demo must do: leave one complete bag, analyse it into one saccade toward the nose
that lands where the shipped recording landed, and the bag must replay through the core to
exactly its logged gaze (0 rad: recorded and replayed on this machine, in this session).
Machine speed (the real-time factor reached) is not asserted.

Not the seed set's ramp: on the coarse mesh its outcome turns on when single commands reach
the node (one command a step early moved the landing by 0.7 deg and the MR's peak from 0.51
to 0.76 N, and two runs crushed the contact layer at 72-82 ms), which the node, stepping as
fast as it can behind real time, does not control (docs/ros.md)."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import INSTALLED, require_installed
from eye_orbit_core.analysis import analyze
from eye_orbit_core.replay import replay
from eye_orbit_ros.mcap_log import read_bag

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "bags" / "saccade_10deg_right_coarse.mcap"
# a command can reach the node a step earlier or later than in the shipped recording (DDS
# delivery against the node's stepping), which moves the landing by far less than this
LANDING_TOLERANCE_DEG = 0.5

pytestmark = [pytest.mark.slow, pytest.mark.ros]


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory, warm_rest_cache):
    require_installed(INSTALLED / "eye_dynamics")
    warm_rest_cache("coarse", "calibrated")  # the processes read the rest; the demo's time-out is for the run
    out = tmp_path_factory.mktemp("demo")
    p = subprocess.run([sys.executable, "-m", "eye_orbit_ros.demo", "--backend", "fe", "--out", str(out),
                        "--timeout", "1500"],
                       capture_output=True, text=True, timeout=1800, cwd=ROOT)
    text = p.stdout + p.stderr
    assert p.returncode == 0, text[-3000:]
    bags = list(out.glob("*.mcap"))
    assert len(bags) == 1, f"expected one bag in {out}, found {bags}\n{text[-3000:]}"
    return bags[0], out / bags[0].stem, text


def test_demo_leaves_a_complete_bag_of_its_run(demo_run):
    bag_path, _, text = demo_run
    assert "Traceback" not in text, text[-3000:]
    assert "=== eye-orbit demo summary ===" in text, text[-3000:]
    summary = text[text.index("=== eye-orbit demo summary ==="):]
    assert "saccade 1:" in summary and "saccade 2:" not in summary, summary
    bag = read_bag(bag_path)
    assert not bag.truncated, bag.message
    md = bag.eye_orbit()
    assert (md["model"], md["parameter_set"]) == ("coarse", "calibrated")
    for topic in ("/eye_dynamics/gaze", "/eye_dynamics/joint_states", "/eye_dynamics/activations"):
        assert bag.topics.get(topic), f"{topic} missing from the demo's bag"


def test_demo_analysis_finds_the_saccade_and_its_landing(demo_run):
    _, analysis, _ = demo_run
    summary = json.loads((analysis / "summary.json").read_text())
    assert (analysis / "gaze_angles.png").is_file()
    assert len(summary["movements"]) == 1, summary["movements"]
    (m,) = summary["movements"]
    (ref,) = analyze(SHIPPED, analysis.parent / "shipped", log=lambda s: None)["movements"]
    assert m["direction"] == "right"  # toward the nose of the left eye: the MR pulls
    assert m["peak_force_N"]["MR"] > m["peak_force_N"]["LR"]
    assert abs(m["end_yaw_pitch_deg"][0] - ref["end_yaw_pitch_deg"][0]) < LANDING_TOLERANCE_DEG, (m, ref)
    assert abs(m["amplitude_deg"] - ref["amplitude_deg"]) < LANDING_TOLERANCE_DEG, (m, ref)


def test_demo_bag_replays_to_its_logged_gaze_exactly(demo_run):
    """Replay on the machine that recorded the bag reproduces it bit for bit."""
    bag_path, _, _ = demo_run
    r = replay(bag_path, tolerance=0.0, log=lambda s: None)
    assert r["samples"] > 100 and r["commands_applied"] > 0, r
    assert r["max_difference_rad"] == 0.0, r
