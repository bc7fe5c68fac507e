"""activation_player: CSV/bag loading and validation, and the installed executable publishing
a CSV (wall clock and sim clock) to a subscriber in this test.

The executable checks need install/ from `scripts/setup.sh` (colcon): skipped locally when it
is missing, failed in CI (as test/test_packaging.py). This module uses its own ROS domain.
"""
import os
import signal
import subprocess
import threading
import time

import pytest

from conftest import INSTALLED, require_installed, ros_test_node
from eye_orbit_ros.activation_player import Schedule, SourceError, load_csv, load_source

EXE = INSTALLED / "activation_player"
# per run and disjoint from test_ros_node.py's domains (20-99, 120-202), so no other test's /clock
# reaches the player; 215-232 are valid on Linux and clear of the ephemeral ports
DOMAIN = 215 + os.getpid() % 17
M = ["LR", "MR", "SR", "IR"]

ROWS = [(0.0, 0.30, 0.24, 0.26, 0.23), (0.1, 0.40, 0.17, 0.26, 0.23),
        (0.2, 0.32, 0.22, 0.26, 0.23), (0.3, 0.28, 0.24, 0.30, 0.20)]


def write_csv(path, rows=ROWS, header="time,LR,MR,SR,IR"):
    path.write_text(header + "\n" + "\n".join(",".join(f"{v:g}" for v in r) for r in rows) + "\n")
    return path


# ---------------------------------------------------------------- loading (no ROS)

def test_load_csv_orders_columns(tmp_path):
    p = tmp_path / "a.csv"
    p.write_text("# a comment\nMR, time ,IR,SR,LR\n0.2,0,0.4,0.3,0.1\n\n0.25,0.5,0.4,0.3,0.15\n")
    times, rows = load_csv(p, M)
    assert times == [0.0, 0.5]
    assert rows == [[0.1, 0.2, 0.3, 0.4], [0.15, 0.25, 0.3, 0.4]]


@pytest.mark.parametrize("text, match", [
    ("LR,MR,SR,IR\n0.1,0.1,0.1,0.1\n", r"row 1: the header row must name a `time` column"),
    ("0,0.1,0.1,0.1,0.1\n", r"row 1: the header row must name a `time` column"),
    ("time,LR,MR,SR,IR,XX\n0,0.1,0.1,0.1,0.1,0.1\n", r"row 1: unknown column 'XX'"),
    ("time,LR,MR,SR\n0,0.1,0.1,0.1\n", r"row 1: no column for IR"),
    ("time,LR,LR,MR,SR,IR\n0,0.1,0.1,0.1,0.1,0.1\n", r"column 'LR' appears twice"),
    ("time,LR,MR,SR,IR\n0,0.1,0.1,0.1,0.1\n0.1,0.1,1.2,0.1,0.1\n", r"row 3, column 'MR': activation 1.2 is outside \[0, 1\]"),
    ("time,LR,MR,SR,IR\n0,0.1,nan,0.1,0.1\n", r"row 2, column 'MR': nan is not finite"),
    ("time,LR,MR,SR,IR\n0,0.1,0.1,x,0.1\n", r"row 2, column 'SR': 'x' is not a number"),
    ("time,LR,MR,SR,IR\n0.2,0.1,0.1,0.1,0.1\n0.1,0.1,0.1,0.1,0.1\n", r"row 3, column 'time': 0.1 s is not after the previous row's 0.2 s"),
    ("time,LR,MR,SR,IR\n0,0.1,0.1,0.1,0.1\n0,0.1,0.1,0.1,0.1\n", r"row 3, column 'time': 0 s is not after"),
    ("time,LR,MR,SR,IR\n-1,0.1,0.1,0.1,0.1\n", r"row 2, column 'time': -1 s is negative"),
    ("time,LR,MR,SR,IR\n0,0.1,0.1,0.1\n", r"row 2: 4 fields, the header has 5"),
    ("time,LR,MR,SR,IR\n", r"a header but no data rows"),
    ("", r"empty"),
])
def test_csv_validation_errors(tmp_path, text, match):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(SourceError, match=match) as e:
        load_csv(p, M)
    assert str(p) in str(e.value)


def test_source_kinds(tmp_path):
    with pytest.raises(SourceError, match="no such file"):
        load_source(tmp_path / "missing.csv", M)
    with pytest.raises(SourceError, match="expected a .csv or .mcap"):
        load_source(tmp_path / "x.txt", M)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"hello")
    with pytest.raises(SourceError, match="not an MCAP file"):
        load_source(junk, M)


def test_load_bag_commands(tmp_path):
    """A bag's commands become the zero-order-hold history from its resting activations,
    reordered to muscle_names."""
    pytest.importorskip("rclpy")
    from std_msgs.msg import Float64, Float64MultiArray
    from eye_orbit_ros.mcap_log import Recorder, eye_orbit_metadata
    p = tmp_path / "b.mcap"
    with Recorder(p) as rec:
        rec.add_metadata("eye_orbit", eye_orbit_metadata(model="coarse", parameter_set="calibrated", model_hash="x",
                                                         dt=0.001, parameters={}, muscles=M,
                                                         rest_activations=[0.28, 0.24, 0.26, 0.23]))
        rec.record("/eye_dynamics/activations", Float64MultiArray(data=[0.4, 0.1, 0.26, 0.23]), 5_000_000)
        rec.record("/eye_dynamics/activation/MR", Float64(data=0.2), 20_000_000)
    times, rows = load_source(p, ["MR", "LR", "SR", "IR"])
    assert times == [0.0, 0.005, 0.02]
    assert rows == [[0.24, 0.28, 0.26, 0.23], [0.1, 0.4, 0.26, 0.23], [0.2, 0.4, 0.26, 0.23]]


def test_schedule_loop():
    s = Schedule([0.0, 1.0, 2.0], ["a", "b", "c"], loop=True)
    assert s.due(0.0) == ["a"] and s.due(1.5) == ["b"]
    assert s.due(2.0) == ["c", "a"]  # the next pass starts where this one ends
    assert s.due(3.0) == ["b"] and not s.done
    s = Schedule([0.0, 1.0], ["a", "b"], loop=False)
    assert s.due(5.0) == ["a", "b"] and s.done


# ---------------------------------------------------------------- the installed executable

def _require_exe():
    require_installed(EXE)


@pytest.fixture(scope="module")
def ros():
    yield from ros_test_node("activation_player_test", DOMAIN)


def _start(*params):
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN))
    cmd = [str(EXE), "--ros-args"] + [a for p in params for a in ("-p", p)]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _subscribe(ros, topic, sink):
    rclpy, ctx, node = ros
    from std_msgs.msg import Float64MultiArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    return node.create_subscription(Float64MultiArray, topic, lambda m: sink.append((time.monotonic(), list(m.data))),
                                    QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))


def _spin_until_exit(ros, proc, timeout, each=None):
    rclpy, ctx, node = ros
    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    end = time.monotonic() + timeout
    try:
        while proc.poll() is None and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
            if each:
                each()
        for _ in range(20):  # late deliveries
            ex.spin_once(timeout_sec=0.01)
    finally:
        ex.remove_node(node)
    if proc.poll() is None:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"activation_player did not exit within {timeout} s:\n{out}\n{err}")
    return proc.communicate()


def test_player_wall_clock_publishes_rows_in_order(ros, tmp_path):
    _require_exe()
    csv_path = write_csv(tmp_path / "rows.csv")
    got = []
    sub = _subscribe(ros, "/player_test/wall", got)
    try:
        proc = _start(f"source:={csv_path}", "clock:=wall", "topic:=/player_test/wall", "rate_scale:=1.0")
        out, err = _spin_until_exit(ros, proc, timeout=60)
    finally:
        ros[2].destroy_subscription(sub)
    assert proc.returncode == 0, out + err
    assert [v for _, v in got] == [list(r[1:]) for r in ROWS], err
    span = got[-1][0] - got[0][0]
    assert span >= 0.8 * (ROWS[-1][0] - ROWS[0][0]), f"rows came {span:.3f} s apart in all: not paced"
    assert "Traceback" not in err


def test_player_sim_clock_waits_for_clock(ros, tmp_path):
    """With clock: sim, no row is published before /clock has advanced by its time."""
    _require_exe()
    from rosgraph_msgs.msg import Clock
    from builtin_interfaces.msg import Time
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    csv_path = write_csv(tmp_path / "rows.csv")
    node = ros[2]
    clock_pub = node.create_publisher(Clock, "/clock", QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
    got, state = [], {"t": 0.0, "last": 0.0}
    sub = node.create_subscription(
        __import__("std_msgs.msg", fromlist=["Float64MultiArray"]).Float64MultiArray, "/player_test/sim",
        lambda m: got.append((state["t"], list(m.data))), 100)

    def tick():  # 10 ms of simulated time per 20 ms of wall time, once the player listens
        if time.monotonic() - state["last"] >= 0.02:
            state["last"] = time.monotonic()
            if clock_pub.get_subscription_count() and node.count_publishers("/player_test/sim"):
                state["t"] += 0.01
            sec = int(state["t"])
            clock_pub.publish(Clock(clock=Time(sec=sec, nanosec=int(round((state["t"] - sec) * 1e9)))))
    try:
        proc = _start(f"source:={csv_path}", "clock:=sim", "topic:=/player_test/sim")
        out, err = _spin_until_exit(ros, proc, timeout=90, each=tick)
    finally:
        node.destroy_subscription(sub)
        node.destroy_publisher(clock_pub)
    assert proc.returncode == 0, out + err
    assert [v for _, v in got] == [list(r[1:]) for r in ROWS], err
    # each row arrives once the clock has advanced by its time from the player's first /clock message
    first = got[0][0]
    for (t_sent, _), row in zip(got, ROWS):
        assert t_sent - first >= row[0] - 0.0105, (t_sent, row[0], got)


def test_player_bad_csv_exits_2_naming_row_and_column(tmp_path):
    _require_exe()
    bad = tmp_path / "bad.csv"
    bad.write_text("time,LR,MR,SR,IR\n0,0.1,0.1,0.1,0.1\n0.1,0.1,1.5,0.1,0.1\n")
    proc = _start(f"source:={bad}", "clock:=wall")
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 2, out + err
    assert "row 3, column 'MR'" in err and "Traceback" not in err
    proc = _start(f"source:={bad}", "clock:=later")
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 2 and "clock must be 'sim' or 'wall'" in err, out + err


class _Stderr:
    """A running process's stderr lines (its ROS log), read by a thread so that a test can wait
    for a line with a timeout."""

    def __init__(self, proc):
        self.proc, self.lines, self._eof, self._cv = proc, [], False, threading.Condition()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self):
        for line in self.proc.stderr:
            with self._cv:
                self.lines.append(line)
                self._cv.notify_all()
        with self._cv:
            self._eof = True
            self._cv.notify_all()

    def wait_for(self, text, timeout):
        def seen():
            return any(text in ln for ln in self.lines)
        with self._cv:
            self._cv.wait_for(lambda: seen() or self._eof, timeout=timeout)
            if not seen():
                pytest.fail(f"no log line with {text!r} within {timeout} s:\n{''.join(self.lines)}")

    def finish(self, timeout):
        """(stdout, stderr) once the process has ended."""
        self.proc.wait(timeout=timeout)
        self._thread.join(timeout=10)
        return self.proc.stdout.read(), "".join(self.lines)


def test_player_sigint_is_quiet(tmp_path):
    _require_exe()
    csv_path = write_csv(tmp_path / "rows.csv")
    for sig in (signal.SIGINT, signal.SIGTERM):
        proc = _start(f"source:={csv_path}", "clock:=sim", "topic:=/player_test/nobody")  # waits for a subscriber
        err = _Stderr(proc)
        err.wait_for("waiting for 1 subscriber(s) on /player_test/nobody", timeout=60)  # its handlers are set
        assert proc.poll() is None
        proc.send_signal(sig)
        out, text = err.finish(timeout=30)
        assert proc.returncode == 0, out + text
        assert "Traceback" not in text and "KeyboardInterrupt" not in text, text
        assert f"interrupted ({sig.name})" in text, text


def test_player_loop_repeats_until_signalled(ros, tmp_path):
    _require_exe()
    csv_path = write_csv(tmp_path / "rows.csv")
    got = []
    sub = _subscribe(ros, "/player_test/loop", got)
    proc = _start(f"source:={csv_path}", "clock:=wall", "topic:=/player_test/loop", "loop:=true", "rate_scale:=4.0")
    sent = {"done": False}

    def each():
        if len(got) >= 2 * len(ROWS) + 1 and not sent["done"]:
            sent["done"] = True
            proc.send_signal(signal.SIGINT)
    try:
        out, err = _spin_until_exit(ros, proc, timeout=60, each=each)
    finally:
        ros[2].destroy_subscription(sub)
    assert sent["done"], f"only {len(got)} rows before the player exited: {err}"
    assert proc.returncode == 0 and "Traceback" not in err, out + err
    values = [v for _, v in got]
    expected = [list(r[1:]) for r in ROWS]
    assert values[:2 * len(ROWS) + 1] == expected + expected + expected[:1]
