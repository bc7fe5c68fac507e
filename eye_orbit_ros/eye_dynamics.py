"""ROS 2 node `eye_dynamics`: the FE eye orbit (eye_orbit_core.simulation.Simulation) stepped in
real-time-scaled steps, with the interface of ../shared/spec/ros_interface.md.

The node is a translation layer: messages -> Simulation.set_activations, Simulation.step /
outputs -> messages (and the built-in MCAP recorder). Threads:

* the physics thread owns the Simulation: it applies pending commands, steps, paces itself on a
  steady clock at `real_time_factor`, publishes and records. It is the only thread that touches
  the Simulation, so a Newton solve (20 ms to seconds) never races with a callback;
* a single-threaded executor (main thread) serves subscriptions, services, parameters and the
  1 Hz diagnostics while a step computes. Callbacks only validate and queue (latest value per
  topic wins, bounded memory), or hand a request to the physics thread and await it (async
  service callbacks, so the executor is never blocked).
"""
import math
import re
import sys
import threading
import time
from collections import deque
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

import rclpy
from rcl_interfaces.msg import (FloatingPointRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.task import Future

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, QuaternionStamped, Vector3Stamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Float64, Float64MultiArray, MultiArrayDimension
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import Marker, MarkerArray

NODE_NAME = "eye_dynamics"
MAX_LAG_S = 0.5          # wall seconds behind schedule after which pacing re-anchors (no long bursts)
WARN_THROTTLE_S = 2.0    # throttled warnings: at most one per problem every 2 s
WARN_RTF_FRACTION = 0.9  # diagnostics WARN below 90 % of the target real-time factor
RTF_WINDOW_S = 5.0       # measured real-time factor: over the paced step starts of the last 5 s (at least 3)
_MUSCLE_TOPIC = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")


class StartupError(Exception):
    """A bad parameter or set-up problem found at start: printed as one line, exit code 2."""


def _ns(t):
    """Simulation time (s) -> integer ns (log times, stamps)."""
    return int(round(t * 1e9))


def _stamp(t_ns):
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nsec)


def _float_range(lo, hi):
    return [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]


def default_log_path(path, now=None):
    """log.path -> the .mcap file of this run: '' = bags/eye_dynamics_<timestamp>.mcap; a directory
    (existing, or ending in '/') gets the timestamped file inside it; else the path itself."""
    stamp = (now or datetime.now(timezone.utc)).strftime("%Y%m%dT%H%M%SZ")
    name = f"{NODE_NAME}_{stamp}.mcap"
    if not path:
        return Path("bags") / name
    if path.endswith("/") or Path(path).is_dir():
        return Path(path) / name
    p = Path(path)
    return p if p.suffix == ".mcap" else p.with_name(p.name + ".mcap")


def rotated_log_path(first, index):
    """The bag after the index-th reset: <stem>_<index>.mcap beside the first."""
    return first.with_name(f"{first.stem}_{index}{first.suffix}")


class MusclePaths:
    """Muscle centre lines for the markers: each muscle's nodes binned by their reference position
    between origin and insertion; a line point is the mean current position of one bin."""

    BINS = 12

    def __init__(self, model):
        mesh = model.mesh
        self.bins = {}
        for m in model.muscles:
            nodes = np.unique(model._muscle_asm[m].tets)
            o = mesh.nodes[mesh.node_sets[f"{m}_origin"]].mean(axis=0)
            i = mesh.nodes[mesh.node_sets[f"{m}_insertion"]].mean(axis=0)
            do = np.linalg.norm(mesh.nodes[nodes] - o, axis=1)
            di = np.linalg.norm(mesh.nodes[nodes] - i, axis=1)
            s = do / (do + di)
            k = np.minimum((s * self.BINS).astype(int), self.BINS - 1)
            self.bins[m] = [nodes[k == b] for b in range(self.BINS) if np.any(k == b)]

    def points(self, model, state, origin):
        u, _, _ = model.problem.node_fields(state, dynamic=False)
        x = model.mesh.nodes + u - origin
        return {m: [x[b].mean(axis=0) for b in bins] for m, bins in self.bins.items()}


class EyeDynamics(Node):
    """The node. Construction declares and checks the parameters, builds the Simulation (first
    start on a model computes its resting equilibrium, ~30 s on coarse, then cached), creates the
    interface and starts the physics thread (unless `autostart=False`, for benchmarks)."""

    def __init__(self, autostart=True, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        from eye_orbit_core import config as config_mod
        from eye_orbit_core.simulation import Simulation, model_spec

        ro = dict(read_only=True)
        self._declare("model", "coarse", "preset name (coarse, paper) or path to a model YAML", **ro)
        self._declare("parameter_set", "calibrated", "calibrated, seed, or a parameter YAML path", **ro)
        self._declare("eye", "left", "left or right (right mirrors the geometry)", **ro)
        model, pset, eye = (self._p(n) for n in ("model", "parameter_set", "eye"))
        if eye not in ("left", "right"):
            raise StartupError(f"parameter eye must be 'left' or 'right', got {eye!r}")
        try:
            spec = model_spec(model)
            cfg = config_mod.load(pset)
        except (ValueError, OSError, KeyError) as e:
            raise StartupError(f"parameter model/parameter_set: {e}") from None
        dt_default = float(spec["dt"] if spec["dt"] is not None else cfg["dynamics"]["dt"])
        self._declare("dt", dt_default, "integrator step, s", rng=(1e-5, 1e-2), **ro)
        self._declare("real_time_factor", 1.0, "simulated s per wall s; 0 = as fast as possible",
                      rng=(0.0, 100.0))
        self._declare("output_rate_hz", 200.0, "state topics rate in simulated time, (0, 1000] Hz",
                      rng=(0.0, 1000.0))
        self._declare("publish_clock", True, "publish /clock (the node is the time source)", **ro)
        self._declare("start_paused", False, "start paused (use ~/pause false or ~/step)", **ro)
        self._declare("joint_names", [f"{eye}_eye_yaw", f"{eye}_eye_pitch", f"{eye}_eye_roll"],
                      "Fick yaw, pitch, roll joint names", **ro)
        self._declare("frame_id", f"{eye}_orbit", "orbit frame of all stamped outputs", **ro)
        self._declare("command_timeout", 0.0, "simulated s without a command before timeout_behavior; 0 = never",
                      rng=(0.0, 3600.0))
        self._declare("timeout_behavior", "hold", "hold (keep last command) or rest (resting activations)")
        self._declare("log.enabled", False, "built-in MCAP recorder", **ro)
        self._declare("log.path", "", "bag file, or a directory (ends with '/') for a timestamped file; "
                      "'' = bags/eye_dynamics_<timestamp>.mcap", **ro)
        self._declare("log.compression", "zstd", "zstd, lz4 or none", **ro)
        self._declare("publish_markers", False, "publish ~/markers (globe, line of sight, muscle paths)")

        rate = self._p("output_rate_hz")
        if not rate > 0.0:
            raise StartupError(f"parameter output_rate_hz must be in (0, 1000] Hz, got {rate}")
        if self._p("timeout_behavior") not in ("hold", "rest"):
            raise StartupError(f"parameter timeout_behavior must be 'hold' or 'rest', got {self._p('timeout_behavior')!r}")
        if self._p("log.compression") not in ("zstd", "lz4", "none"):
            raise StartupError(f"parameter log.compression must be zstd, lz4 or none, got {self._p('log.compression')!r}")
        if len(self._p("joint_names")) != 3 or not all(self._p("joint_names")):
            raise StartupError(f"parameter joint_names needs 3 non-empty names (yaw, pitch, roll), got {self._p('joint_names')}")
        if self.get_parameter("use_sim_time").value and self._p("publish_clock"):
            raise StartupError("use_sim_time is true and publish_clock is true: the node would wait for the "
                               "clock it publishes itself; set one of them false")

        self.get_logger().info(f"loading model {model!r} with parameter set {pset!r} ({eye} eye); "
                               "the first start on a model computes its resting equilibrium (~30 s on coarse)")
        try:
            self.sim = Simulation(model=model, parameter_set=pset, eye=eye, dt=self._p("dt"))
        except (ValueError, KeyError, OSError) as e:
            raise StartupError(f"cannot build the simulation: {e}") from None
        sim = self.sim
        self.muscles = list(sim.muscles)
        bad = [m for m in self.muscles if not _MUSCLE_TOPIC.match(m)]
        if bad:
            raise StartupError(f"muscle names {bad} cannot be topic names (~/activation/<muscle>)")
        self._declare("muscle_names", self.muscles, "from the model", **ro)
        rest = [float(sim.rest_activations[m]) for m in self.muscles]
        self._declare("rest_activations", rest, "activations of the resting equilibrium (computed)", **ro)
        if list(self._p("muscle_names")) != self.muscles:
            raise StartupError(f"parameter muscle_names is read-only and comes from the model {self.muscles}; "
                               f"got {list(self._p('muscle_names'))}")
        if not np.allclose(self._p("rest_activations"), rest, rtol=0, atol=1e-12):
            raise StartupError(f"parameter rest_activations is read-only (computed from the model: {rest})")

        self.frame_id = self._p("frame_id")
        self.joint_names = list(self._p("joint_names"))
        self._rtf = self._p("real_time_factor")
        self._decim = self._decimation(rate)
        self._timeout = self._p("command_timeout")
        self._timeout_behavior = self._p("timeout_behavior")
        self._markers_on = self._p("publish_markers")
        self.add_on_set_parameters_callback(self._on_set_parameters)

        # state shared with callbacks (under self._lock); the Simulation itself only in the physics thread
        self._lock = threading.Condition()
        self._pending = {}        # topic -> (seq, {muscle: a}, message to record)
        self._seq = 0
        self._paused = bool(self._p("start_paused"))
        self._error = ""          # solver failure message; non-empty = paused until ~/reset
        self._requests = deque()  # ("step" | "reset", threading.Event, result dict)
        self._stop = False
        self._reanchor = True
        self._last_cmd_t = 0.0
        self._timed_out = False
        self.counters = dict(received=0, rejected_nonfinite=0, rejected_length=0, clipped=0, superseded=0,
                             applied=0, timeouts=0, solver_failures=0, nonfinite_outputs=0, steps=0)
        self._stats = deque(maxlen=100000)  # (wall_time, iterations, residual, substeps) per step
        self._last = None                   # last StepReport
        self._t_pub_ns = 0                  # sim time of the last published output (diagnostics stamp)
        self._starts = deque()  # (wall, sim time) at each paced step start, for the measured factor
        self._step_index = 0
        self._warned = {}

        # interface
        qos = QoSProfile(depth=10)
        self.pub_joint = self.create_publisher(JointState, "~/joint_states", qos)
        self.pub_gaze = self.create_publisher(QuaternionStamped, "~/gaze", qos)
        self.pub_dir = self.create_publisher(Vector3Stamped, "~/gaze_direction", qos)
        self.pub_muscle = self.create_publisher(JointState, "~/muscle_states", qos)
        self.pub_forces = self.create_publisher(Float64MultiArray, "~/muscle_forces", qos)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", qos)
        self.pub_markers = self.create_publisher(MarkerArray, "~/markers", qos)
        self.pub_clock = (self.create_publisher(Clock, "/clock", QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
                          if self._p("publish_clock") else None)
        self.topic = {p: p.topic_name for p in (self.pub_joint, self.pub_gaze, self.pub_dir, self.pub_muscle,
                                                self.pub_forces, self.pub_markers)}
        self.sub_all = self.create_subscription(Float64MultiArray, "~/activations", self._on_activations, qos)
        self.sub_one = {m: self.create_subscription(Float64, f"~/activation/{m}",
                                                    lambda msg, m=m: self._on_activation(m, msg), qos)
                        for m in self.muscles}
        self.topic_all = self.sub_all.topic_name
        self.topic_one = {m: s.topic_name for m, s in self.sub_one.items()}
        # step / reset await the physics thread: their own group, so that the default
        # (mutually exclusive) group stays free for messages, timers and parameters meanwhile
        waiting = ReentrantCallbackGroup()
        self.create_service(SetBool, "~/pause", self._srv_pause)
        self.create_service(Trigger, "~/step", self._srv_step, callback_group=waiting)
        self.create_service(Trigger, "~/reset", self._srv_reset, callback_group=waiting)
        self._wake = self.create_guard_condition(lambda: None, callback_group=waiting)
        self.create_timer(1.0, self._publish_diagnostics)

        self._markers = MusclePaths(sim.model)
        self._origin = np.asarray(sim.model.globe.centre, float)
        self._globe_radius = float(sim.cfg["globe"]["radius"])

        # recorder
        self.recorder = None
        self._rec_lock = threading.Lock()
        self._bag_index = 0
        if self._p("log.enabled"):
            self._bag_first = default_log_path(self._p("log.path"))
            self._open_bag(self._bag_first)

        self._thread = threading.Thread(target=self._physics_loop, name="eye_dynamics_physics", daemon=True)
        self.get_logger().info(
            f"ready: {model} / {pset}, dt {sim.dt * 1e3:g} ms, muscles {self.muscles}, rest {np.round(rest, 4).tolist()}, "
            f"real_time_factor {self._rtf:g}, output every {self._decim} steps"
            + (f", recording to {self.recorder.path}" if self.recorder else "")
            + (", paused" if self._paused else ""))
        if autostart:
            self.start()

    # ------------------------------------------------------------------ parameters
    def _declare(self, name, default, description, rng=None, read_only=False):
        d = ParameterDescriptor(description=description, read_only=read_only)
        if rng is not None:
            d.floating_point_range = _float_range(*rng)
        try:
            self.declare_parameter(name, default, d)
        except Exception as e:  # InvalidParameterValueException, InvalidParameterTypeException
            raise StartupError(f"parameter {name}: {e}") from None

    def _p(self, name):
        return self.get_parameter(name).value

    def _decimation(self, rate):
        return max(1, int(round(1.0 / (self.sim.dt * rate))))

    def _on_set_parameters(self, params):
        """Run-time changes: real_time_factor, output_rate_hz, command_timeout, timeout_behavior,
        publish_markers (ranges and read_only are enforced by rclpy from the descriptors)."""
        for p in params:
            if p.name == "output_rate_hz" and not (isinstance(p.value, float) and p.value > 0.0):
                return SetParametersResult(successful=False, reason=f"output_rate_hz must be in (0, 1000] Hz, got {p.value}")
            if p.name == "timeout_behavior" and p.value not in ("hold", "rest"):
                return SetParametersResult(successful=False, reason=f"timeout_behavior must be 'hold' or 'rest', got {p.value!r}")
            if p.name == "use_sim_time" and p.value and self.pub_clock is not None:
                return SetParametersResult(successful=False, reason="use_sim_time cannot be true while publish_clock is true")
        with self._lock:
            for p in params:
                if p.name == "real_time_factor":
                    self._rtf = float(p.value)
                    self._reanchor = True
                elif p.name == "output_rate_hz":
                    self._decim = self._decimation(p.value)
                elif p.name == "command_timeout":
                    self._timeout = float(p.value)
                elif p.name == "timeout_behavior":
                    self._timeout_behavior = p.value
                elif p.name == "publish_markers":
                    self._markers_on = bool(p.value)
            self._lock.notify_all()
        return SetParametersResult(successful=True)

    def all_parameters(self):
        return {name: p.value for name, p in sorted(self.get_parameters_by_prefix("").items())}

    # ------------------------------------------------------------------ commands
    def _queue(self, topic, values, msg):
        with self._lock:
            self.counters["received"] += 1
            if topic in self._pending:
                self.counters["superseded"] += 1
            self._seq += 1
            self._pending[topic] = (self._seq, values, msg)
            self._last_cmd_t = self.sim.t
            self._timed_out = False

    def _on_activations(self, msg):
        a = np.asarray(msg.data, dtype=float)
        if a.size != len(self.muscles):
            self._reject("rejected_length", f"{self.topic_all}: {a.size} values for {len(self.muscles)} muscles "
                         f"{self.muscles}; message rejected")
            return
        if not np.all(np.isfinite(a)):
            self._reject("rejected_nonfinite", f"{self.topic_all}: non-finite activation {a.tolist()}; message rejected")
            return
        c = np.clip(a, 0.0, 1.0)
        if np.any(c != a):
            self._clipped(f"{self.topic_all}: activations {a.tolist()} outside [0, 1], clipped to {c.tolist()}")
        out = Float64MultiArray(layout=msg.layout, data=c.tolist())
        self._queue(self.topic_all, dict(zip(self.muscles, c.tolist())), out)

    def _on_activation(self, muscle, msg):
        a = float(msg.data)
        topic = self.topic_one[muscle]
        if not math.isfinite(a):
            self._reject("rejected_nonfinite", f"{topic}: non-finite activation {a}; message rejected")
            return
        c = min(max(a, 0.0), 1.0)
        if c != a:
            self._clipped(f"{topic}: activation {a} outside [0, 1], clipped to {c}")
        self._queue(topic, {muscle: c}, Float64(data=c))

    def _reject(self, counter, text):
        with self._lock:
            self.counters["received"] += 1
            self.counters[counter] += 1
            n = self.counters[counter]
        self._warn(counter, f"{text} ({counter}: {n} so far)")

    def _clipped(self, text):
        with self._lock:
            self.counters["clipped"] += 1
            n = self.counters["clipped"]
        self._warn("clipped", f"{text} (clipped: {n} so far)")

    def _warn(self, problem, text):
        """At most one warning per problem every WARN_THROTTLE_S (rclpy's own throttle is per call
        site, which would let one problem hide another)."""
        now = time.monotonic()
        with self._lock:
            if now - self._warned.get(problem, -math.inf) < WARN_THROTTLE_S:
                return
            self._warned[problem] = now
        self.get_logger().warning(text)

    # ------------------------------------------------------------------ services
    def _srv_pause(self, req, res):
        with self._lock:
            if req.data:
                if not self._paused:
                    self._paused = True
                res.success, res.message = True, f"paused at t = {self.sim.t:.6f} s"
            elif self._error:
                res.success = False
                res.message = f"cannot resume: the solver failed ({self._error}); call ~/reset first"
            else:
                if self._paused:
                    self._paused, self._reanchor = False, True
                res.success, res.message = True, f"running from t = {self.sim.t:.6f} s"
            self._lock.notify_all()
        return res

    async def _request(self, kind):
        """Hand `kind` to the physics thread and yield to the executor until it is done, so a
        single-threaded executor keeps serving everything else meanwhile."""
        done = Future()
        with self._lock:
            if not self._thread.is_alive():
                return False, f"the physics thread is not running ({self._error or 'stopped'})"
            self._requests.append((kind, done))
            self._lock.notify_all()
        return await done

    async def _srv_step(self, req, res):
        with self._lock:
            paused, error = self._paused, self._error
        if error:
            res.success, res.message = False, f"the solver failed ({error}); call ~/reset first"
        elif not paused:
            res.success, res.message = False, "~/step needs the node paused (call ~/pause true first)"
        else:
            res.success, res.message = await self._request("step")
        return res

    async def _srv_reset(self, req, res):
        res.success, res.message = await self._request("reset")
        return res

    # ------------------------------------------------------------------ physics thread
    def start(self):
        self._publish_outputs(self.sim.outputs(), _ns(self.sim.t))
        self._thread.start()

    def shutdown(self, timeout=60.0):
        """Stop the physics thread (after the step in progress) and finalize the bag."""
        with self._lock:
            self._stop = True
            self._lock.notify_all()
        if self._thread.is_alive():
            self._thread.join(timeout)
        self._close_bag()

    def _physics_loop(self):
        try:
            self._loop()
        except Exception as e:  # noqa: BLE001 - report and stay alive for services / shutdown
            if self._stop or not rclpy.ok(context=self.context):
                return
            self.get_logger().error(f"physics thread stopped: {type(e).__name__}: {e}")
            with self._lock:
                self._error = f"internal error: {type(e).__name__}: {e}"
                self._paused = True
            raise

    def _loop(self):
        anchor_wall = anchor_sim = 0.0
        while True:
            with self._lock:
                idle = not self._stop and not self._requests and self._paused
            if idle:
                self._flush_bag()  # paused: close the current chunk, so a hard kill loses nothing
            with self._lock:
                while not self._stop and not self._requests and self._paused:
                    self._lock.wait()
                if self._stop:
                    return
                request = self._requests.popleft() if self._requests else None
                if request is None and self._reanchor:
                    anchor_wall, anchor_sim, self._reanchor = time.monotonic(), self.sim.t, False
                    self._starts.clear()
                rtf = self._rtf
                if request is None and rtf > 0.0:
                    now = time.monotonic()
                    due = anchor_wall + (self.sim.t - anchor_sim) / rtf
                    if due > now:
                        self._lock.wait(due - now)  # woken early by pause / parameter / request / stop
                        continue
                    if now - due > MAX_LAG_S:
                        anchor_wall, anchor_sim = now, self.sim.t
            if request is None:
                with self._lock:
                    self._starts.append((time.monotonic(), self.sim.t))
            if request is not None:
                kind, done = request
                result = (False, f"{kind} failed")
                try:
                    result = (True, self._do_reset()) if kind == "reset" else self._do_step(manual=True)
                finally:
                    done.set_result(result)
                    self._wake.trigger()  # the executor resumes the waiting service callback
                continue
            self._do_step(manual=False)

    def _take_commands(self, t_ns):
        """Apply the commands that arrived since the last step (in arrival order; latest per topic),
        and the timeout fallback; record them at the step start time."""
        with self._lock:
            pending = sorted(self._pending.items(), key=lambda kv: kv[1][0])
            self._pending.clear()
            timeout = self._timeout > 0 and not self._timed_out and self.sim.t - self._last_cmd_t >= self._timeout
            if timeout:
                self._timed_out = True
                self.counters["timeouts"] += 1
            behavior = self._timeout_behavior
        for topic, (_, values, msg) in pending:
            self.sim.set_activations(values)
            self._record(topic, msg, t_ns)
        if pending:
            with self._lock:
                self.counters["applied"] += len(pending)
        if timeout:
            self.get_logger().warning(f"no activation command for {self._timeout:g} s (simulated): "
                                      + ("returning to the resting activations" if behavior == "rest"
                                         else "holding the last command"))
            if behavior == "rest":
                rest = [self.sim.rest_activations[m] for m in self.muscles]
                self.sim.set_activations(rest)
                self._record(self.topic_all, Float64MultiArray(data=rest), t_ns)

    def _do_step(self, manual):
        from eye_orbit_core.simulation import ConvergenceError
        sim = self.sim
        t_ns = _ns(sim.t)
        self._take_commands(t_ns)
        try:
            rep = sim.step()
        except Exception as e:  # noqa: BLE001 - Simulation.step keeps the last good state on any failure
            what = ("Newton failed at t = {:.6f} s after step halving" if isinstance(e, ConvergenceError)
                    else f"the solver raised {type(e).__name__} at t = {{:.6f}} s").format(sim.t)
            msg = f"{what} ({e}); paused at the last good state"
            self.get_logger().error(msg + "; call ~/reset to continue")
            with self._lock:
                self.counters["solver_failures"] += 1
                self._error = msg
                if not self._paused:
                    self._paused = True
            return False, msg
        self._step_index += 1
        body = sim.state.bodies[0]
        if not (np.all(np.isfinite(sim.state.u)) and np.all(np.isfinite(body.R)) and np.all(np.isfinite(body.c))):
            msg = f"the step to t = {sim.t:.6f} s left a non-finite state; paused (call ~/reset)"
            self.get_logger().error(msg)
            with self._lock:
                self.counters["solver_failures"] += 1
                self._error, self._paused = msg, True
            return False, msg
        with self._lock:
            self.counters["steps"] += 1
            self._stats.append((rep.wall_time, rep.iterations, rep.residual, rep.substeps))
            self._last = rep
            decim = self._decim
        if manual or self._step_index % decim == 0:
            self._publish_outputs(sim.outputs(), _ns(sim.t))
        return True, (f"stepped to t = {sim.t:.6f} s ({rep.iterations} Newton iterations, "
                      f"{rep.wall_time * 1e3:.1f} ms)")

    def _do_reset(self):
        self.sim.reset()
        with self._lock:
            self._pending.clear()
            self._error = ""
            self._last_cmd_t = 0.0
            self._timed_out = False
            self._reanchor = True
            self._step_index = 0
        msg = "reset to the resting equilibrium at t = 0"
        if self.recorder is not None:
            self._bag_index += 1
            self._close_bag()
            try:
                self._open_bag(rotated_log_path(self._bag_first, self._bag_index))
                msg += f"; recording continues in {self.recorder.path}"
            except StartupError as e:
                self.recorder = None
                msg += f"; recording stopped: {e}"
                self.get_logger().error(f"recording stopped: {e}")
        self._publish_outputs(self.sim.outputs(), 0)
        self.get_logger().info(msg)
        return msg

    # ------------------------------------------------------------------ outputs
    def _publish(self, pub, topic, msg, t_ns):
        pub.publish(msg)
        self._record(topic, msg, t_ns)

    def _publish_outputs(self, o, t_ns):
        values = [o["fick"], o["fick_rate"], o["joint_effort"], o["quaternion_xyzw"], o["line_of_sight"],
                  list(o["muscle_length"].values()), list(o["muscle_length_rate"].values()),
                  list(o["muscle_tension"].values())]
        if not all(np.all(np.isfinite(v)) for v in values):
            with self._lock:
                self.counters["nonfinite_outputs"] += 1
            self._warn("nonfinite_output", f"non-finite output at t = {t_ns * 1e-9:.6f} s not published")
            return
        stamp = _stamp(t_ns)
        js = JointState()
        js.header.stamp, js.header.frame_id = stamp, self.frame_id
        js.name = self.joint_names
        js.position, js.velocity, js.effort = (np.asarray(o[k], float).tolist()
                                               for k in ("fick", "fick_rate", "joint_effort"))
        self._publish(self.pub_joint, self.topic[self.pub_joint], js, t_ns)
        q = QuaternionStamped()
        q.header = js.header
        q.quaternion.x, q.quaternion.y, q.quaternion.z, q.quaternion.w = (float(v) for v in o["quaternion_xyzw"])
        self._publish(self.pub_gaze, self.topic[self.pub_gaze], q, t_ns)
        d = Vector3Stamped()
        d.header = js.header
        d.vector.x, d.vector.y, d.vector.z = (float(v) for v in o["line_of_sight"])
        self._publish(self.pub_dir, self.topic[self.pub_dir], d, t_ns)
        ms = JointState()
        ms.header = js.header
        ms.name = self.muscles
        ms.position = [float(o["muscle_length"][m]) for m in self.muscles]
        ms.velocity = [float(o["muscle_length_rate"][m]) for m in self.muscles]
        ms.effort = [float(o["muscle_tension"][m]) for m in self.muscles]
        self._publish(self.pub_muscle, self.topic[self.pub_muscle], ms, t_ns)
        f = Float64MultiArray()
        n = len(self.muscles)
        f.layout.dim = [MultiArrayDimension(label="muscle", size=n, stride=n)]
        f.data = list(ms.effort)
        self._publish(self.pub_forces, self.topic[self.pub_forces], f, t_ns)
        if self.pub_clock is not None:
            self._publish(self.pub_clock, "/clock", Clock(clock=stamp), t_ns)
        if self._markers_on:
            self._publish(self.pub_markers, self.topic[self.pub_markers], self._marker_array(o, stamp), t_ns)
        with self._lock:
            self._t_pub_ns = max(self._t_pub_ns, t_ns)

    def _marker_array(self, o, stamp):
        sim = self.sim
        centre = sim.state.bodies[0].c
        arr = MarkerArray()

        def marker(mid, kind, ns, rgba):
            mk = Marker()
            mk.header.stamp, mk.header.frame_id = stamp, self.frame_id
            mk.ns, mk.id, mk.type, mk.action = ns, mid, kind, Marker.ADD
            mk.pose.orientation.w = 1.0
            mk.color = ColorRGBA(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])
            return mk

        g = marker(0, Marker.SPHERE, "globe", (0.95, 0.95, 0.9, 0.6))
        g.pose.position = Point(x=float(centre[0]), y=float(centre[1]), z=float(centre[2]))
        qx, qy, qz, qw = (float(v) for v in o["quaternion_xyzw"])
        g.pose.orientation.x, g.pose.orientation.y, g.pose.orientation.z, g.pose.orientation.w = qx, qy, qz, qw
        g.scale.x = g.scale.y = g.scale.z = 2.0 * self._globe_radius
        arr.markers.append(g)
        a = marker(1, Marker.ARROW, "line_of_sight", (0.1, 0.8, 0.1, 1.0))
        tip = centre + 2.5 * self._globe_radius * np.asarray(o["line_of_sight"])
        a.points = [Point(x=float(centre[0]), y=float(centre[1]), z=float(centre[2])),
                    Point(x=float(tip[0]), y=float(tip[1]), z=float(tip[2]))]
        a.scale.x, a.scale.y, a.scale.z = 0.0008, 0.0016, 0.002
        arr.markers.append(a)
        for i, (m, pts) in enumerate(self._markers.points(sim.model, sim.state, self._origin).items()):
            ls = marker(2 + i, Marker.LINE_STRIP, "muscle_paths", (0.8, 0.2, 0.2, 1.0))
            ls.scale.x = 0.001
            ls.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in pts]
            ls.text = m
            arr.markers.append(ls)
        return arr

    # ------------------------------------------------------------------ diagnostics
    def diagnostics(self):
        """One DiagnosticStatus: pacing, solver, input counters, state (WARN below 90 % of the target
        real-time factor while running, ERROR while paused after a solver failure)."""
        now = time.monotonic()
        with self._lock:
            sim_t = self.sim.t
            stats = list(self._stats)
            self._stats.clear()
            while len(self._starts) > 3 and self._starts[0][0] < now - RTF_WINDOW_S:
                self._starts.popleft()
            starts = list(self._starts)
            paused, error, rtf, c, last = self._paused, self._error, self._rtf, dict(self.counters), self._last
            stamp_ns = self._t_pub_ns
        measured = None
        if len(starts) >= 3 and starts[-1][0] - starts[0][0] > 0.05:
            measured = (starts[-1][1] - starts[0][1]) / (starts[-1][0] - starts[0][0])
        st = DiagnosticStatus(name=f"{self.get_name()}: simulation",
                              hardware_id=f"eye_orbit/{self.sim.model_name}/{self.sim.model_hash}")
        if error:
            st.level, st.message = DiagnosticStatus.ERROR, error
        elif paused:
            st.level, st.message = DiagnosticStatus.OK, "paused"
        elif rtf > 0 and measured is not None and measured < WARN_RTF_FRACTION * rtf:
            st.level = DiagnosticStatus.WARN
            st.message = f"real-time factor {measured:.3g} below target {rtf:.3g} (the solver cannot keep up)"
        else:
            st.level, st.message = DiagnosticStatus.OK, "running"
        wall = [s[0] for s in stats]
        kv = {
            "state": "error" if error else "paused" if paused else "running",
            "target_real_time_factor": f"{rtf:.6g}",
            "measured_real_time_factor": "n/a" if measured is None else f"{measured:.6g}",
            "sim_time": f"{sim_t:.9f}",
            "steps": str(c["steps"]),
            "steps_in_window": str(len(stats)),
            "step_wall_time_mean_ms": f"{1e3 * sum(wall) / len(wall):.3f}" if wall else "n/a",
            "step_wall_time_max_ms": f"{1e3 * max(wall):.3f}" if wall else "n/a",
            "newton_iterations_mean": f"{sum(s[1] for s in stats) / len(stats):.3f}" if stats else "n/a",
            "newton_iterations_last": str(last.iterations) if last else "n/a",
            "residual_last": f"{last.residual:.3e}" if last else "n/a",
            "substeps_max_in_window": str(max(s[3] for s in stats)) if stats else "n/a",
            "messages_received": str(c["received"]),
            "rejected_messages": str(c["rejected_nonfinite"] + c["rejected_length"]),
            "rejected_nonfinite": str(c["rejected_nonfinite"]),
            "rejected_wrong_length": str(c["rejected_length"]),
            "clipped_messages": str(c["clipped"]),
            "superseded_messages": str(c["superseded"]),
            "applied_commands": str(c["applied"]),
            "command_timeouts": str(c["timeouts"]),
            "solver_failures": str(c["solver_failures"]),
            "nonfinite_outputs_dropped": str(c["nonfinite_outputs"]),
            "model": self.sim.model_name,
            "model_hash": self.sim.model_hash,
            "parameter_set": self.sim.parameter_set,
            "dt": repr(self.sim.dt),
            "log_file": str(self.recorder.path) if self.recorder is not None else "",
        }
        st.values = [KeyValue(key=k, value=v) for k, v in kv.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = _stamp(stamp_ns)
        return arr, stamp_ns

    def _publish_diagnostics(self):
        arr, t_ns = self.diagnostics()
        self._publish(self.pub_diag, "/diagnostics", arr, t_ns)

    # ------------------------------------------------------------------ recorder
    def _open_bag(self, path):
        from eye_orbit_ros.mcap_log import Recorder, eye_orbit_metadata
        d = self.sim.describe()
        try:
            rec = Recorder(path, compression=self._p("log.compression"))
        except (OSError, ValueError) as e:
            raise StartupError(f"log.path: cannot write {path}: {e}") from None
        extra = {k: v for k, v in d.items() if k not in ("model", "parameter_set", "model_hash", "dt")}
        rec.add_metadata("eye_orbit", eye_orbit_metadata(
            model=d["model"], parameter_set=d["parameter_set"], model_hash=d["model_hash"], dt=d["dt"],
            parameters=self.all_parameters(), node=self.get_fully_qualified_name(), bag_index=self._bag_index,
            **extra))
        with self._rec_lock:
            self.recorder = rec

    def _record(self, topic, msg, t_ns):
        if self.recorder is None:
            return
        with self._rec_lock:
            if not self.recorder.closed:
                self.recorder.record(topic, msg, t_ns)
                if t_ns == 0:
                    # rosbags (0.10.9) skips any chunk whose first log time is 0 as if it were
                    # empty; so messages at t = 0 get chunks of their own and only they are lost there
                    self.recorder.flush()

    def _flush_bag(self):
        with self._rec_lock:
            if self.recorder is not None and not self.recorder.closed:
                self.recorder.flush()

    def _close_bag(self):
        with self._rec_lock:
            if self.recorder is not None:
                self.recorder.close()


def main(args=None):
    """`ros2 run eye_orbit_ros eye_dynamics [--ros-args -p name:=value ...]`. SIGINT / SIGTERM: the
    step in progress finishes, the bag is finalized, exit code 0."""
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = EyeDynamics()
        executor = SingleThreadedExecutor()  # 4x the message intake of the multi-threaded one
        executor.add_node(node)
        executor.spin()
    except StartupError as e:
        print(f"{NODE_NAME}: error: {e}", file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.shutdown()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
