"""activation_player: publish activation commands from a CSV file or from an MCAP bag.

Drives the eye_dynamics node with a prepared or recorded activation history (Float64MultiArray,
one value per muscle in `muscle_names` order, on `topic`), paced by the simulation clock
(`clock: sim`, the node's /clock: a row is published when the simulation has advanced by its
time since the player's first /clock message) or by wall time (`clock: wall`: a row is
published `time / rate_scale` wall seconds after the start). Exits when the sequence is done
(unless `loop`), on SIGINT/SIGTERM quietly.

CSV: a header row with `time` (s, strictly increasing, from 0) and one column per muscle (every
muscle of `muscle_names`, any order); values finite, in [0, 1]. `#` lines and blank lines are
skipped. A bag gives the activation history its commands define (zero-order hold from the
bag's resting activations at t = 0; eye_orbit_core.node_bag.command_timeline).

Loading and validation need no ROS (rclpy is imported in main()), so they are unit-testable.
"""
from __future__ import annotations

import csv
import math
import signal
import sys
import time
from pathlib import Path

DEFAULT_MUSCLES = ["LR", "MR", "SR", "IR"]  # the node's order for the four recti
DEFAULT_TOPIC = "/eye_dynamics/activations"


class SourceError(Exception):
    """A source file the player refuses; the message names the file, row and column."""


def load_csv(path, muscles=DEFAULT_MUSCLES):
    """CSV -> (times s, rows in `muscles` order). Raises SourceError naming row/column."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SourceError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise SourceError(f"{path}: cannot read ({e})") from None
    lines = [(i, ln) for i, ln in enumerate(text.splitlines(), 1) if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise SourceError(f"{path}: empty (needs a header row `time,{','.join(muscles)}` and data rows)")
    rows = list(csv.reader([ln for _, ln in lines]))
    numbers = [i for i, _ in lines]
    header = [h.strip() for h in rows[0]]
    hline = numbers[0]
    if "time" not in header:
        raise SourceError(f"{path}: row {hline}: the header row must name a `time` column and the muscles "
                          f"({', '.join(muscles)}); got {rows[0]}")
    seen = set()
    for h in header:
        if h in seen:
            raise SourceError(f"{path}: row {hline}: column {h!r} appears twice")
        seen.add(h)
        if h != "time" and h not in muscles:
            raise SourceError(f"{path}: row {hline}: unknown column {h!r} (known: time, {', '.join(muscles)})")
    missing = [m for m in muscles if m not in seen]
    if missing:
        raise SourceError(f"{path}: row {hline}: no column for {', '.join(missing)} (every muscle of "
                          f"muscle_names {muscles} needs one: an array command sets all of them)")
    col = {h: j for j, h in enumerate(header)}
    times, out = [], []
    for line, row in zip(numbers[1:], rows[1:]):
        if len(row) != len(header):
            raise SourceError(f"{path}: row {line}: {len(row)} fields, the header has {len(header)}")
        vals = {}
        for h, j in col.items():
            try:
                v = float(row[j])
            except ValueError:
                raise SourceError(f"{path}: row {line}, column {h!r}: {row[j].strip()!r} is not a number") from None
            if not math.isfinite(v):
                raise SourceError(f"{path}: row {line}, column {h!r}: {v} is not finite")
            if h != "time" and not 0.0 <= v <= 1.0:
                raise SourceError(f"{path}: row {line}, column {h!r}: activation {v:g} is outside [0, 1]")
            vals[h] = v
        t = vals["time"]
        if t < 0.0:
            raise SourceError(f"{path}: row {line}, column 'time': {t:g} s is negative")
        if times and t <= times[-1]:
            raise SourceError(f"{path}: row {line}, column 'time': {t:g} s is not after the previous row's "
                              f"{times[-1]:g} s (times must increase)")
        times.append(t)
        out.append([vals[m] for m in muscles])
    if not times:
        raise SourceError(f"{path}: a header but no data rows")
    return times, out


def load_bag(path, muscles=DEFAULT_MUSCLES):
    """MCAP bag -> (times s, rows in `muscles` order): the bag's commanded activation history."""
    from eye_orbit_core.bag import BagError, open_bag
    from eye_orbit_core.node_bag import command_timeline, find_topics, read_commands
    try:
        p, bag = open_bag(path)
        md = bag.eye_orbit()
        commands = read_commands(p, find_topics(bag.topics))
        if not commands:
            raise SourceError(f"{p}: no activation commands (topics ending in /activations or /activation/<muscle>)")
        bag_muscles = list(md.get("muscles") or [])
        rest = md.get("rest_activations")
        if not bag_muscles or rest is None:
            raise SourceError(f"{p}: the eye_orbit metadata lacks muscles / rest_activations, which the "
                              "per-muscle commands and the start state need")
        ts, rows = command_timeline(commands, bag_muscles, rest)
    except BagError as e:
        raise SourceError(str(e)) from None
    missing = [m for m in muscles if m not in bag_muscles]
    if missing:
        raise SourceError(f"{p}: muscle_names {missing} are not muscles of the bag ({bag_muscles})")
    idx = [bag_muscles.index(m) for m in muscles]
    return [t * 1e-9 for t in ts.tolist()], [[float(r[i]) for i in idx] for r in rows]


def load_source(path, muscles=DEFAULT_MUSCLES):
    """By extension: .csv or .mcap (or a rosbag2 directory holding one .mcap)."""
    p = Path(path)
    if p.suffix.lower() == ".csv":
        return load_csv(p, muscles)
    if p.suffix.lower() == ".mcap" or p.is_dir():
        return load_bag(p, muscles)
    raise SourceError(f"source {str(path)!r}: expected a .csv or .mcap file")


class Schedule:
    """Which rows are due at a time (s since the start), with looping: iteration k plays the
    rows at k * period + time, period = the last row's time (> 0 needed to loop)."""

    def __init__(self, times, rows, loop):
        self.times, self.rows, self.loop = times, rows, loop
        self.period = times[-1]
        self.i, self.k = 0, 0

    @property
    def done(self):
        return self.i >= len(self.times)

    def next_time(self):
        return None if self.done else self.k * self.period + self.times[self.i]

    def due(self, now):
        out = []
        while not self.done and self.next_time() <= now + 1e-12:
            out.append(self.rows[self.i])
            self.i += 1
            if self.done and self.loop:  # the next pass's first row follows at once if its time is 0
                self.i, self.k = 0, self.k + 1
        return out

    def restart(self):
        self.i, self.k = 0, 0


def main(argv=None):
    """Entry point of `ros2 run eye_orbit_ros activation_player`; exit 0 done / interrupted, 2 on bad input."""
    import rclpy
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    from rclpy.duration import Duration
    from rclpy.exceptions import ParameterException, ROSInterruptException
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    from eye_orbit_ros.shutdown import shutdown_rclpy

    stop = {"sig": None}

    def on_signal(signum, frame):
        stop["sig"] = signum

    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    prev = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    node = Node("activation_player")
    log = node.get_logger()

    def declare(name, default, text, **kw):
        try:
            return node.declare_parameter(name, default, ParameterDescriptor(description=text, read_only=True, **kw)).value
        except ParameterException as e:  # wrong type or out of range: one line, not a traceback
            raise SourceError(f"parameter {name}: {e}") from None

    code = 0
    try:
        source = declare("source", "", "activation source: a .csv (time + one column per muscle) or an .mcap bag")
        topic = declare("topic", DEFAULT_TOPIC, "topic of the Float64MultiArray commands")
        clock = declare("clock", "sim", "pacing: sim (the /clock topic) or wall (steady wall clock)")
        rate_scale = declare("rate_scale", 1.0, "wall pacing: a row at time t is published t / rate_scale s after the start",
                             floating_point_range=[FloatingPointRange(from_value=1e-3, to_value=1e3, step=0.0)])
        loop = declare("loop", False, "start again after the last row (period = the last row's time)")
        muscles = declare("muscle_names", list(DEFAULT_MUSCLES), "order of the values in the array (the node's muscle_names)")
        wait_subs = declare("wait_for_subscribers", 1, "start once the topic has this many subscribers (0: at once)",
                            integer_range=[IntegerRange(from_value=0, to_value=100, step=1)])
        if clock not in ("sim", "wall"):
            raise SourceError(f"parameter clock must be 'sim' or 'wall', got {clock!r}")
        if not source:
            raise SourceError("parameter source is required (-p source:=FILE.csv or FILE.mcap)")
        if not muscles or len(set(muscles)) != len(muscles):
            raise SourceError(f"parameter muscle_names must be distinct names, got {list(muscles)}")
        times, rows = load_source(source, list(muscles))
        if loop and times[-1] <= 0.0:
            raise SourceError(f"{source}: loop needs rows after t = 0 (the last row's time is the loop period)")
        sched = Schedule(times, rows, loop)
        pub = node.create_publisher(Float64MultiArray, topic, QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        n = len(muscles)
        log.info(f"{len(times)} rows from {source} ({times[-1]:g} s) to {topic} in order {list(muscles)}, "
                 f"clock {clock}" + (f", rate_scale {rate_scale:g}" if clock == "wall" else "") + (", looping" if loop else ""))

        def publish(values):
            msg = Float64MultiArray(data=[float(v) for v in values])
            msg.layout.dim = [MultiArrayDimension(label="muscle", size=n, stride=n)]
            pub.publish(msg)

        if wait_subs > 0:
            log.info(f"waiting for {wait_subs} subscriber(s) on {topic}")
            while stop["sig"] is None and pub.get_subscription_count() < wait_subs:
                rclpy.spin_once(node, timeout_sec=0.05)
        waiting_since = time.monotonic()
        sim = {"base": None, "now": None}

        def on_clock(msg):
            t = msg.clock.sec + 1e-9 * msg.clock.nanosec
            if sim["now"] is not None and t < sim["now"]:
                log.warning(f"simulation clock went back from {sim['now']:.6f} s to {t:.6f} s (node reset?): "
                            "restarting the sequence")
                sim["base"] = None
                sched.restart()
            if sim["base"] is None:
                sim["base"] = t
            sim["now"] = t
            for values in sched.due(t - sim["base"]):
                publish(values)

        if clock == "sim":
            node.create_subscription(Clock, "/clock", on_clock,  # best effort hears any publisher
                                     QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
            log.info("paced by /clock (row times count from the first /clock message)")
        start = time.monotonic()
        while stop["sig"] is None and not sched.done:
            if clock == "wall":
                now = (time.monotonic() - start) * rate_scale
                for values in sched.due(now):
                    publish(values)
                nxt = sched.next_time()
                wait = 0.05 if nxt is None else min(0.05, max(0.0, (nxt - now) / rate_scale))
                rclpy.spin_once(node, timeout_sec=wait)
            else:
                rclpy.spin_once(node, timeout_sec=0.05)
                if sim["now"] is None and time.monotonic() - waiting_since > 10.0:
                    waiting_since = time.monotonic()
                    log.info("no /clock message yet (is eye_dynamics running with publish_clock true?)")
        if stop["sig"] is not None:
            log.info(f"interrupted ({signal.Signals(stop['sig']).name}); {sched.i} rows of this pass published")
        else:
            pub.wait_for_all_acked(timeout=Duration(seconds=2.0))
            log.info(f"done: {len(times)} rows published")
    except SourceError as e:
        log.error(str(e))  # one line on stderr (and in the ROS log)
        code = 2
    except (KeyboardInterrupt, ROSInterruptException):  # a signal before our handlers took over
        pass
    finally:
        node.destroy_node()
        shutdown_rclpy()
        for s, h in prev.items():
            signal.signal(s, h)
    return code


if __name__ == "__main__":
    sys.exit(main())
