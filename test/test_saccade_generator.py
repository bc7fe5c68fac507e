"""saccade_generator as a separate process through the installed executable (as `ros2 run`
would start it): it follows a /clock published here and publishes its profile's activations.
The node itself is not needed: the test plays its clock. Skips locally / fails in CI when
install/ is missing (like test_packaging.py)."""
import os
import re
import signal
import subprocess
import time

import numpy as np
import pytest

from eye_orbit_core.saccade import SaccadePlanner
from eye_orbit_core.simulation import Simulation

from conftest import INSTALLED, require_installed, ros_test_node

EXE = INSTALLED / "saccade_generator"
DOMAIN = 160 + os.getpid() % 19
DT = 0.001


def _require_exe():
    require_installed(EXE)


@pytest.fixture(scope="module")
def ros():
    yield from ros_test_node("saccade_generator_test", DOMAIN)


def _run(ros, params, t_end, timeout=300):
    """Start the generator, play /clock from 0 to t_end in 1 ms ticks once it listens, and
    return [(clock time of the tick, activations)] it published, and its exit code and output."""
    rclpy, ctx, node = ros
    from builtin_interfaces.msg import Time
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64MultiArray
    got, state = [], {"t": None}
    clock_pub = node.create_publisher(Clock, "/clock", QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
    sub = node.create_subscription(Float64MultiArray, "/gen_test/activations",
                                   lambda m: got.append((state["t"], list(m.data))),
                                   QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN))
    cmd = [str(EXE), "--ros-args", "-p", "topic:=/gen_test/activations"] + [a for p in params for a in ("-p", p)]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    end = time.monotonic() + timeout
    try:
        while proc.poll() is None and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.002)
            listening = clock_pub.get_subscription_count() > 0 and node.count_publishers("/gen_test/activations") > 0
            if not listening or (state["t"] is not None and state["t"] >= t_end):
                continue
            n_before = len(got)
            state["t"] = 0.0 if state["t"] is None else round(state["t"] + DT, 6)
            sec = int(state["t"])
            clock_pub.publish(Clock(clock=Time(sec=sec, nanosec=int(round((state["t"] - sec) * 1e9)))))
            wait = time.monotonic() + 0.5  # one tick at a time: wait for its answer
            while len(got) == n_before and time.monotonic() < wait:
                ex.spin_once(timeout_sec=0.002)
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        ex.remove_node(node)
        node.destroy_subscription(sub)
        node.destroy_publisher(clock_pub)
    return got, proc.returncode, out + err


def test_paper_ramp_follows_the_clock(ros):
    _require_exe()
    got, code, text = _run(ros, ["mode:=paper_ramp", "start_delay:=0.01"], t_end=0.2)
    assert code == 0, text
    assert "Traceback" not in text
    t = np.array([g[0] for g in got])
    mr = np.array([g[1][1] for g in got])  # muscle order LR, MR, SR, IR
    assert len(got) >= 120  # it stops 0.1 s after the ramp's end
    # MR: at rest until 10 ms, then the paper's increment (+0.3871) over 20 ms (times from the first tick)
    a0 = Simulation("coarse", "calibrated").rest_activations["MR"]
    expect = np.interp(t - t[0], [0.0, 0.01, 0.03, 1.0], [a0, a0, a0 + 0.3871, a0 + 0.3871])
    assert np.max(np.abs(mr - expect)) < 1e-9, np.c_[t, mr, expect][:40]
    assert "sequence finished" in text
    # progress while the sequence plays: the clock's position in it, with the fraction and an ETA
    assert re.search(r"sequence, simulated s: 0/[0-9.]+ \(0 %\), ETA unknown", text), text
    assert re.search(r"sequence, simulated s: ([0-9.]+)/\1 \(100 %\), ETA 0 s", text), text


def test_pulse_step_is_the_planners_profile(ros):
    """Without the dynamic search the profile is the planner's rule: an MR burst with the LR
    silenced, then the static step that holds 4 deg; the published values are the core's."""
    _require_exe()
    got, code, text = _run(ros, ["targets_deg:=[-4.0]", "search:=false", "start_delay:=0.005"], t_end=0.15)
    assert code == 0, text
    sim = Simulation("coarse", "calibrated")
    expected = SaccadePlanner(sim, search=False).plan(4.0, "right", t0=0.005)
    t0 = got[0][0]
    for t, values in got:
        want = expected(t - t0)
        assert np.allclose(values, [want[m] for m in sim.muscles], atol=1e-6), (t, values, want)
    peak = max(got, key=lambda g: g[1][1])
    assert peak[1][1] == pytest.approx(expected.info["pulse_activation"]) and peak[1][0] == 0.0  # burst, inhibition
    assert peak[1][1] > expected(1.0)["MR"]  # the pulse exceeds the step
