"""saccade_generator as a separate process through the installed executable (as `ros2 run`
would start it): it follows a /clock published here and publishes its profile's activations.
The node itself is not needed: the test plays its clock. Skips locally / fails in CI when
install/ is missing (like test_packaging.py)."""
import os
import re
import signal
import subprocess
import time
from contextlib import contextmanager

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
    cmd = [str(EXE), "--ros-args", "-p", "topic:=/gen_test/activations", "-p", "backend:=fe"] + [
        a for p in params for a in ("-p", p)]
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


def test_live_target_through_the_process(ros):
    """The installed generator in mode live on the FE model (search off, 2 deg): this test plays
    the node's side (/clock and ~/joint_states at primary) and sends one gaze target; the
    generator holds rest, then publishes the planner's pulse-step for 2 deg right from the first
    tick after planning, and logs how long after the target its first activation went out."""
    _require_exe()
    rclpy, ctx, node = ros
    from builtin_interfaces.msg import Time
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from geometry_msgs.msg import Vector3Stamped
    from eye_orbit_core.saccade import BURST_GAIN, BURST_SCALE_DEG, main_sequence_duration
    got, t = [], None
    reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    clock_pub = node.create_publisher(Clock, "/clock", QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
    js_pub = node.create_publisher(JointState, "/gen_test/joint_states", reliable)
    target_pub = node.create_publisher(Vector3Stamped, "/saccade_generator/gaze_target", reliable)
    sub = node.create_subscription(Float64MultiArray, "/gen_test/activations", lambda m: got.append((t, list(m.data))),
                                   reliable)
    cmd = [str(EXE), "--ros-args", "-p", "topic:=/gen_test/activations", "-p", "joint_states_topic:=/gen_test/joint_states",
           "-p", "mode:=live", "-p", "backend:=fe", "-p", "search:=false"]
    proc = subprocess.Popen(cmd, env=dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN)), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    sent, onset, end = None, None, time.monotonic() + 900
    try:
        while proc.poll() is None and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.002)
            if not (clock_pub.get_subscription_count() and js_pub.get_subscription_count()
                    and target_pub.get_subscription_count() and node.count_publishers("/gen_test/activations")):
                continue
            t = 0.0 if t is None else round(t + DT, 6)
            js = JointState(name=["left_eye_yaw", "left_eye_pitch", "left_eye_roll"], position=[0.0, 0.0, 0.0])
            js_pub.publish(js)
            n = len(got)
            clock_pub.publish(Clock(clock=Time(sec=int(t), nanosec=int(round((t - int(t)) * 1e9)))))
            wait = time.monotonic() + 0.5  # one tick at a time: wait for its answer
            while len(got) == n and time.monotonic() < wait:
                ex.spin_once(timeout_sec=0.002)
            if sent is None and t >= 0.01:
                v = Vector3Stamped()
                v.vector.x, v.vector.y = np.cos(np.radians(-2.0)), np.sin(np.radians(-2.0))
                target_pub.publish(v)
                sent = t
            if onset is None and got and got[-1][1] != got[0][1]:
                onset = got[-1][0]
            if sent is not None and onset is None:
                time.sleep(0.01)  # while it plans: ticks now and then
            if onset is not None and t > onset + 0.3:
                break
        proc.send_signal(signal.SIGINT)
        text = proc.communicate(timeout=30)[0]
    finally:
        ex.remove_node(node)
        for x in (sub,):
            node.destroy_subscription(x)
        for x in (clock_pub, js_pub, target_pub):
            node.destroy_publisher(x)
    assert onset is not None, text
    assert proc.returncode == 0 and "Traceback" not in text, text
    rest = got[0][1]
    assert all(a == rest for tt, a in got if tt < onset - 1.5 * DT), text  # held rest until the saccade
    after = [(tt, a) for tt, a in got if tt >= onset - DT]
    lr, mr = np.array([a[0] for _, a in after]), np.array([a[1] for _, a in after])
    pulse, step = mr.max(), mr[-1]
    assert lr.min() == 0.0 and lr[-1] < rest[0] and step > rest[1]  # LR silenced, then lower; MR steps up
    assert pulse - step == pytest.approx(BURST_GAIN * (1 - np.exp(-2.0 / BURST_SCALE_DEG)), abs=5e-4)
    t_pulse_end = max(tt for tt, a in after if a[1] == pulse)
    assert t_pulse_end - onset == pytest.approx(0.6 * main_sequence_duration(2.0), abs=2.5 * DT)
    m = re.search(r"first activation published ([0-9.]+) s after the target arrived \(planning ([0-9.]+) s\)", text)
    assert m, text
    print(f"live target 2 deg, FE planner, search off: first activation {m.group(1)} s after the target "
          f"(planning {m.group(2)} s)")


# ------------------------------------------------------------------ live targets, in this process
# The generator object on stand-ins for the Simulation and the planner (the ROS plumbing is under
# test here, not the FE planner: that is test_saccade_planner.py and the process test above), its
# callbacks called directly; published messages are kept by a stand-in publisher.

MUSCLES = ("LR", "MR", "SR", "IR")
REST = {"LR": 0.28, "MR": 0.24, "SR": 0.26, "IR": 0.23}
REACH_DEG = 30.0


class FakeSim:
    built = []

    def __init__(self, model, parameter_set, eye, backend=None, rom=None, progress=None):
        self.muscles, self.rest_activations, self.eye = list(MUSCLES), dict(REST), eye
        FakeSim.built.append(dict(model=model, parameter_set=parameter_set, eye=eye, backend=backend, rom=rom))


class FakePlanner:
    """The planner's interface: plan() gives a pulse-step of the direction's agonist and
    antagonist (others at rest), OutOfRange past REACH_DEG."""
    landing_tolerance_deg = 0.25
    max_trials = 6

    def __init__(self, sim, **settings):
        self.sim, self.progress, self.calls = sim, None, []

    def plan(self, amplitude_deg, direction, start_deg=0.0, t0=0.0):
        from eye_orbit_core.saccade import ActivationProfile, OutOfRange, PulseStep, agonist_antagonist
        self.calls.append((round(amplitude_deg, 6), direction, start_deg))
        sign = 1.0 if direction in ("left", "down") else -1.0
        if abs(start_deg + sign * amplitude_deg) > REACH_DEG:
            raise OutOfRange(f"the recti reach {REACH_DEG} deg", sign * REACH_DEG, direction in ("left", "right"))
        ag, ant = agonist_antagonist(direction, self.sim.eye)
        segs = {m: PulseStep(REST[m]) for m in MUSCLES}
        segs[ag] = PulseStep(REST[ag], t0, 0.9, t0 + 0.02, REST[ag] + 0.01 * amplitude_deg, 0.04)
        segs[ant] = PulseStep(REST[ant], t0, 0.0, t0 + 0.02, REST[ant] - 0.005 * amplitude_deg, 0.04)
        return ActivationProfile(segs, {"direction": direction, "amplitude_deg": amplitude_deg})


class Kept:
    def __init__(self):
        self.data = []

    def publish(self, msg):
        self.data.append(list(msg.data))


@contextmanager
def generators(sg, domain_id):
    """make(**parameters) -> a SaccadeGenerator of module sg (its stand-ins patched by the caller)
    in a context of its own, its publishers replaced by Kept; all destroyed on exit."""
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    made = []

    def make(**params):
        g = sg.SaccadeGenerator(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
        for eye in g.eyes:
            eye.pub = Kept()
        made.append(g)
        return g
    try:
        yield make
    finally:
        for g in made:
            g.stop()
            g.destroy_node()
        rclpy.shutdown(context=ctx)


@pytest.fixture
def generator(monkeypatch):
    """make(**parameters) -> a SaccadeGenerator on the stand-ins, its publishers replaced by Kept."""
    pytest.importorskip("rclpy")
    from eye_orbit_ros import saccade_generator as sg
    monkeypatch.setattr(sg, "Simulation", FakeSim)
    monkeypatch.setattr(sg, "SaccadePlanner", FakePlanner)
    FakeSim.built.clear()
    with generators(sg, DOMAIN + 1) as make:
        yield make


def joint_state(yaw_deg, pitch_deg, t):
    from sensor_msgs.msg import JointState
    msg = JointState(name=["left_eye_yaw", "left_eye_pitch", "left_eye_roll"],
                     position=[np.radians(yaw_deg), np.radians(pitch_deg), 0.0])
    msg.header.stamp.sec, msg.header.stamp.nanosec = int(t), int(round((t - int(t)) * 1e9))
    return msg


def target(yaw_deg, pitch_deg, frame=""):
    """The line of sight of Fick (yaw, pitch): (cos y cos p, sin y cos p, -sin p)."""
    from geometry_msgs.msg import Vector3Stamped
    y, p = np.radians(yaw_deg), np.radians(pitch_deg)
    msg = Vector3Stamped()
    msg.header.frame_id = frame
    msg.vector.x, msg.vector.y, msg.vector.z = np.cos(y) * np.cos(p), np.sin(y) * np.cos(p), -np.sin(p)
    return msg


def vector(x, y, z, frame=""):
    from geometry_msgs.msg import Vector3Stamped
    msg = Vector3Stamped()
    msg.header.frame_id = frame
    msg.vector.x, msg.vector.y, msg.vector.z = x, y, z
    return msg


def wait_planned(g, timeout=10.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        with g._cond:
            if g._ready is not None:
                return
        time.sleep(0.005)
    pytest.fail("the live target was not planned")


def wait_idle(g, timeout=10.0):
    """Until the worker has taken every target and finished with it (planned, dropped or refused)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        with g._cond:
            if g._pending is None and not g._busy:
                return
        time.sleep(0.005)
    pytest.fail("the worker did not finish")


def tick(g, t, eye=None):
    """One /clock tick (one eye) or one ~/joint_states stamp (several eyes) at t."""
    if g.by_clock:
        from builtin_interfaces.msg import Time
        from rosgraph_msgs.msg import Clock
        g._on_clock(Clock(clock=Time(sec=int(t), nanosec=int(round((t - int(t)) * 1e9)))))
    else:
        g._on_joint_states(eye, joint_state(*eye.position, t))


def test_gaze_target_angles_are_the_nodes_fick_angles():
    from eye_orbit_ros.saccade_generator import gaze_target_angles
    for yaw, pitch in [(0.0, 0.0), (-10.0, 0.0), (12.0, -7.5), (3.0, 20.0)]:
        assert np.allclose(gaze_target_angles(target(yaw, pitch).vector, "", ("left_orbit",)), (yaw, pitch))
    assert np.allclose(gaze_target_angles(vector(2.0, 0.0, 0.0).vector, "left_orbit", ("left_orbit",)), (0, 0))
    for v, frame, text in [((0.0, 0.0, 0.0), "", "zero vector"), ((np.nan, 0.0, 0.0), "", "not finite"),
                           ((1.0, np.inf, 0.0), "", "not finite"), ((-1.0, 0.1, 0.0), "", "not in front"),
                           ((0.0, 1.0, 0.0), "", "not in front"), ((1.0, 0.0, 0.0), "camera", "frame 'camera'")]:
        with pytest.raises(ValueError, match=text):
            gaze_target_angles(vector(*v).vector, frame, ("left_orbit",))


def test_live_target_plans_from_the_current_position_and_starts_at_the_next_tick(generator):
    g = generator(mode="live", backend="fe", rom="/some/rom.npz")
    assert FakeSim.built == [dict(model="coarse", parameter_set="calibrated", eye="left", backend="fe",
                                  rom="/some/rom.npz")]
    (eye,) = g.eyes
    g._on_joint_states(eye, joint_state(2.03, 0.0, 0.0))  # the eye holds 2 deg left
    for k in range(5):
        tick(g, 0.001 * k)
    assert eye.pub.data == [[REST[m] for m in MUSCLES]] * 5  # live mode: rest until a target comes
    g._on_target(target(-3.0, 0.0))
    wait_planned(g)
    assert eye.planner.calls == [(5.0, "right", 2.0)]  # from the measured position (0.1 deg), 5 deg right
    t_start = 0.006
    for k in range(6, 60):
        tick(g, 0.001 * k)
    planned = FakePlanner(FakeSim("coarse", "calibrated", "left")).plan(5.0, "right")
    for k, got in zip(range(6, 60), eye.pub.data[5:]):
        want = planned(0.001 * k - t_start)
        assert np.allclose(got, [want[m] for m in MUSCLES], atol=1e-12), (k, got, want)
    assert eye.pub.data[5] == [REST[m] for m in MUSCLES]  # the onset continues what was held
    assert len(g.latencies) == 1 and 0 < g.latencies[0] < 10
    # the next target starts from the landing, counted as the last target when within 0.25 deg of it
    g._on_joint_states(eye, joint_state(-2.9, 0.0, 0.06))
    g._on_target(target(-3.0, 4.0))  # down only: the vertical recti move, the horizontal ones hold
    wait_planned(g)
    assert eye.planner.calls[1:] == [(4.0, "down", 0.0)]
    held = eye.activations(0.061)  # what the first saccade's profile gives at the next tick, the onset
    tick(g, 0.061)
    for k in range(62, 100):
        tick(g, 0.001 * k)
    last = dict(zip(MUSCLES, eye.pub.data[-1]))
    assert last["LR"] == held["LR"] and last["MR"] == held["MR"]  # the horizontal hold is kept
    assert last["IR"] > REST["IR"] > last["SR"]  # looking down: IR up, SR down
    # a shift while the last one's activations still slide starts from them, not from the plan's
    # base (what holding the start would take), so the onset does not jump
    g._on_joint_states(eye, joint_state(-3.1, 4.05, 0.1))
    g._on_target(target(2.0, 4.0))
    wait_planned(g)
    assert eye.planner.calls[2:] == [(5.0, "left", -3.0)]
    held = eye.activations(0.1)
    assert held["MR"] != pytest.approx(REST["MR"], abs=1e-3)  # the plan's base would be a jump
    tick(g, 0.1)
    assert eye.pub.data[-1] == [held[m] for m in MUSCLES]
    tick(g, 0.105)
    assert eye.pub.data[-1][0] == pytest.approx(0.9) and eye.pub.data[-1][1] == 0.0  # LR burst, MR silent


def test_oblique_target_superposes_the_two_axes(generator):
    g = generator(mode="live", backend="fe")
    (eye,) = g.eyes
    g._on_joint_states(eye, joint_state(0.0, 0.0, 0.0))
    tick(g, 0.0)
    g._on_target(target(6.0, -4.0))  # left and up
    wait_planned(g)
    assert eye.planner.calls == [(6.0, "left", 0.0), (4.0, "up", 0.0)]
    for k in range(1, 40):
        tick(g, 0.001 * k)
    pulse = dict(zip(MUSCLES, eye.pub.data[10]))  # 9 ms after the onset: in the pulse
    assert pulse["LR"] == pytest.approx(0.9) and pulse["MR"] == 0.0  # left eye, gaze left: LR agonist
    assert pulse["SR"] == pytest.approx(0.9) and pulse["IR"] == 0.0  # up: SR agonist


def test_bad_live_targets_are_errors_and_the_generator_keeps_going(generator, capfd):
    g = generator(mode="live", backend="fe")
    (eye,) = g.eyes
    g._on_target(target(-3.0, 0.0))  # no joint_states yet
    g._on_joint_states(eye, joint_state(0.0, 0.0, 0.0))
    tick(g, 0.0)
    for bad in (vector(0.0, 0.0, 0.0), vector(np.nan, 0.0, 0.0), vector(-1.0, 0.0, 0.0),
                vector(1.0, 0.0, 0.0, frame="camera")):
        g._on_target(bad)
    wait_idle(g)
    assert eye.planner.calls == []
    for k in range(1, 5):
        tick(g, 0.001 * k)
    assert eye.pub.data == [[REST[m] for m in MUSCLES]] * 5 and eye.live == []  # held, nothing started
    g._on_target(target(-3.0, 0.0))
    wait_planned(g)
    tick(g, 0.005)
    tick(g, 0.010)
    assert eye.pub.data[-1][1] > REST["MR"] and eye.pub.data[-1][0] == 0.0  # a saccade right started
    err = capfd.readouterr().err
    for text in ["no joint_states from the left eye yet", "is the zero vector", "is not finite",
                 "is not in front of the eye", "in frame 'camera'", "first activation published"]:
        assert text in err, (text, err)
    assert err.count("[ERROR]") == 5, err


def test_a_target_out_of_reach_is_clipped_to_the_reach(generator, capfd):
    """ros_interface.md: targets outside the model's reach are clipped to it with a warning."""
    g = generator(mode="live", backend="fe")
    (eye,) = g.eyes
    g._on_joint_states(eye, joint_state(0.0, 0.0, 0.0))
    tick(g, 0.0)
    g._on_target(target(-40.0, 0.0))  # beyond the recti's reach (30 deg): the planner says OutOfRange
    wait_planned(g)
    from eye_orbit_ros.saccade_generator import CLIP_INSIDE
    reach = round(CLIP_INSIDE * REACH_DEG, 4)
    assert eye.planner.calls == [(40.0, "right", 0.0), (reach, "right", 0.0)]
    tick(g, 0.001)
    tick(g, 0.010)
    assert eye.pub.data[-1][1] > REST["MR"]  # the clipped saccade right started
    err = capfd.readouterr().err
    assert f"clipped to (-{reach:.2f}, +0.00) deg" in err and "[WARN]" in err, err
    assert "[ERROR]" not in err, err


def test_two_eyes_conjugate_targets_start_together_on_each_eyes_time(generator):
    g = generator(mode="live", backend="fe", eyes=["left", "right"], topic="/{eye}_eye/eye_dynamics/activations",
                  joint_states_topic="/{eye}_eye/eye_dynamics/joint_states")
    left, right = g.eyes
    assert not g.by_clock and [e.sim.eye for e in g.eyes] == ["left", "right"]
    topics = {name for name, _ in g.get_topic_names_and_types()} | {
        s.topic_name for s in g.subscriptions}
    assert {"/left_eye/eye_dynamics/joint_states", "/right_eye/eye_dynamics/joint_states",
            "/saccade_generator/gaze_target"} <= topics and "/clock" not in topics
    left.position, right.position = (0.0, 0.0), (0.0, 0.0)
    for k in range(11):
        tick(g, 0.001 * k, left)   # the left node is at 10 ms
    for k in range(9):
        tick(g, 0.001 * k, right)  # the right one behind, at 8 ms
    g._on_target(target(-5.0, 0.0, frame="head"))  # conjugate: both eyes look 5 deg right
    wait_planned(g)
    tick(g, 0.011, left)  # the plan is installed here: both start at 11 ms, each eye's own time
    for k in range(12, 40):
        tick(g, 0.001 * k, left)
    for k in range(9, 40):
        tick(g, 0.001 * k, right)
    assert left.planner.calls == right.planner.calls == [(5.0, "right", 0.0)]
    # left eye looking right: MR agonist; right eye looking right: LR agonist (abduction)
    (lt,), (rt,) = [[k for k, a in enumerate(e.pub.data) if a != [REST[m] for m in MUSCLES]][:1] for e in g.eyes]
    assert lt == 12 and rt == 12  # first changed value at 12 ms on both (11 ms: the onset, at the held values)
    l10, r10 = dict(zip(MUSCLES, left.pub.data[20])), dict(zip(MUSCLES, right.pub.data[20]))
    assert l10["MR"] == pytest.approx(0.9) and l10["LR"] == 0.0
    assert r10["LR"] == pytest.approx(0.9) and r10["MR"] == 0.0


def test_several_eyes_need_a_topic_per_eye(generator):
    with pytest.raises(ValueError, match=r"need \{eye\}"):
        generator(mode="live", eyes=["left", "right"])
