"""ROS 2 node `eye_dynamics`: a thin ROS shell over eye_orbit_core.runner.Runner, with the
interface of ../shared/spec/ros_interface.md.

The runner (ROS-free) owns the Simulation and what happens between messages: the command
queue and zero-order hold, the timeout, real-time pacing, counters and the solver-failure
policy. This node translates: parameters (eye_orbit_ros.parameters) -> runner settings,
subscriptions -> Runner.submit, services -> runner requests, runner outputs -> messages
(eye_orbit_ros.messages) -> publishers and the built-in MCAP recorder, runner status ->
/diagnostics. Threads:

* the runner's physics thread owns the Simulation: it applies pending commands, steps, paces
  itself, and calls back here to publish and record;
* a single-threaded executor (main thread) serves subscriptions, services, parameters and the
  1 Hz diagnostics while a step computes. Callbacks only validate and queue, or hand a request
  to the physics thread and await it (async service callbacks, so the executor is never blocked).
"""
import re
import sys
import threading
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

import rclpy
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.task import Future

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import MarkerArray

from eye_orbit_core.progress import log_reporter
from eye_orbit_core.runner import Runner
from eye_orbit_ros import messages
from eye_orbit_ros.parameters import BY_NAME, PARAMETERS, check, defaults_for_eye
from eye_orbit_ros.shutdown import shutdown_rclpy

NODE_NAME = "eye_dynamics"
# rest.run: a least-squares search of at most 60 static solves (Jacobian columns included), then
# one final solve; a bound, so the logged ETA is pessimistic
REST_SOLVES_MAX = 61
_MUSCLE_TOPIC = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")
_RUN_TIME = ("real_time_factor", "output_rate_hz", "command_timeout", "timeout_behavior", "progress_period")


class StartupError(Exception):
    """A bad parameter or set-up problem found at start: printed as one line, exit code 2."""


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


class EyeDynamics(Node):
    """The node. Construction declares and checks the parameters (eye_orbit_ros.parameters),
    builds the Simulation (the first start on a model computes its resting equilibrium, ~30 s on
    coarse, logged with progress, then cached) and its Runner, creates the interface and starts
    the physics thread (unless `autostart=False`, for benchmarks and tests)."""

    def __init__(self, autostart=True, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        from eye_orbit_core import config as config_mod
        from eye_orbit_core.simulation import Simulation, model_spec

        for name in ("model", "parameter_set", "eye"):
            self._declare(name, BY_NAME[name].default)
        model, pset, eye = (self._p(n) for n in ("model", "parameter_set", "eye"))
        try:
            spec = model_spec(model)
            cfg = config_mod.load(pset)
        except (ValueError, OSError, KeyError) as e:
            raise StartupError(f"parameter model/parameter_set: {e}") from None
        computed = dict(defaults_for_eye(eye), dt=float(spec["dt"] if spec["dt"] is not None else cfg["dynamics"]["dt"]))
        for p in PARAMETERS:
            if p.name not in ("model", "parameter_set", "eye", "muscle_names", "rest_activations"):
                self._declare(p.name, computed[p.name] if p.default is None else p.default)
        if len(self._p("joint_names")) != 3 or not all(self._p("joint_names")):
            raise StartupError(f"parameter joint_names needs 3 non-empty names (yaw, pitch, roll), got {self._p('joint_names')}")
        if self.get_parameter("use_sim_time").value and self._p("publish_clock"):
            raise StartupError("use_sim_time is true and publish_clock is true: the node would wait for the "
                               "clock it publishes itself; set one of them false")

        log = self.get_logger()
        backend, rom = self._p("backend"), self._p("rom")
        log.info(f"loading model {model!r} with parameter set {pset!r} ({eye} eye, backend {backend}"
                 + (f", reduced model {rom}" if backend == "rom" and rom else "") + "); the first start on a model "
                 "computes its resting equilibrium (~30 s on coarse), later starts read it from the cache")
        try:
            sim = Simulation(model=model, parameter_set=pset, eye=eye, dt=self._p("dt"), backend=backend,
                             rom=rom or None, activation_dynamics=bool(self._p("activation_dynamics")), progress=log_reporter(
                                 log.info, f"resting equilibrium, static solves (at most {REST_SOLVES_MAX})",
                                 REST_SOLVES_MAX))
        except (ValueError, KeyError, OSError) as e:  # bad or mismatched ROM file: ValueError; none shipped: OSError
            raise StartupError(f"cannot build the simulation ({backend} backend): {e}") from None
        self.sim = sim
        self.description = sim.describe()  # fixed for the node's life: diagnostics and bags report it
        self.muscles = list(sim.muscles)
        bad = [m for m in self.muscles if not _MUSCLE_TOPIC.match(m)]
        if bad:
            raise StartupError(f"muscle names {bad} cannot be topic names (~/activation/<muscle>)")
        rest = [float(sim.rest_activations[m]) for m in self.muscles]
        self._declare("muscle_names", self.muscles)
        self._declare("rest_activations", rest)
        if list(self._p("muscle_names")) != self.muscles:
            raise StartupError(f"parameter muscle_names is read-only and comes from the model {self.muscles}; "
                               f"got {list(self._p('muscle_names'))}")
        if not np.allclose(self._p("rest_activations"), rest, rtol=0, atol=1e-12):
            raise StartupError(f"parameter rest_activations is read-only (computed from the model: {rest})")

        self.frame_id = self._p("frame_id")
        self.joint_names = list(self._p("joint_names"))
        self._markers_on = self._p("publish_markers")
        self._state_messages = messages.StateMessages(self.muscles, self.joint_names, self.frame_id)
        self._markers = messages.Markers(sim, self.frame_id)

        # interface
        qos = QoSProfile(depth=10)
        self.pub_state = {name: self.create_publisher(typ, f"~/{name}", qos) for name, typ in zip(
            messages.STATE_TOPICS, (JointState, QuaternionStamped, Vector3Stamped, JointState, Float64MultiArray))}
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", qos)
        self.pub_markers = self.create_publisher(MarkerArray, "~/markers", qos)
        self.pub_clock = (self.create_publisher(Clock, "/clock", QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
                          if self._p("publish_clock") else None)
        # with activation dynamics the commands are the neural drive: the activation they cause is published
        self.pub_activation = (self.create_publisher(Float64MultiArray, "~/activation_state", qos)
                               if sim.activation_dynamics else None)
        self.topic = {name: pub.topic_name for name, pub in self.pub_state.items()}
        self.sub_all = self.create_subscription(Float64MultiArray, "~/activations", self._on_activations, qos)
        self.sub_one = {m: self.create_subscription(Float64, f"~/activation/{m}",
                                                    lambda msg, m=m: self._on_activation(m, msg), qos)
                        for m in self.muscles}
        self.topic_all = self.sub_all.topic_name
        self.topic_one = {m: s.topic_name for m, s in self.sub_one.items()}

        # recorder (before the runner: the first outputs are recorded)
        self.recorder = None
        self._rec_lock = threading.Lock()
        self._bag_index = 0
        if self._p("log.enabled"):
            self._bag_first = default_log_path(self._p("log.path"))
            self._open_bag(self._bag_first)

        self.runner = Runner(
            sim, paused=self._p("start_paused"), **{n: self._p(n) for n in _RUN_TIME},
            on_output=self._publish_outputs, on_command=self._record_command, on_reset=self._rotate_bag,
            on_idle=self._flush_bag, log=log, alive=lambda: rclpy.ok(context=self.context))
        self.add_on_set_parameters_callback(self._on_set_parameters)

        # step / reset await the physics thread: their own group, so that the default
        # (mutually exclusive) group stays free for messages, timers and parameters meanwhile
        waiting = ReentrantCallbackGroup()
        self.create_service(SetBool, "~/pause", self._srv_pause)
        self.create_service(Trigger, "~/step", self._srv_step, callback_group=waiting)
        self.create_service(Trigger, "~/reset", self._srv_reset, callback_group=waiting)
        self._wake = self.create_guard_condition(lambda: None, callback_group=waiting)
        self.create_timer(1.0, self._publish_diagnostics)

        log.info(
            f"ready: {model} / {pset} ({sim.backend} backend), dt {sim.dt * 1e3:g} ms, muscles {self.muscles}, rest {np.round(rest, 4).tolist()}, "
            + (f"commands are neural drive (activation dynamics {sim.activation_dynamics.as_dict()} s), "
               if sim.activation_dynamics else "") +
            f"real_time_factor {self._p('real_time_factor'):g}, output every {self.runner.output_every} steps"
            + (f", recording to {self.recorder.path}" if self.recorder else "")
            + (", paused" if self.runner.paused else ""))
        if autostart:
            self.start()

    # ------------------------------------------------------------------ parameters
    def _declare(self, name, default):
        p = BY_NAME[name]
        d = ParameterDescriptor(description=p.description, read_only=p.read_only,
                                additional_constraints=p.range_text())
        if p.range is not None:
            d.floating_point_range = [FloatingPointRange(from_value=float(p.range[0]), to_value=float(p.range[1]),
                                                         step=0.0)]
        try:
            self.declare_parameter(name, default, d)
        except Exception as e:  # InvalidParameterValueException, InvalidParameterTypeException
            raise StartupError(f"parameter {name}: {e}") from None
        problem = check(name, self._p(name))
        if problem:
            raise StartupError(problem)

    def _p(self, name):
        return self.get_parameter(name).value

    def _on_set_parameters(self, params):
        """Run-time changes (ranges, choices and read_only: the parameter table; rclpy enforces
        the descriptors, check() what they cannot say)."""
        for p in params:
            problem = check(p.name, p.value) if p.name in BY_NAME else None
            if problem:
                return SetParametersResult(successful=False, reason=problem)
            if p.name == "use_sim_time" and p.value and self.pub_clock is not None:
                return SetParametersResult(successful=False, reason="use_sim_time cannot be true while publish_clock is true")
        self.runner.configure(**{p.name: p.value for p in params if p.name in _RUN_TIME})
        for p in params:
            if p.name == "publish_markers":
                self._markers_on = bool(p.value)
        return SetParametersResult(successful=True)

    def all_parameters(self):
        return {name: p.value for name, p in sorted(self.get_parameters_by_prefix("").items())}

    # ------------------------------------------------------------------ commands and services
    def _on_activations(self, msg):
        self.runner.submit(msg.data, source=self.topic_all)

    def _on_activation(self, muscle, msg):
        self.runner.submit(msg.data, muscle=muscle, source=self.topic_one[muscle])

    def _srv_pause(self, req, res):
        res.success, res.message = self.runner.pause(req.data)
        return res

    async def _request(self, kind):
        """Hand `kind` to the physics thread and yield to the executor until it is done, so a
        single-threaded executor keeps serving everything else meanwhile."""
        done = Future()

        def finished(result):
            done.set_result(result)
            self._wake.trigger()  # the executor resumes the waiting service callback
        self.runner.request(kind, finished)
        return await done

    async def _srv_step(self, req, res):
        res.success, res.message = await self._request("step")
        return res

    async def _srv_reset(self, req, res):
        res.success, res.message = await self._request("reset")
        return res

    # ------------------------------------------------------------------ physics thread
    def start(self):
        self.runner.start(name="eye_dynamics_physics")

    def shutdown(self, timeout=60.0):
        """Stop the physics thread (after the step in progress) and finalize the bag."""
        self.runner.stop(timeout)
        self._close_bag()

    # ------------------------------------------------------------------ outputs (physics thread)
    def _publish(self, pub, topic, msg, t_ns):
        pub.publish(msg)
        self._record(topic, msg, t_ns)

    def _publish_outputs(self, o, t_ns):
        for name, msg in self._state_messages(o, t_ns).items():
            self._publish(self.pub_state[name], self.topic[name], msg, t_ns)
        if self.pub_activation is not None:
            self._publish(self.pub_activation, self.pub_activation.topic_name,
                          messages.activation_state(o, self.muscles), t_ns)
        if self.pub_clock is not None:
            self._publish(self.pub_clock, "/clock", messages.clock(t_ns), t_ns)
        if self._markers_on:
            self._publish(self.pub_markers, self.pub_markers.topic_name,
                          self._markers(o, self.runner.sim.full_state(), t_ns), t_ns)  # lifted for rom

    def _record_command(self, muscle, value, t_ns):
        self._record(self.topic_all if muscle is None else self.topic_one[muscle], messages.command(value), t_ns)

    # ------------------------------------------------------------------ diagnostics
    def diagnostics(self):
        """The /diagnostics message of now, and its stamp (ns)."""
        st = self.runner.status()
        # named after the node in its namespace: two eyes' nodes share /diagnostics
        arr = messages.diagnostics(st, f"{self.get_fully_qualified_name().lstrip('/')}: simulation", self.sim,
                                   self.description,
                                   log_file=str(self.recorder.path) if self.recorder is not None else "")
        return arr, st.last_output_ns

    def _publish_diagnostics(self):
        arr, t_ns = self.diagnostics()
        self._publish(self.pub_diag, "/diagnostics", arr, t_ns)

    # ------------------------------------------------------------------ recorder
    def _open_bag(self, path):
        from eye_orbit_ros.mcap_log import Recorder, eye_orbit_metadata
        d = self.description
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
                if t_ns == 0:
                    # rosbags (0.10.9) skips any chunk whose earliest log time is 0 as if it were
                    # empty; so messages at t = 0 get chunks of their own (the chunk before closed
                    # first, the own one right after) and only they are lost there
                    self.recorder.flush()
                self.recorder.record(topic, msg, t_ns)
                if t_ns == 0:
                    self.recorder.flush()

    def _flush_bag(self):
        with self._rec_lock:
            if self.recorder is not None and not self.recorder.closed:
                self.recorder.flush()

    def _rotate_bag(self):
        """After a reset: the bag continues in <stem>_<n>.mcap. Returns what to add to the reset message."""
        if self.recorder is None:
            return ""
        self._bag_index += 1
        self._close_bag()
        try:
            self._open_bag(rotated_log_path(self._bag_first, self._bag_index))
            return f"recording continues in {self.recorder.path}"
        except StartupError as e:
            self.recorder = None
            self.get_logger().error(f"recording stopped: {e}")
            return f"recording stopped: {e}"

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
        if rclpy.ok():
            print(f"{NODE_NAME}: error: {e}", file=sys.stderr)
            code = 2
        else:  # SIGINT / SIGTERM during start-up: rclpy shut the context down under the constructor
            print(f"{NODE_NAME}: stopped during start-up", file=sys.stderr)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.shutdown()
            node.destroy_node()
        shutdown_rclpy()
    return code


if __name__ == "__main__":
    sys.exit(main())
