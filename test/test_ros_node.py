"""The `eye_dynamics` node as `ros2 run` starts it: the colcon-installed executable in its own
process, driven over DDS from this process (rclpy, own context, a ROS_DOMAIN_ID unique to this
test run). One node process serves most tests (module fixture); signal tests start their own.

Needs install/ (scripts/setup.sh, run by `make test`): skipped locally, failure in CI, as in
test_packaging.py. The first start on a machine computes the resting equilibrium (~30 s on the
coarse mesh) into the default cache; later starts take about 2 s.
"""
import math
import os
import re
import shutil
import signal
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import QuaternionStamped, Vector3Stamped  # noqa: E402
from rcl_interfaces.srv import GetParameters, SetParameters  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64, Float64MultiArray  # noqa: E402
from std_srvs.srv import SetBool, Trigger  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from eye_orbit_ros.mcap_log import read_bag, write_rosbag2_metadata_yaml  # noqa: E402
from test_packaging import require  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
EXE = ROOT / "install" / "eye_orbit_ros" / "lib" / "eye_orbit_ros" / "eye_dynamics"
NS = "/eye_dynamics"
DOMAIN = 20 + os.getpid() % 80  # per test run: no cross-talk with other runs on this machine
OUTPUT_TOPICS = [f"{NS}/joint_states", f"{NS}/gaze", f"{NS}/gaze_direction", f"{NS}/muscle_states",
                 f"{NS}/muscle_forces", "/clock", f"{NS}/markers"]
DT = 1e-3


def start_node(bag_dir, *params, domain=DOMAIN):
    require(EXE, "colcon-installed eye_dynamics")
    args = [str(EXE), "--ros-args"]
    if not any(p.startswith("backend:=") for p in params):
        params = ("backend:=fe",) + params  # the FE model: its behaviour is what these tests know
    for p in params:
        args += ["-p", p]
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED="1")
    err = open(Path(bag_dir) / f"node-{time.time_ns()}.log", "w+")
    proc = subprocess.Popen(args, cwd=bag_dir, env=env, stdout=err, stderr=subprocess.STDOUT, text=True)
    proc.log = err
    return proc


def node_output(proc):
    proc.log.flush()
    proc.log.seek(0)
    return proc.log.read()


def stop_node(proc, sig, timeout=60):
    proc.send_signal(sig)
    try:
        rc = proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        pytest.fail(f"node did not exit within {timeout} s after signal {sig}:\n{node_output(proc)}")
    return rc, node_output(proc)


class Probe:
    """The test's side of the graph: subscribers that keep (receive wall time, message), service
    and parameter calls, publishers; spun in a background thread."""

    def __init__(self, domain=DOMAIN):
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node(f"probe_{os.getpid()}", context=self.ctx)
        self.lock = threading.Lock()
        self.got = {}
        for topic, typ in [(f"{NS}/joint_states", JointState), (f"{NS}/gaze", QuaternionStamped),
                           (f"{NS}/gaze_direction", Vector3Stamped), (f"{NS}/muscle_states", JointState),
                           (f"{NS}/muscle_forces", Float64MultiArray), (f"{NS}/markers", MarkerArray),
                           ("/diagnostics", DiagnosticArray)]:
            self.got[topic] = []
            self.node.create_subscription(typ, topic, lambda m, t=topic: self._keep(t, m), QoSProfile(depth=100))
        self.got["/clock"] = []
        self.node.create_subscription(Clock, "/clock", lambda m: self._keep("/clock", m),
                                      QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))
        self.pub_all = self.node.create_publisher(Float64MultiArray, f"{NS}/activations", 10)
        self.pub_one = {m: self.node.create_publisher(Float64, f"{NS}/activation/{m}", 10)
                        for m in ("LR", "MR", "SR", "IR")}
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        try:
            self.executor.spin()
        except Exception:  # noqa: BLE001 - context shut down at the end
            pass

    def _keep(self, topic, msg):
        with self.lock:
            self.got[topic].append((time.monotonic(), msg))

    def messages(self, topic, since=0.0):
        with self.lock:
            return [(t, m) for t, m in self.got[topic] if t >= since]

    def wait_for(self, predicate, timeout, what):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            r = predicate()
            if r:
                return r
            time.sleep(0.02)
        pytest.fail(f"timed out after {timeout} s waiting for {what}")

    def call(self, srv_type, name, request, timeout=120.0):
        client = self.node.create_client(srv_type, name)
        try:
            assert client.wait_for_service(timeout_sec=30.0), f"service {name} not available"
            fut = client.call_async(request)
            self.wait_for(fut.done, timeout, f"response of {name}")
            return fut.result()
        finally:
            self.node.destroy_client(client)

    def pause(self, value):
        return self.call(SetBool, f"{NS}/pause", SetBool.Request(data=value))

    def step(self):
        return self.call(Trigger, f"{NS}/step", Trigger.Request())

    def reset(self):
        return self.call(Trigger, f"{NS}/reset", Trigger.Request())

    def set_params(self, **values):
        req = SetParameters.Request(parameters=[Parameter(k.replace("__", "."), value=v).to_parameter_msg()
                                                for k, v in values.items()])
        return self.call(SetParameters, f"{NS}/set_parameters", req).results

    def diagnostics(self, since=0.0):
        """Latest diagnostics received after `since`: (level, message, {key: value})."""
        msgs = self.messages("/diagnostics", since)
        if not msgs:
            return None
        st = msgs[-1][1].status[0]
        return st.level, st.message, {kv.key: kv.value for kv in st.values}

    def latest_joint(self, since=0.0):
        msgs = self.messages(f"{NS}/joint_states", since)
        return msgs[-1][1] if msgs else None

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)
        self.thread.join(5)


def t_of(msg):
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def all_finite(msg):
    return all(math.isfinite(v) for arr in (msg.position, msg.velocity, msg.effort) for v in arr)


@pytest.fixture(scope="module")
def bag_dir():
    d = ROOT / "build" / "test_ros_node" / str(os.getpid())
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir(parents=True)
    yield d


@pytest.fixture(scope="module")
def probe():
    p = Probe()
    yield p
    p.close()


@pytest.fixture(scope="module")
def node(bag_dir, probe):
    """The shared node: paused at start, every step published, markers and recording on."""
    proc = start_node(bag_dir, "start_paused:=true", "real_time_factor:=0.0", "output_rate_hz:=1000.0",
                      "publish_markers:=true", "log.enabled:=true", f"log.path:={bag_dir}/")
    probe.wait_for(lambda: proc.poll() is not None or probe.messages("/diagnostics"), 240,
                   "the node's diagnostics (the first start computes the rest cache, ~30 s)")
    assert proc.poll() is None, f"node exited with {proc.returncode}:\n{node_output(proc)}"
    proc.state = {}
    yield proc
    if proc.poll() is None:
        proc.kill()
        proc.wait()


# ------------------------------------------------------------------ start-up errors


@pytest.mark.parametrize("params, text", [
    (["use_sim_time:=true", "publish_clock:=true"], "use_sim_time is true and publish_clock is true"),
    (["output_rate_hz:=0.0"], "output_rate_hz must be in (0, 1000]"),
    (["real_time_factor:=500.0"], "real_time_factor"),
    (["timeout_behavior:=later"], "timeout_behavior must be one of 'hold', 'rest'"),
    (["eye:=middle"], "eye must be one of 'left', 'right'"),
    (["model:=no_such_model"], "no_such_model"),
])
def test_bad_parameters_refused_at_start(bag_dir, params, text):
    proc = start_node(bag_dir, *params, domain=DOMAIN + 100)
    rc = proc.wait(60)
    out = node_output(proc)
    assert rc == 2, out
    assert text in out, out
    assert "Traceback" not in out, out


# ------------------------------------------------------------------ the shared node


def test_interface(node, probe):
    names = dict(probe.node.get_topic_names_and_types())
    for topic, typ in [(f"{NS}/joint_states", "sensor_msgs/msg/JointState"),
                       (f"{NS}/gaze", "geometry_msgs/msg/QuaternionStamped"),
                       (f"{NS}/gaze_direction", "geometry_msgs/msg/Vector3Stamped"),
                       (f"{NS}/muscle_states", "sensor_msgs/msg/JointState"),
                       (f"{NS}/muscle_forces", "std_msgs/msg/Float64MultiArray"),
                       ("/clock", "rosgraph_msgs/msg/Clock"),
                       ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray"),
                       (f"{NS}/markers", "visualization_msgs/msg/MarkerArray"),
                       (f"{NS}/activations", "std_msgs/msg/Float64MultiArray"),
                       (f"{NS}/activation/MR", "std_msgs/msg/Float64")]:
        assert typ in names.get(topic, []), (topic, names.get(topic))
    services = dict(probe.node.get_service_names_and_types())
    assert services[f"{NS}/pause"] == ["std_srvs/srv/SetBool"]
    assert services[f"{NS}/step"] == ["std_srvs/srv/Trigger"]
    assert services[f"{NS}/reset"] == ["std_srvs/srv/Trigger"]
    since = time.monotonic()
    assert probe.step().success  # paused at start: one step publishes every output once
    probe.wait_for(lambda: probe.messages(f"{NS}/markers", since), 10, "markers")
    js = probe.latest_joint(since)
    assert list(js.name) == ["left_eye_yaw", "left_eye_pitch", "left_eye_roll"]
    assert js.header.frame_id == "left_orbit" and t_of(js) == DT
    assert len(js.position) == len(js.velocity) == len(js.effort) == 3 and all_finite(js)
    assert abs(js.position[0]) < 1e-3 and abs(js.position[1]) < 1e-3  # primary gaze at rest
    ms = probe.messages(f"{NS}/muscle_states")[-1][1]
    assert list(ms.name) == ["LR", "MR", "SR", "IR"]
    assert all(0.01 < f < 0.5 for f in ms.effort)  # pretension, N
    mk = probe.messages(f"{NS}/markers")[-1][1]
    assert [m.type for m in mk.markers[:2]] == [2, 0]  # SPHERE globe, ARROW line of sight
    assert len(mk.markers) == 6 and all(len(m.points) >= 5 for m in mk.markers[2:])


def test_parameters(node, probe):
    res = probe.call(GetParameters, f"{NS}/get_parameters",
                     GetParameters.Request(names=["rest_activations", "muscle_names", "dt", "real_time_factor"]))
    rest, muscles, dt, rtf = res.values
    assert list(muscles.string_array_value) == ["LR", "MR", "SR", "IR"]
    assert len(rest.double_array_value) == 4 and all(0.0 < a < 1.0 for a in rest.double_array_value)
    assert dt.double_value == DT and rtf.double_value == 0.0
    node.state["rest"] = list(rest.double_array_value)
    for name, value in [("rest_activations", [0.1, 0.1, 0.1, 0.1]), ("model", "paper"), ("dt", 0.002),
                        ("muscle_names", ["a", "b", "c", "d"]), ("publish_clock", False), ("log__enabled", False)]:
        (r,) = probe.set_params(**{name: value})
        assert not r.successful and "read-only" in r.reason, (name, r.reason)
    for name, value in [("real_time_factor", 150.0), ("real_time_factor", -1.0), ("output_rate_hz", 0.0),
                        ("output_rate_hz", 2000.0), ("timeout_behavior", "sometimes")]:
        (r,) = probe.set_params(**{name: value})
        assert not r.successful, (name, value)
        assert r.reason, (name, value)


def test_launch_files_name_real_parameters(node, probe, ament):
    """The installed node has every parameter the launch files set, with the table's defaults."""
    from rcl_interfaces.srv import ListParameters
    from eye_orbit_ros.parameters import BY_NAME
    ament(False)
    names = set(probe.call(ListParameters, f"{NS}/list_parameters", ListParameters.Request()).result.names)
    launched = run_launch_file("eye_dynamics.launch.py")
    (node_action,) = [n for n in launched.nodes if n["executable"] == "eye_dynamics"]
    params = node_action["parameters"][0]
    assert set(params) <= names and {"real_time_factor", "log.enabled", "log.path", "publish_markers"} <= set(params)
    res = probe.call(GetParameters, f"{NS}/get_parameters", GetParameters.Request(names=["command_timeout",
                                                                                      "timeout_behavior"]))
    assert (res.values[0].double_value, res.values[1].string_value) == (BY_NAME["command_timeout"].default,
                                                                       BY_NAME["timeout_behavior"].default)


def test_step_service_and_pause(node, probe):
    t0 = t_of(probe.latest_joint())
    since = time.monotonic()
    r = probe.step()
    assert r.success, r.message
    probe.wait_for(lambda: probe.latest_joint(since), 10, "joint_states after ~/step")
    assert abs(t_of(probe.latest_joint()) - t0 - DT) < 1e-12
    r = probe.pause(False)
    assert r.success, r.message
    r = probe.step()
    assert not r.success and "paused" in r.message
    r = probe.pause(True)
    assert r.success
    # a step in progress when paused completes (seconds on a loaded machine); a step request is
    # served after it, so from its answer on the node is quiet
    r = probe.step()
    assert r.success, r.message
    t = float(re.search(r"stepped to t = ([0-9.]+) s", r.message).group(1))
    time.sleep(1.0)
    assert t_of(probe.latest_joint()) == pytest.approx(t, abs=1e-9), "the node kept stepping while paused"
    node.state["t_before_gaze"] = t_of(probe.latest_joint())


def test_gaze_follows_activation(node, probe):
    """MR up, LR down: the left eye adducts, towards the nose = the subject's right = negative yaw."""
    rest = node.state["rest"]
    cmd = [rest[0] - 0.05, rest[1] + 0.1, rest[2], rest[3]]
    before = int(probe.wait_for(lambda: probe.diagnostics(), 10, "diagnostics")[2]["messages_received"])
    probe.pub_all.publish(Float64MultiArray(data=cmd))
    # delivered when the node has counted it; it applies it at the next step
    probe.wait_for(lambda: (d := probe.diagnostics()) and int(d[2]["messages_received"]) > before, 15,
                   "the command counted in /diagnostics")
    t0 = node.state["t_before_gaze"]
    yaws = []
    for _ in range(3):
        since = time.monotonic()
        r = probe.step()
        assert r.success, r.message
        js = probe.wait_for(lambda: probe.latest_joint(since), 10, "joint_states")
        assert all_finite(js)
        yaws.append(js.position[0])
    assert yaws[0] < -2e-5 and yaws[1] < yaws[0] and yaws[2] < yaws[1], yaws
    assert t_of(probe.latest_joint()) == pytest.approx(t0 + 3 * DT, abs=1e-12)
    node.state["command"] = (cmd, t0)
    node.state["yaws"] = yaws


def test_bad_inputs_rejected_or_clipped(node, probe):
    since = time.monotonic()
    probe.pub_all.publish(Float64MultiArray(data=[0.1, float("nan"), 0.1, 0.1]))
    probe.pub_all.publish(Float64MultiArray(data=[0.1, 0.2]))
    probe.pub_all.publish(Float64MultiArray(data=[]))
    probe.pub_one["SR"].publish(Float64(data=float("inf")))
    probe.pub_one["MR"].publish(Float64(data=1.7))  # clipped to 1
    diag = probe.wait_for(lambda: (d := probe.diagnostics(since)) and int(d[2]["clipped_messages"]) >= 1
                          and int(d[2]["rejected_messages"]) >= 4 and d, 15, "the counters in /diagnostics")
    kv = diag[2]
    assert int(kv["rejected_nonfinite"]) == 2 and int(kv["rejected_wrong_length"]) == 2, kv
    assert int(kv["clipped_messages"]) == 1, kv
    out = node_output(node)
    assert "non-finite activation" in out and "values for 4 muscles" in out and "clipped to 1.0" in out, out
    r = probe.step()  # applies MR = 1 (the clipped value)
    assert r.success, r.message
    js = probe.latest_joint()
    assert all_finite(js) and js.position[0] < node.state["yaws"][-1]
    assert node.poll() is None
    node.state["clipped_t"] = t_of(js) - DT


def test_reset_and_pacing(node, probe):
    """After ~/reset the node holds rest (cheap steps); measured RTF within 5 % of a target it can meet."""
    r = probe.reset()
    assert r.success and "_1.mcap" in r.message, r.message
    js = probe.wait_for(lambda: (m := probe.latest_joint()) and t_of(m) == 0.0 and m, 10, "state at t = 0")
    assert abs(js.position[0]) < 1e-3
    # measure first what the solver can do now (rest steps: 20 ms idle, 100+ ms on a loaded machine)
    node.state["after_reset"] = time.monotonic()
    assert probe.pause(False).success  # real_time_factor is still 0: as fast as possible
    time.sleep(1.0)
    since = time.monotonic()
    time.sleep(3.0)
    msgs = probe.messages(f"{NS}/joint_states", since)
    fastest = (t_of(msgs[-1][1]) - t_of(msgs[0][1])) / (msgs[-1][0] - msgs[0][0])
    target = float(f"{min(0.01, 0.5 * fastest):.2g}")  # comfortably reachable
    print(f"pacing: as fast as possible {fastest:.4f}, target {target}")
    (res,) = probe.set_params(real_time_factor=target)
    assert res.successful, res.reason
    time.sleep(1.5)
    since = time.monotonic()
    time.sleep(max(6.0, 30 * DT / target))  # at least 30 paced steps, however slow the machine is today
    msgs = probe.messages(f"{NS}/joint_states", since)
    assert len(msgs) >= 20, len(msgs)
    # least-squares slope of receive time against stamp: each state goes out when its step ends, and
    # step durations vary, so the two end points alone carry one step's jitter
    sim_t = [t_of(m) for _, m in msgs]
    wall = [w for w, _ in msgs]
    ms, mw = sum(sim_t) / len(sim_t), sum(wall) / len(wall)
    slope = sum((a - ms) * (b - mw) for a, b in zip(sim_t, wall)) / sum((a - ms) ** 2 for a in sim_t)
    measured = 1.0 / slope
    assert abs(measured / target - 1) < 0.05, measured
    stamps = [t_of(m) for _, m in msgs]
    assert all(abs(b - a - DT) < 1e-9 for a, b in zip(stamps, stamps[1:])), "a step was skipped or shortened"
    d = probe.wait_for(lambda: probe.diagnostics(since + 2.0), 5, "diagnostics")
    assert d[0] == DiagnosticStatus.OK and d[2]["state"] == "running", d
    print(f"pacing: measured {measured:.5f} from the states, {d[2]['measured_real_time_factor']} in diagnostics")
    assert abs(float(d[2]["measured_real_time_factor"]) / target - 1) < 0.05, d[2]
    # a target the solver cannot meet: WARN, and it still never skips a step
    (res,) = probe.set_params(real_time_factor=50.0)
    assert res.successful
    since = time.monotonic()
    d = probe.wait_for(lambda: (x := probe.diagnostics(since + 1.1)) and x, 5, "diagnostics")
    assert d[0] == DiagnosticStatus.WARN and "below target" in d[1], d
    assert float(d[2]["measured_real_time_factor"]) < 45.0
    (res,) = probe.set_params(real_time_factor=target)
    assert res.successful


def test_flood_does_not_block_or_grow(node, probe):
    """10 kHz of (resting) commands for 3 s: services still answer, memory stays flat."""
    def rss_mb():
        for line in Path(f"/proc/{node.pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    rest = node.state["rest"]
    rss0 = rss_mb()
    stop = threading.Event()
    sent = [0]

    def flood():
        msg = Float64MultiArray(data=rest)
        period, t_next = 1e-4, time.perf_counter()
        while not stop.is_set():
            probe.pub_all.publish(msg)
            sent[0] += 1
            t_next += period
            d = t_next - time.perf_counter()
            if d > 0:
                time.sleep(d)

    th = threading.Thread(target=flood)
    th.start()
    t0 = time.monotonic()
    try:
        time.sleep(1.0)
        tq = time.monotonic()
        r = probe.call(SetBool, f"{NS}/pause", SetBool.Request(data=False), timeout=10)
        latency = time.monotonic() - tq
        time.sleep(2.0)
    finally:
        stop.set()
        th.join()
    rate = sent[0] / (time.monotonic() - t0)
    assert r.success and latency < 2.0, latency
    after = time.monotonic()
    d = probe.wait_for(lambda: probe.diagnostics(after), 10, "diagnostics after the flood")
    kv = d[2]
    assert int(kv["superseded_messages"]) > 0, kv
    assert kv["state"] == "running" and node.poll() is None
    growth = rss_mb() - rss0
    print(f"flood: {rate:.0f} msg/s sent, service latency {latency * 1e3:.0f} ms, RSS growth {growth:.1f} MB, "
          f"received {kv['messages_received']}, superseded {kv['superseded_messages']}")
    assert rate > 2000, f"the test could only send {rate:.0f} msg/s"
    assert growth < 20.0, growth


def test_sigint_leaves_complete_bag(node, probe, bag_dir):
    assert probe.pause(True).success
    time.sleep(0.5)
    live = [m for _, m in probe.messages(f"{NS}/joint_states", node.state["after_reset"])]
    rc, out = stop_node(node, signal.SIGINT)
    assert rc == 0, out
    assert "Traceback" not in out, out
    bags = sorted(bag_dir.glob("eye_dynamics_*.mcap"))
    assert len(bags) == 2 and bags[1].name == bags[0].stem + "_1.mcap", bags
    first, second = (read_bag(b) for b in bags)
    for bag in (first, second):
        assert not bag.truncated, bag.message
        meta = bag.eye_orbit()
        assert meta["model"] == "coarse" and meta["parameter_set"] == "calibrated" and meta["dt"] == DT
        assert meta["eye"] == "left" and "rho_inf" in meta and len(meta["rest_activations"]) == 4
        assert meta["backend"] == "fe" == meta["parameters"]["backend"] and meta["parameters"]["rom"] == ""
        assert meta["parameters"]["publish_markers"] is True and "real_time_factor" in meta["parameters"]
        counts = {t: len(bag.topics.get(t, [])) for t in OUTPUT_TOPICS}
        assert len(set(counts.values())) == 1 and counts["/clock"] > 0, counts
        assert len(bag.topics["/diagnostics"]) >= 1
        for topic, msgs in bag.topics.items():
            times = [t for t, _ in msgs]
            assert times == sorted(times), f"{topic}: log times not monotonic"
        for t, m in bag.topics[f"{NS}/joint_states"]:
            assert t == m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
            assert all(math.isfinite(v) for v in list(m.position) + list(m.velocity) + list(m.effort))
    # accepted commands, post-clip, at the step start where they were applied; rejected ones absent
    cmd, t0 = node.state["command"]
    acts = first.topics[f"{NS}/activations"]
    assert len(acts) == 1 and acts[0][0] == round(t0 * 1e9) and list(acts[0][1].data) == cmd
    mr = first.topics[f"{NS}/activation/MR"]
    assert len(mr) == 1 and mr[0][1].data == 1.0 and mr[0][0] == round(node.state["clipped_t"] * 1e9)
    assert f"{NS}/activation/SR" not in first.topics
    # second bag: what the probe received live is there, value for value
    recorded = {(m.header.stamp.sec, m.header.stamp.nanosec): m for _, m in second.topics[f"{NS}/joint_states"]}
    assert len(live) > 40
    for m in live:
        r = recorded[(m.header.stamp.sec, m.header.stamp.nanosec)]
        assert list(r.position) == list(m.position) and list(r.effort) == list(m.effort)
    assert set(first.topics) == set(OUTPUT_TOPICS) | {"/diagnostics", f"{NS}/activations", f"{NS}/activation/MR"}
    assert set(second.topics) == set(OUTPUT_TOPICS) | {"/diagnostics", f"{NS}/activations"}  # the flood
    # latest value wins: at most one command per topic and step start, each the resting values
    flood = second.topics[f"{NS}/activations"]
    assert 0 < len(flood) == len({t for t, _ in flood}) <= len(second.topics[f"{NS}/joint_states"])
    assert all(list(m.data) == node.state["rest"] for _, m in flood)
    # the independent reader agrees, value for value
    from rosbags.highlevel import AnyReader
    for k, (path, bag) in enumerate(zip(bags, (first, second))):
        d = bag_dir / f"rosbags{k}"
        d.mkdir()
        shutil.copy(path, d / path.name)
        write_rosbag2_metadata_yaml(d / path.name)
        mine = {t: {lt: m for lt, m in v} for t, v in bag.topics.items()}
        n = {}
        with AnyReader([d]) as reader:
            for conn, t, raw in reader.messages():
                msg = reader.deserialize(raw, conn.msgtype)
                n[conn.topic] = n.get(conn.topic, 0) + 1
                r = mine[conn.topic][t]
                if conn.topic in (f"{NS}/joint_states", f"{NS}/muscle_states"):
                    assert list(msg.position) == list(r.position) and list(msg.effort) == list(r.effort)
                elif conn.topic in (f"{NS}/muscle_forces", f"{NS}/activations", f"{NS}/activation/MR"):
                    assert list(np.atleast_1d(msg.data)) == list(np.atleast_1d(r.data))
                elif conn.topic == f"{NS}/gaze":
                    assert (msg.quaternion.x, msg.quaternion.w) == (r.quaternion.x, r.quaternion.w)
        # rosbags 0.10.9 skips chunks whose first log time is 0 (storage_mcap.py: `message_start_time != 0`);
        # the node keeps t = 0 messages in chunks of their own, so exactly those are missing there
        assert n == {t: c for t, v in bag.topics.items() if (c := sum(1 for lt, _ in v if lt > 0))}


# ------------------------------------------------------------------ own processes


def test_sigterm_leaves_complete_bag(tmp_path):
    proc = start_node(tmp_path, "real_time_factor:=0.0", "log.enabled:=true", "log.path:=run.mcap",
                      domain=DOMAIN + 101)
    end = time.monotonic() + 240
    while "ready:" not in node_output(proc) and proc.poll() is None and time.monotonic() < end:
        time.sleep(0.2)  # start-up: seconds, more on a loaded machine
    p = Probe(domain=DOMAIN + 101)
    try:
        p.wait_for(lambda: len(p.messages(f"{NS}/joint_states")) >= 5, 60, "running node")
    finally:
        p.close()
    assert proc.poll() is None, node_output(proc)
    rc, out = stop_node(proc, signal.SIGTERM)
    assert rc == 0 and "Traceback" not in out, out
    bag = read_bag(tmp_path / "run.mcap")
    assert not bag.truncated, bag.message
    counts = {t: len(bag.topics.get(t, [])) for t in OUTPUT_TOPICS[:-1]}
    assert len(set(counts.values())) == 1 and counts["/clock"] > 0, counts


def test_sigkill_leaves_readable_chunks(tmp_path):
    proc = start_node(tmp_path, "real_time_factor:=0.0", "log.enabled:=true", "log.path:=run.mcap",
                      domain=DOMAIN + 102)
    p = Probe(domain=DOMAIN + 102)
    try:
        p.wait_for(lambda: len(p.messages(f"{NS}/joint_states")) >= 5, 60, "running node")
        assert p.pause(True).success  # pausing closes the current chunk
        time.sleep(0.5)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        p.close()
    bag = read_bag(tmp_path / "run.mcap")
    assert bag.truncated and "truncated" in bag.message
    assert bag.eye_orbit()["model"] == "coarse"
    n = len(bag.topics[f"{NS}/joint_states"])
    assert n >= 5, bag.message


# ------------------------------------------------------------------ node logic in this process


@pytest.fixture
def local_node(tmp_path):
    """The node object without its threads (methods called directly): solver failure and timeout."""
    from eye_orbit_ros.eye_dynamics import EyeDynamics
    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN + 103)
    nodes = []

    def make(**params):
        params.setdefault("backend", "fe")
        n = EyeDynamics(autostart=False, context=ctx,
                        parameter_overrides=[Parameter(k.replace("__", "."), value=v) for k, v in params.items()])
        nodes.append(n)
        return n
    yield make
    for n in nodes:
        n.shutdown()
        n.destroy_node()
    rclpy.shutdown(context=ctx)


def test_node_declares_exactly_the_parameter_table(local_node):
    from eye_orbit_ros.parameters import BY_NAME, PARAMETERS, defaults_for_eye
    node = local_node()
    declared = set(node._parameters) - {"use_sim_time", "start_type_description_service"}  # rclpy's own
    assert declared == set(BY_NAME)
    for p in PARAMETERS:
        descriptor = node.describe_parameter(p.name)
        assert descriptor.read_only == p.read_only and descriptor.description == p.description, p.name
        if p.range is not None:
            r = descriptor.floating_point_range[0]
            assert (r.from_value, r.to_value) == p.range, p.name
        value = node.get_parameter(p.name).value
        if p.default is not None:
            assert value == ("fe" if p.name == "backend" else p.default), p.name  # local_node runs the FE
    assert node.get_parameter("frame_id").value == defaults_for_eye("left")["frame_id"]
    assert node.get_parameter("dt").value == node.sim.dt
    assert list(node.get_parameter("muscle_names").value) == node.sim.muscles
    # run-time changes reach the runner; a value the descriptors cannot refuse is refused by the table
    assert node.set_parameters([Parameter("output_rate_hz", value=500.0)])[0].successful
    assert node.runner.output_every == 2
    r = node.set_parameters([Parameter("timeout_behavior", value="later")])[0]
    assert not r.successful and "'hold', 'rest'" in r.reason


def test_solver_failure_pauses_with_error_until_reset(local_node, tmp_path):
    """The runner's failure policy as the node shows it: ERROR diagnostics, ~/pause false refused,
    ~/reset clears it and continues the recording in the next bag."""
    from eye_orbit_core.simulation import ConvergenceError
    node = local_node(log__enabled=True, log__path=str(tmp_path / "fail.mcap"))
    sim = node.sim
    assert node.runner.step()[0]
    real_step = sim.step

    def diverging(h=None):  # what Simulation.step raises after its own step halving
        raise ConvergenceError("Newton did not converge in 25 iterations (residual 3.1e+02)")
    sim.step = diverging
    ok, msg = node.runner.step()
    assert not ok and "Newton failed" in msg and "residual 3.1e+02" in msg
    arr, _ = node.diagnostics()
    st = arr.status[0]
    assert st.level == DiagnosticStatus.ERROR and "Newton failed" in st.message
    kv = {k.key: k.value for k in st.values}
    assert kv["state"] == "error" and kv["solver_failures"] == "1"
    r = node._srv_pause(SetBool.Request(data=False), SetBool.Response())
    assert not r.success and "reset" in r.message
    sim.step = real_step
    msg = node.runner.reset()
    assert "fail_1.mcap" in msg and sim.t == 0.0
    assert node._srv_pause(SetBool.Request(data=False), SetBool.Response()).success
    assert node.diagnostics()[0].status[0].level == DiagnosticStatus.OK


def test_diagnostics_name_the_backend_and_warn_outside_the_envelope(local_node):
    """/diagnostics say which backend runs and WARN, with the simulation's message, while
    Simulation.envelope_warnings() reports the reduced state outside its training envelope (the
    report is injected here: the FE backend never leaves an envelope)."""
    node = local_node()
    sim = node.sim
    assert node.runner.step()[0]
    st = node.diagnostics()[0].status[0]
    kv = {k.key: k.value for k in st.values}
    assert st.level == DiagnosticStatus.OK and kv["backend"] == "fe" == sim.describe()["backend"]
    assert kv["rom_file"] == "" and kv["envelope_warnings"] == ""
    outside = "reduced coordinate q[3] = 2.41e-04 above the trained maximum 1.97e-04"
    sim.envelope_warnings = lambda: [outside]
    assert node.runner.step()[0]
    st = node.diagnostics()[0].status[0]
    kv = {k.key: k.value for k in st.values}
    assert st.level == DiagnosticStatus.WARN and outside in st.message and "training envelope" in st.message
    assert kv["envelope_warnings"] == outside and kv["state"] == "running"
    # a runaway tension is its own warning, logged beside the envelope's (neither throttles the other)
    runaway = "SR tension 4.77 N above 2x its maximal active force (1.19 N)"
    sim.tension_warnings = lambda: [runaway]
    node.runner._warned.clear()
    logged = []
    warn = node.runner.log.warning
    node.runner.log.warning = lambda text: logged.append(text)
    try:
        assert node.runner.step()[0]
    finally:
        node.runner.log.warning = warn
    assert len(logged) == 2 and outside in logged[0] and runaway in logged[1]
    st = node.diagnostics()[0].status[0]
    kv = {k.key: k.value for k in st.values}
    assert st.level == DiagnosticStatus.WARN and runaway in st.message and "no FE gives" in st.message
    assert kv["envelope_warnings"] == f"{outside}; {runaway}"
    sim.envelope_warnings = sim.tension_warnings = lambda: []  # back inside: OK again after the next step
    assert node.runner.step()[0]
    assert node.diagnostics()[0].status[0].level == DiagnosticStatus.OK


def test_rom_backend_in_diagnostics_bag_and_envelope(local_node, small_rom, tmp_path):
    """The node on a reduced model (a small one trained from rest and 8 FE steps with MR 0.35,
    LR 0.05): diagnostics and the bag say which model file runs; at rest it is inside what it was
    trained on, and commanding the SR far outside that makes the simulation's envelope check, and
    so the diagnostics, WARN."""
    rom = str(small_rom["path"])
    node = local_node(backend="rom", rom=rom, publish_markers=True, log__enabled=True,
                      log__path=str(tmp_path / "rom.mcap"))
    sim = node.sim
    assert sim.backend == "rom"
    node.runner.publish_current()  # markers from the lifted state
    for _ in range(2):  # holding the resting activations
        assert node.runner.step()[0]
    st = node.diagnostics()[0].status[0]
    kv = {k.key: k.value for k in st.values}
    assert (kv["backend"], kv["rom_file"]) == ("rom", rom) and len(kv["rom_sha256"]) == 64
    assert st.level == DiagnosticStatus.OK and kv["envelope_warnings"] == "", st.message
    node._on_activation("SR", Float64(data=0.9))
    assert node.runner.step()[0]
    st = node.diagnostics()[0].status[0]
    kv = {k.key: k.value for k in st.values}
    assert st.level == DiagnosticStatus.WARN and "activation of SR 0.900 outside the trained" in st.message
    assert "activation of SR 0.900" in kv["envelope_warnings"]
    node.shutdown()
    meta = read_bag(tmp_path / "rom.mcap").eye_orbit()
    assert meta["backend"] == "rom" and meta["rom_file"] == rom and meta["rom_sha256"] == kv["rom_sha256"]
    assert meta["parameters"]["backend"] == "rom" and meta["parameters"]["rom"] == rom


def test_command_timeout_rest_is_applied_and_recorded(local_node, tmp_path):
    node = local_node(command_timeout=0.002, timeout_behavior="rest",
                      log__enabled=True, log__path=str(tmp_path / "timeout.mcap"))
    sim = node.sim
    rest = [sim.rest_activations[m] for m in sim.muscles]
    cmd = [rest[0], rest[1] + 0.01, rest[2], rest[3]]
    node._on_activations(Float64MultiArray(data=cmd))
    node._on_activation("SR", Float64(data=1.5))  # clipped to 1, recorded as applied
    node.runner.step()  # applies both at t = 0
    assert [sim.activations[m] for m in sim.muscles] == [cmd[0], cmd[1], 1.0, cmd[3]]
    node.runner.step()  # t = 1 ms: no timeout yet
    assert node.runner.counters["timeouts"] == 0
    node.runner.step()  # t = 2 ms: 2 ms without a command -> rest
    assert node.runner.counters["timeouts"] == 1
    assert [sim.activations[m] for m in sim.muscles] == rest
    node.shutdown()
    bag = read_bag(tmp_path / "timeout.mcap")
    acts = [(t, list(m.data)) for t, m in bag.topics[f"{NS}/activations"]]
    assert acts == [(0, cmd), (2_000_000, rest)]
    assert [(t, m.data) for t, m in bag.topics[f"{NS}/activation/SR"]] == [(0, 1.0)]


def test_node_run_replays_bit_for_bit(local_node, tmp_path):
    """What the node records (commands from both topics, superseded ones, every step's state)
    replays with `eye-orbit replay` to exactly the logged gaze: the runner's calls into the
    Simulation are the ones replay makes."""
    import json
    from eye_orbit_core import cli
    node = local_node(log__enabled=True, log__path=str(tmp_path / "run.mcap"), output_rate_hz=1000.0)
    r = [node.sim.rest_activations[m] for m in node.sim.muscles]
    node.runner.publish_current()  # what start() publishes first
    for k in range(12):
        if k == 2:
            node._on_activations(Float64MultiArray(data=[r[0], r[1] + 0.2, r[2], r[3]]))  # superseded
            node._on_activations(Float64MultiArray(data=[r[0] + 0.05, r[1] - 0.03, r[2], r[3]]))
        if k == 6:
            node._on_activation("LR", Float64(data=r[0] + 0.02))
            node._on_activations(Float64MultiArray(data=[r[0], r[1] - 0.01, r[2], r[3]]))
            node._on_activation("SR", Float64(data=r[2] + 0.01))
        assert node.runner.step()[0]
    node.shutdown()
    out = tmp_path / "replay.json"
    assert cli.main(["replay", str(tmp_path / "run.mcap"), "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["steps"] == 12 and res["commands_applied"] == 4, res
    assert res["max_difference_rad"] == 0.0, res


# ------------------------------------------------------------------ launch files (no launch install here)


class _Launch:
    """Stand-ins for the launch / launch_ros classes the launch files use, recording their
    arguments, and an evaluator that resolves LaunchConfigurations the way `ros2 launch` does
    (declared defaults, overridden by the command line or an include's launch_arguments; groups
    scope them and push their namespace; opaque functions run on the resolved configuration)."""

    class Obj:
        def __init__(self, *args, **kwargs):
            self.args, self.kwargs = args, kwargs

    def modules(self):
        import types
        mods = {}
        for name, classes in {
            "launch": ["LaunchDescription"],
            "launch.actions": ["DeclareLaunchArgument", "IncludeLaunchDescription", "GroupAction", "LogInfo",
                               "OpaqueFunction"],
            "launch.substitutions": ["LaunchConfiguration"],
            "launch.launch_description_sources": ["PythonLaunchDescriptionSource"],
            "launch_ros.actions": ["Node", "PushRosNamespace"],
            "launch_ros.parameter_descriptions": ["ParameterValue"],
            "launch_ros": [],
        }.items():
            mod = types.ModuleType(name)
            for c in classes:
                setattr(mod, c, type(c, (self.Obj,), {}))
            mods[name] = mod
        return mods

    @staticmethod
    def typed(text, typ):
        if typ is bool:
            assert text in ("true", "false"), text
            return text == "true"
        return typ(text)

    def evaluate(self, path, arguments, namespace=""):
        import runpy
        import sys
        saved = {k: sys.modules.get(k) for k in self.modules()}
        sys.modules.update(self.modules())
        try:
            ld = runpy.run_path(str(path))["generate_launch_description"]()
            (entities,) = ld.args
            config = {e.args[0] if e.args else e.kwargs["name"]: e.kwargs["default_value"]
                      for e in entities if type(e).__name__ == "DeclareLaunchArgument"}
            unknown = set(arguments) - set(config)
            assert not unknown, f"{path.name}: no launch argument {unknown}"
            config.update(arguments)
            launched = type("Launched", (), {"nodes": [], "logs": []})()
            self._walk(path, entities, config, namespace, launched)
        finally:
            for k, v in saved.items():
                if v is None:
                    sys.modules.pop(k, None)
                else:
                    sys.modules[k] = v
        return launched

    def _walk(self, path, entities, config, namespace, launched):
        def resolve(v):
            if isinstance(v, list):  # launch_ros: with a substitution in it, one text; plain strings, a string array
                subst = any(type(x).__name__ == "LaunchConfiguration" for x in v)
                return "".join(resolve(x) for x in v) if subst else [resolve(x) for x in v]
            if type(v).__name__ == "LaunchConfiguration":
                return config[v.args[0]]
            if type(v).__name__ == "ParameterValue":
                return self.typed(resolve(v.args[0]), v.kwargs["value_type"])
            return v
        for e in entities:
            kind = type(e).__name__
            if kind == "Node":
                params = {}
                for d in e.kwargs.get("parameters", []):
                    params.update({k: resolve(v) for k, v in d.items()})
                launched.nodes.append(dict(e.kwargs, parameters=[params], namespace=namespace))
            elif kind == "IncludeLaunchDescription":
                (source,) = e.args
                included = Path(source.args[0])
                assert included.parent == path.parent, included
                inner = self.evaluate(included, {k: resolve(v) for k, v in e.kwargs["launch_arguments"]}, namespace)
                launched.nodes += inner.nodes
                launched.logs += inner.logs
            elif kind == "GroupAction":
                (actions,) = e.args
                ns = namespace
                for a in actions:
                    if type(a).__name__ == "PushRosNamespace":
                        ns = f"{namespace}/{a.args[0]}".lstrip("/")
                self._walk(path, [a for a in actions if type(a).__name__ != "PushRosNamespace"], dict(config), ns,
                           launched)
            elif kind == "OpaqueFunction":
                context = type("Context", (), {"launch_configurations": dict(config)})()
                self._walk(path, e.kwargs["function"](context), config, namespace, launched)
            elif kind == "LogInfo":
                launched.logs.append(e.kwargs["msg"])


def run_launch_file(name, **arguments):
    return _Launch().evaluate(ROOT / "launch" / name, arguments)


@pytest.fixture
def ament(tmp_path, monkeypatch):
    """robot_state_publisher(installed): an ament prefix where it is installed (True) or not."""
    def set_installed(installed):
        prefix = tmp_path / ("with" if installed else "without")
        index = prefix / "share" / "ament_index" / "resource_index" / "packages"
        index.mkdir(parents=True, exist_ok=True)
        if installed:
            (index / "robot_state_publisher").write_text("")
            (prefix / "share" / "robot_state_publisher").mkdir(exist_ok=True)
        monkeypatch.setenv("AMENT_PREFIX_PATH", str(prefix))
    return set_installed


def test_eye_dynamics_launch_file_defaults_are_the_table(ament):
    from eye_orbit_ros.parameters import PARAMETERS
    ament(False)
    launched = run_launch_file("eye_dynamics.launch.py")
    (node,) = launched.nodes
    assert node["executable"] == "eye_dynamics" and node["package"] == "eye_orbit_ros"
    assert node["parameters"][0] == {p.name: p.default for p in PARAMETERS if p.default is not None}
    assert node["parameters"][0]["backend"] == "rom" and node["parameters"][0]["rom"] == ""
    assert launched.logs == ["robot_state_publisher is not installed: no /tf for left_eye.urdf (apt install "
                             "ros-jazzy-robot-state-publisher); starting the node alone"]
    (node,) = run_launch_file("eye_dynamics.launch.py", real_time_factor="0.05", log_enabled="true").nodes
    assert node["parameters"][0]["real_time_factor"] == 0.05 and node["parameters"][0]["log.enabled"] is True


@pytest.mark.parametrize("eye", ["left", "right"])
def test_eye_dynamics_launch_file_starts_robot_state_publisher_with_the_eyes_description(ament, eye):
    ament(True)
    launched = run_launch_file("eye_dynamics.launch.py", eye=eye)
    node, rsp = launched.nodes
    assert node["parameters"][0]["eye"] == eye and not launched.logs
    assert (rsp["package"], rsp["executable"]) == ("robot_state_publisher", "robot_state_publisher")
    assert rsp["parameters"][0]["robot_description"] == (ROOT / "urdf" / f"{eye}_eye.urdf").read_text()
    # its relative joint_states topic is the node's ~/joint_states, in whatever namespace both run
    assert rsp["remappings"] == [("joint_states", f"{node['name']}/joint_states")] and rsp["namespace"] == ""


def test_two_eyes_launch_file(ament):
    from eye_orbit_ros.parameters import PARAMETERS
    ament(True)
    launched = run_launch_file("two_eyes.launch.py", backend="fe", log_enabled="true")
    nodes = launched.nodes
    eyes = {n["namespace"]: n["parameters"][0] for n in nodes if n["executable"] == "eye_dynamics"}
    assert set(eyes) == {"left_eye", "right_eye"}
    for eye in ("left", "right"):
        got = eyes[f"{eye}_eye"]
        want = {p.name: p.default for p in PARAMETERS if p.default is not None}
        want.update({"eye": eye, "backend": "fe", "real_time_factor": 0.02, "output_rate_hz": 1000.0,
                     "log.enabled": True, "log.path": f"bags/{eye}_eye/", "publish_clock": eye == "left"})
        assert got == want, eye  # joint_names and frame_id: the eye's defaults, as the URDF's
    rsps = {n["namespace"]: n for n in nodes if n["executable"] == "robot_state_publisher"}
    assert set(rsps) == {"left_eye", "right_eye"}
    for rsp in rsps.values():
        assert rsp["parameters"][0]["robot_description"] == (ROOT / "urdf" / "eyes.urdf").read_text()
        assert rsp["remappings"] == [("joint_states", "eye_dynamics/joint_states")]
    (gen,) = [n for n in nodes if n["executable"] == "saccade_generator"]
    g = gen["parameters"][0]
    assert gen["namespace"] == "" and g["eyes"] == ["left", "right"] and g["mode"] == "live" and g["search"] is True
    assert (g["model"], g["parameter_set"], g["backend"], g["rom"]) == ("coarse", "calibrated", "fe", "")
    for eye in ("left", "right"):  # the generator's topics are each node's, in its namespace
        node = f"/{eye}_eye/eye_dynamics"
        assert g["topic"].replace("{eye}", eye) == f"{node}/activations"
        assert g["joint_states_topic"].replace("{eye}", eye) == f"{node}/joint_states"


def test_demo_launch_file_includes_the_node_launch_file(ament):
    from eye_orbit_ros.parameters import PARAMETERS
    ament(False)
    nodes = {n["executable"]: n for n in run_launch_file("demo.launch.py", model="paper").nodes}
    assert set(nodes) == {"eye_dynamics", "saccade_generator"}
    got = nodes["eye_dynamics"]["parameters"][0]
    want = {p.name: p.default for p in PARAMETERS if p.default is not None}
    want.update({"model": "paper", "real_time_factor": 0.02, "log.enabled": True, "publish_markers": True,
                 "output_rate_hz": 1000.0})
    assert got == want
    assert nodes["saccade_generator"]["parameters"][0] == {"model": "paper", "parameter_set": "calibrated",
                                                           "eye": "left", "backend": "rom", "rom": ""}
    entry_points = (ROOT / "setup.py").read_text()
    for exe in nodes:
        assert f"'{exe} = " in entry_points, exe
