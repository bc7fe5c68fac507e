"""The built-in MCAP recorder: rosbag2 conventions, exact round trips through two independent
readers (mcap + mcap-ros2-support, and rosbags), crash safety and cost."""
import math
import os
import queue
import shutil
import signal
import struct
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest
import yaml

pytest.importorskip("rclpy")
from builtin_interfaces.msg import Duration  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from geometry_msgs.msg import Point, QuaternionStamped, Vector3Stamped  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from mcap.records import Chunk, Message  # noqa: E402
from mcap.stream_reader import StreamReader, breakup_chunk  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import ColorRGBA, Float64, Float64MultiArray, MultiArrayDimension  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from conftest import ros_test_node  # noqa: E402
from eye_orbit_core.bag import METADATA_NAME, read_bag, write_rosbag2_metadata_yaml  # noqa: E402
from eye_orbit_ros import msgdefs  # noqa: E402
from eye_orbit_ros.mcap_log import QosProfile, Recorder, eye_orbit_metadata  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
NS = "/eye_dynamics"
MUSCLES = ["lateral_rectus", "medial_rectus", "superior_rectus", "inferior_rectus"]
PARAMS = {"model": "coarse", "parameter_set": "calibrated", "dt": 0.001, "real_time_factor": 1.0,
          "output_rate_hz": 200.0, "muscle_names": MUSCLES, "rest_activations": [0.11, 0.12, 0.1, 0.1],
          "log.enabled": True, "log.compression": "zstd"}
META = eye_orbit_metadata(model="coarse", parameter_set="calibrated", model_hash="sha256:0123abcd",
                          dt=0.001, parameters=PARAMS, version="0.1.0")


def stamp(msg, t_ns):
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    msg.header.frame_id = "left_orbit"
    return msg


def sample(k):
    """All topics of step k (deterministic; 200 Hz; diagnostics and markers at 1/20 of that)."""
    t = k * 5_000_000 + 7  # sim time in ns, not a round number
    a = 0.001 * k
    out = []
    js = stamp(JointState(), t)
    js.name = ["left_eye_yaw", "left_eye_pitch", "left_eye_roll"]
    js.position = [math.sin(a), -0.5 * a, 1e-300 * k]
    js.velocity = [math.cos(a), -0.5, -0.0]
    js.effort = [1e-4 * k, math.pi, -2.5e-7]
    out.append((f"{NS}/joint_states", js, t))
    q = stamp(QuaternionStamped(), t)
    q.quaternion.x, q.quaternion.y, q.quaternion.z, q.quaternion.w = 0.0, 0.1 * a, math.sin(a / 2), math.cos(a / 2)
    out.append((f"{NS}/gaze", q, t))
    v = stamp(Vector3Stamped(), t)
    v.vector.x, v.vector.y, v.vector.z = math.cos(a), math.sin(a), 1.0 / 3.0
    out.append((f"{NS}/gaze_direction", v, t))
    f = Float64MultiArray()
    f.layout.dim = [MultiArrayDimension(label="muscle", size=4, stride=4)]
    f.layout.data_offset = 0
    f.data = [0.01 * k + i * 0.1 for i in range(4)]
    out.append((f"{NS}/muscle_forces", f, t))
    c = Clock()
    c.clock.sec, c.clock.nanosec = divmod(t, 1_000_000_000)
    out.append(("/clock", c, t))
    act = Float64MultiArray(data=[0.11, 0.12 + 1e-6 * k, 0.1, 0.1])
    out.append((f"{NS}/activations", act, t))
    out.append((f"{NS}/activation/lateral_rectus", Float64(data=0.11 + 1e-6 * k), t))
    if k % 20 == 0:
        d = DiagnosticArray()
        stamp(d, t)
        st = DiagnosticStatus(level=DiagnosticStatus.OK if k % 40 else DiagnosticStatus.WARN,
                              name="eye_dynamics: solver", message=f"step {k}", hardware_id="coarse")
        st.values = [KeyValue(key="real_time_factor", value=f"{0.97 + 1e-3 * k:.6f}"),
                     KeyValue(key="newton_iterations", value=str(k % 5)),
                     KeyValue(key="model_hash", value="sha256:0123abcd")]
        d.status = [st, DiagnosticStatus(level=DiagnosticStatus.OK, name="eye_dynamics: input", message="ok")]
        out.append(("/diagnostics", d, t))
        ma = MarkerArray()
        m1 = stamp(Marker(), t)
        m1.ns, m1.id, m1.type, m1.action = "globe", 0, Marker.SPHERE, Marker.ADD
        m1.pose.orientation.w = 1.0
        m1.scale.x = m1.scale.y = m1.scale.z = 0.024
        m1.color = ColorRGBA(r=1.0, g=1.0, b=1.0, a=0.8)
        m1.lifetime = Duration(sec=0, nanosec=50_000_000)
        m2 = stamp(Marker(), t)
        m2.ns, m2.id, m2.type = "line_of_sight", 1, Marker.LINE_STRIP
        m2.pose.orientation.w = 1.0
        m2.scale.x = 0.0005
        m2.points = [Point(x=0.0, y=0.0, z=0.0), Point(x=0.05 * math.cos(a), y=0.05 * math.sin(a), z=0.0)]
        m2.colors = [ColorRGBA(r=0.0, g=1.0, b=0.0, a=1.0), ColorRGBA(r=0.0, g=0.5, b=0.0, a=1.0)]
        m2.text = "gaze"
        ma.markers = [m1, m2]
        out.append((f"{NS}/markers", ma, t))
    return out


def expected(n_steps):
    topics = {}
    for k in range(n_steps):
        for topic, msg, t in sample(k):
            topics.setdefault(topic, []).append((t, msg))
    return topics


def write_bag(path, n_steps=400, **kw):
    with Recorder(path, **kw) as rec:
        rec.add_metadata(METADATA_NAME, META)
        for k in range(n_steps):
            for topic, msg, t in sample(k):
                rec.record(topic, msg, t)
    return rec.path


def _f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


def assert_same(ref, other, where, f32=False):
    """Field-by-field exact comparison of an rclpy message with a message decoded by another
    library (mcap-ros2-support dynamic classes, rosbags dataclasses with numpy arrays).
    float32 fields are compared with the float32 rounding of the rclpy value (rclpy keeps the
    Python float it was given, the wire has 4 bytes)."""
    if hasattr(ref, "get_fields_and_field_types"):
        for name, typ in ref.get_fields_and_field_types().items():
            assert hasattr(other, name), f"{where}: missing field {name}"
            is32 = typ == "float" or typ.startswith("sequence<float") or typ.startswith("float[")
            assert_same(getattr(ref, name), getattr(other, name), f"{where}.{name}", is32)
    elif isinstance(ref, bytes) and len(ref) == 1 and not hasattr(other, "__len__"):
        assert int(other) == ref[0], f"{where}: {other!r} != {ref!r}"  # rclpy's scalar `byte`
    elif isinstance(ref, (str, bool, int, float)):
        o = other.item() if hasattr(other, "item") else other
        assert type(o) in (str, bool, int, float), f"{where}: {type(other)}"
        if f32:
            ref = _f32(ref)
        assert o == ref, f"{where}: {o!r} != {ref!r}"
        if isinstance(ref, float):
            assert math.copysign(1, o) == math.copysign(1, ref), f"{where}: sign of zero"
    else:  # sequences (list, array.array, numpy, bytes)
        r, o = list(ref), list(other)
        assert len(r) == len(o), f"{where}: length {len(o)} != {len(r)}"
        for i, (x, y) in enumerate(zip(r, o)):
            assert_same(x, y, f"{where}[{i}]", f32)


def assert_topics_equal(exp, got, label):
    assert sorted(got) == sorted(exp), label
    for topic, msgs in exp.items():
        assert len(got[topic]) == len(msgs), f"{label} {topic}: {len(got[topic])} != {len(msgs)}"
        for i, ((t0, m0), (t1, m1)) in enumerate(zip(msgs, got[topic])):
            assert t1 == t0, f"{label} {topic}[{i}] log time"
            assert_same(m0, m1, f"{label} {topic}[{i}]")


N = 400


@pytest.fixture(scope="module", params=["zstd", "lz4"])
def bag(request, tmp_path_factory):
    path = tmp_path_factory.mktemp(f"bag_{request.param}") / "run.mcap"
    write_bag(path, N, compression=request.param, chunk_size=32 * 1024)
    return path, request.param


def test_file_follows_rosbag2_conventions(bag):
    path, compression = bag
    with open(path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
    assert header.profile == "ros2"
    assert header.library.startswith("eye_orbit_ros")
    assert summary.statistics.chunk_count >= 3 and len(summary.chunk_indexes) == summary.statistics.chunk_count
    assert {c.compression for c in summary.chunk_indexes} == {compression}
    assert summary.statistics.message_count == sum(len(v) for v in expected(N).values())
    schemas = {s.name: s for s in summary.schemas.values()}
    assert set(schemas) == {"sensor_msgs/msg/JointState", "geometry_msgs/msg/QuaternionStamped",
                            "geometry_msgs/msg/Vector3Stamped", "std_msgs/msg/Float64MultiArray",
                            "std_msgs/msg/Float64", "rosgraph_msgs/msg/Clock",
                            "diagnostic_msgs/msg/DiagnosticArray", "visualization_msgs/msg/MarkerArray"}
    for s in schemas.values():
        assert s.encoding == "ros2msg"
    js = schemas["sensor_msgs/msg/JointState"].data.decode()
    share = Path(sys.prefix) / "share"
    sep = "=" * 80
    assert js == ((share / "sensor_msgs/msg/JointState.msg").read_text()
                  + f"\n{sep}\nMSG: std_msgs/Header\n" + (share / "std_msgs/msg/Header.msg").read_text()
                  + f"\n{sep}\nMSG: builtin_interfaces/Time\n" + (share / "builtin_interfaces/msg/Time.msg").read_text())
    marker = schemas["visualization_msgs/msg/MarkerArray"].data.decode()
    deps = [line[5:] for line in marker.splitlines() if line.startswith("MSG: ")]
    assert len(deps) == len(set(deps))  # each dependency once
    assert {"visualization_msgs/Marker", "std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Pose",
            "sensor_msgs/CompressedImage", "visualization_msgs/UVCoordinate",
            "visualization_msgs/MeshFile"} <= set(deps)
    for ch in summary.channels.values():
        assert ch.message_encoding == "cdr"
        qos = yaml.safe_load(ch.metadata["offered_qos_profiles"])
        assert isinstance(qos, list) and qos[0]["history"] == "keep_last"
        assert qos[0]["reliability"] == ("best_effort" if ch.topic == "/clock" else "reliable")
        assert set(qos[0]) >= {"depth", "durability", "deadline", "lifespan", "liveliness",
                               "liveliness_lease_duration", "avoid_ros_namespace_conventions"}
        assert ch.metadata["topic_type_hash"].startswith("RIHS01_")


def test_roundtrip_mcap_ros2(bag):
    path, _ = bag
    b = read_bag(path)
    assert not b.truncated, b.message
    assert_topics_equal(expected(N), b.topics, "mcap")
    assert b.metadata[METADATA_NAME] == META
    eo = b.eye_orbit()
    assert eo["model"] == "coarse" and eo["dt"] == 0.001 and eo["parameters"]["muscle_names"] == MUSCLES
    assert set(META) >= {"model", "parameter_set", "model_hash", "version", "dt", "parameters"}
    assert b.types[f"{NS}/markers"] == "visualization_msgs/msg/MarkerArray"


def test_roundtrip_rosbags(bag, tmp_path):
    """The independent reader: rosbags builds its decoders from the bag's own definitions
    (its type store starts empty), so this checks the concatenated definitions too."""
    from rosbags.highlevel import AnyReader

    path, _ = bag
    d = tmp_path / "rosbag2"
    d.mkdir()
    shutil.copy(path, d / path.name)
    write_rosbag2_metadata_yaml(d / path.name)
    got = {}
    with AnyReader([d]) as reader:
        assert {c.msgdef.format.name for c in reader.connections} == {"MSG"}
        for conn, t, raw in reader.messages():
            got.setdefault(conn.topic, []).append((t, reader.deserialize(raw, conn.msgtype)))
        qos = {c.topic: c.ext.offered_qos_profiles[0] for c in reader.connections}
    assert_topics_equal(expected(N), got, "rosbags")
    assert qos["/clock"].reliability.name == "BEST_EFFORT"
    assert qos[f"{NS}/gaze"].reliability.name == "RELIABLE"


def test_all_standard_types_have_definitions():
    """Every message type of the interface resolves to a full ros2msg definition that the
    rosbags parser accepts, from .msg files or else from introspection."""
    from rosbags.typesys import get_types_from_msg

    for t in ["sensor_msgs/msg/JointState", "geometry_msgs/msg/QuaternionStamped",
              "geometry_msgs/msg/Vector3Stamped", "std_msgs/msg/Float64MultiArray", "std_msgs/msg/Float64",
              "rosgraph_msgs/msg/Clock", "diagnostic_msgs/msg/DiagnosticArray",
              "visualization_msgs/msg/MarkerArray", "builtin_interfaces/msg/Time"]:
        types = get_types_from_msg(msgdefs.full_definition(t), t)
        assert t in types
    text = msgdefs._introspected_text("visualization_msgs/msg/Marker")
    assert "std_msgs/Header header\n" in text and "geometry_msgs/Point[] points\n" in text
    assert "float64 x\n" in msgdefs._introspected_text("geometry_msgs/msg/Vector3")


def test_type_hashes_are_the_ones_rclpy_reports(bag):
    """Every channel's topic_type_hash (the rosbags typestore's RIHS01 of the written
    definition) is the hash rclpy's graph introspection reports for a publisher of that type,
    which is what `ros2 bag record` stores."""
    path, _ = bag
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    recorded = {summary.schemas[ch.schema_id].name: ch.metadata["topic_type_hash"]
                for ch in summary.channels.values()}
    assert len(recorded) == 8
    gen = ros_test_node("type_hash_check", 203 + os.getpid() % 12)  # clear of the other tests' domains
    rclpy, ctx, node = next(gen)
    try:
        for i, (type_name, got) in enumerate(sorted(recorded.items())):
            topic = f"/type_hash_check/t{i}"
            node.create_publisher(msgdefs.message_class(type_name), topic, 1)
            (info,) = [e for e in node.get_publishers_info_by_topic(topic) if e.node_name == "type_hash_check"]
            assert got == str(info.topic_type_hash), type_name
    finally:
        next(gen, None)


def test_qos_profile_string_is_rosbag2s():
    """offered_qos_profiles as rosbag2 (metadata version 9) writes it, and as rosbags parses it."""
    from rosbags.rosbag2.metadata import parse_qos

    text = QosProfile(depth=1, reliability="best_effort").to_yaml()
    assert text == (
        "- history: keep_last\n  depth: 1\n  reliability: best_effort\n  durability: volatile\n"
        "  deadline:\n    sec: 9223372036\n    nsec: 854775807\n"
        "  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: automatic\n"
        "  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n"
        "  avoid_ros_namespace_conventions: false")
    (q,) = parse_qos(text)
    assert q.reliability.name == "BEST_EFFORT" and q.depth == 1 and q.history.name == "KEEP_LAST"


def test_raw_bytes_and_api_edges(tmp_path):
    from rclpy.serialization import serialize_message

    js = sample(3)[0][1]
    with Recorder(tmp_path / "raw", compression="none") as rec:
        rec.record("/a", serialize_message(js), 10, type_name="sensor_msgs/JointState")
        rec.record("/a", serialize_message(js), 20)  # type known from the first message
        with pytest.raises(ValueError):
            rec.record("/b", b"\x00\x01\x00\x00", 5)  # no type for a new topic
        with pytest.raises(ValueError):
            rec.record("/a", Clock(), 30)  # another type on the same topic
        rec.add_metadata("extra", {"n": 3, "s": "x"})
    rec.close()  # second close is a no-op
    assert rec.path.name == "raw.mcap"
    with pytest.raises(RuntimeError):
        rec.record("/a", js, 40)
    b = read_bag(rec.path)
    assert [t for t, _ in b.topics["/a"]] == [10, 20]
    assert b.metadata["extra"] == {"n": "3", "s": "x"}
    with pytest.raises(ValueError):
        Recorder(tmp_path / "x.mcap", compression="bz2")


def _complete_chunk_messages(full_path, cut):
    """Messages (topic, log time) of the chunks that lie entirely before byte `cut`."""
    with open(full_path, "rb") as f:
        summary = make_reader(f).get_summary()
        channels = summary.channels
        out = []
        for ci in summary.chunk_indexes:
            if ci.chunk_start_offset + ci.chunk_length > cut:
                continue
            f.seek(ci.chunk_start_offset)
            chunk = next(StreamReader(f, skip_magic=True, emit_chunks=True).records)
            assert isinstance(chunk, Chunk)
            out += [(channels[r.channel_id].topic, r.log_time) for r in breakup_chunk(chunk)
                    if isinstance(r, Message)]
    return out


def _assert_prefix(b, exp):
    for topic, msgs in b.topics.items():
        for i, (t, m) in enumerate(msgs):
            assert t == exp[topic][i][0]
            assert_same(exp[topic][i][1], m, f"truncated {topic}[{i}]")


def test_truncated_copy(bag, tmp_path):
    path, _ = bag
    data = path.read_bytes()
    cut = int(0.6 * len(data))
    trunc = tmp_path / "cut.mcap"
    trunc.write_bytes(data[:cut])
    b = read_bag(trunc)
    assert b.truncated
    assert "truncated" in b.message and "cut.mcap" in b.message
    complete = _complete_chunk_messages(path, cut)
    assert len(complete) > 0
    assert b.message_count == len(complete), b.message  # all of the complete chunks, nothing else
    assert f"read {len(complete)} messages" in b.message
    _assert_prefix(b, expected(N))
    assert b.metadata[METADATA_NAME] == META  # written before the first chunk
    print("\n" + b.message)


def test_damaged_footer_keeps_every_message(bag, tmp_path):
    """A file cut inside its footer: the data section is whole, so every message is read (in
    file order up to DataEnd) and the message says what is damaged."""
    path, _ = bag
    cut = tmp_path / "nofooter.mcap"
    cut.write_bytes(path.read_bytes()[:-20])
    b = read_bag(cut)
    assert b.truncated and "data section is complete but the summary or footer is damaged" in b.message, b.message
    assert_topics_equal(expected(N), b.topics, "footer cut")
    assert b.metadata[METADATA_NAME] == META


CHILD = textwrap.dedent("""
    import sys, time, signal
    sys.path.insert(0, {test_dir!r})
    from test_mcap_log import sample, META, METADATA_NAME
    from eye_orbit_ros.mcap_log import Recorder
    # what an interactive process has; a shell starts background jobs (e.g. `make test &`) with
    # SIGINT ignored, which the child would inherit
    signal.signal(signal.SIGINT, signal.SIG_IGN if sys.argv[2] == "ignored" else signal.default_int_handler)
    rec = Recorder(sys.argv[1], compression="zstd", chunk_size=8 * 1024)
    if sys.argv[2] in ("handlers", "ignored"):
        rec.install_signal_handlers()
    rec.add_metadata(METADATA_NAME, META)
    k = 0
    while True:
        for topic, msg, t in sample(k):
            rec.record(topic, msg, t)
        k += 1
        if k == 300:
            rec.flush()  # everything so far is in complete chunks
            print("ready", rec.message_count, flush=True)
        if k > 300:
            time.sleep(0.001)
            if k % 20 == 0:
                print("at", k, flush=True)
""")


class _Lines:
    """A child's stdout lines (split into words), read by a thread so that waiting for one can
    time out."""

    def __init__(self, p):
        self._p, self._q = p, queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self._p.stdout:
            self._q.put(line.split())
        self._q.put(None)

    def wait_for(self, accept, what, timeout=60.0):
        end = time.monotonic() + timeout
        while True:
            try:
                words = self._q.get(timeout=max(0.0, end - time.monotonic()))
            except queue.Empty:
                pytest.fail(f"the child did not report {what} within {timeout} s")
            if words is None:
                pytest.fail(f"the child ended before it reported {what}: {_stderr(self._p, 10)}")
            if accept(words):
                return words


def _stderr(p, timeout):
    """The child's stderr once it has ended (its stdout is read by _Lines)."""
    p.wait(timeout=timeout)
    return p.stderr.read()


def _run_child(tmp_path, mode):
    script = tmp_path / "child.py"
    script.write_text(CHILD.format(test_dir=str(Path(__file__).parent)))
    out = tmp_path / "child.mcap"
    p = subprocess.Popen([sys.executable, str(script), str(out), mode], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True,
                         cwd=str(REPO))
    lines = _Lines(p)
    ready = lines.wait_for(lambda w: w[0] == "ready", "ready")
    # a few more chunks, and an open one: 40 steps (280 messages) after the flush
    lines.wait_for(lambda w: w[0] == "at" and int(w[1]) >= 340, "step 340")
    return p, out, int(ready[1]), lines


def test_sigkill_mid_run(tmp_path):
    p, out, n_ready, _ = _run_child(tmp_path, "plain")
    p.kill()
    p.wait(timeout=10)
    b = read_bag(out)
    assert b.truncated, b.message
    assert b.message_count >= n_ready
    assert b.chunks > 10
    _assert_prefix(b, expected(b.message_count // 7 + 10))
    assert b.metadata[METADATA_NAME] == META
    print("\n" + b.message)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_leaves_complete_bag(tmp_path, sig):
    p, out, n_ready, _ = _run_child(tmp_path, "handlers")
    p.send_signal(sig)
    err = _stderr(p, 20)
    # the signal still ends the process: default action for SIGTERM, KeyboardInterrupt for SIGINT
    # (an unhandled KeyboardInterrupt also ends Python with -SIGINT)
    assert p.returncode == -sig, err
    assert sig == signal.SIGTERM or "KeyboardInterrupt" in err
    b = read_bag(out)
    assert not b.truncated, b.message
    assert b.message_count > n_ready
    _assert_prefix(b, expected(b.message_count // 7 + 10))


def test_an_ignored_sigint_stays_ignored(tmp_path):
    """A process that ignores SIGINT (a background job) keeps recording through one; SIGTERM
    still closes the bag and ends it."""
    p, out, n_ready, lines = _run_child(tmp_path, "ignored")
    p.send_signal(signal.SIGINT)
    # the child has handled the signal once it has written again after it; two reports more
    at = int(lines.wait_for(lambda w: w[0] == "at", "a step after SIGINT")[1])
    lines.wait_for(lambda w: w[0] == "at" and int(w[1]) > at, "a second step after SIGINT")
    assert p.poll() is None
    p.send_signal(signal.SIGTERM)
    err = _stderr(p, 20)
    assert p.returncode == -signal.SIGTERM, err
    b = read_bag(out)
    assert not b.truncated, b.message
    assert b.message_count > n_ready


def test_recording_cost(tmp_path):
    """Cost of recording the node's default output: 5 topics at 200 Hz (not a timed assertion)."""
    steps = 2000  # 10 s of simulated time
    msgs = [s[:5] for s in (sample(k) for k in range(steps))]
    for label, comp in [("zstd", "zstd"), ("lz4", "lz4"), ("none", "none")]:
        rec = Recorder(tmp_path / f"cost_{label}.mcap", compression=comp)
        t0 = time.perf_counter()
        for step in msgs:
            for topic, msg, t in step:
                rec.record(topic, msg, t)
        rec.close()
        dt = time.perf_counter() - t0
        n = 5 * steps
        print(f"\nrecording cost ({label}): {n / dt:,.0f} messages/s, {1e6 * dt / n:.1f} us/message, "
              f"{1e3 * dt / 10.0:.1f} ms per simulated second at 200 Hz x 5 topics, "
              f"{rec.bytes_written / 1024:.0f} KiB")
        assert read_bag(rec.path, decode=False).message_count == n


def test_signal_during_record_is_deferred(tmp_path):
    """A signal that interrupts record() on the main thread closes the bag only after that
    message is written, then reaches the previous handler."""
    calls = []
    old = signal.signal(signal.SIGUSR1, lambda s, f: calls.append(s))
    try:
        rec = Recorder(tmp_path / "deferred.mcap")
        rec.install_signal_handlers(signals=(signal.SIGUSR1,))
        rec.record("/clock", Clock(), 1)
        rec._acquire()  # as if inside record()
        rec._on_signal(signal.SIGUSR1, None)
        assert not rec.closed and calls == []
        rec._release()
        assert rec.closed and calls == [signal.SIGUSR1]
        assert signal.getsignal(signal.SIGUSR1) != rec._on_signal
        os.kill(os.getpid(), signal.SIGUSR1)  # handled by the restored previous handler
        end = time.monotonic() + 10.0  # Python runs it on this thread between bytecodes
        while len(calls) < 2 and time.monotonic() < end:
            time.sleep(0.001)
        assert calls == [signal.SIGUSR1, signal.SIGUSR1]
        b = read_bag(rec.path)
        assert not b.truncated and len(b.topics["/clock"]) == 1
    finally:
        signal.signal(signal.SIGUSR1, old)


class _Interrupted(Exception):
    pass


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_signal_whose_exception_was_lost_is_repeated_by_the_next_record(tmp_path):
    """A signal that lands while Python runs a finalizer (__del__, a weakref callback) closes the
    bag, but the exception the previous handler raises there (KeyboardInterrupt for SIGINT) is
    printed and dropped by Python. The program's next record() then delivers the signal again
    instead of failing with "recorder is closed"."""
    calls = []

    def previous(s, f):
        calls.append(s)
        raise _Interrupted

    old = signal.signal(signal.SIGUSR1, previous)
    try:
        rec = Recorder(tmp_path / "lost.mcap")
        rec.install_signal_handlers(signals=(signal.SIGUSR1,))
        rec.record("/clock", Clock(), 1)

        class Finalized:
            def __del__(self):
                os.kill(os.getpid(), signal.SIGUSR1)
                for _ in range(1000):  # the handler runs between these bytecodes
                    pass

        obj = Finalized()
        del obj
        assert rec.closed and calls == [signal.SIGUSR1]  # closed; the exception was swallowed
        with pytest.raises(_Interrupted):
            rec.record("/clock", Clock(), 2)
        assert calls == [signal.SIGUSR1, signal.SIGUSR1]
        b = read_bag(rec.path)
        assert not b.truncated and len(b.topics["/clock"]) == 1
        with pytest.raises(RuntimeError, match="closed"):  # repeated once, then the plain error
            rec.record("/clock", Clock(), 3)
        assert len(calls) == 2
        rec.close()  # still safe
    finally:
        signal.signal(signal.SIGUSR1, old)
