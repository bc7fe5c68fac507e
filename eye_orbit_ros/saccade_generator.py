"""saccade_generator: publishes muscle activations that make `eye_dynamics` saccade.

Profiles come from the core (eye_orbit_core.saccade): the pulse-step with antagonist
inhibition that the planner finds for each gaze shift on the same model, or the paper's MR
ramp. The generator follows the node's simulation time: at every tick it publishes the
profile's activations for that time, so it keeps step with the physics at any real-time factor.

Targets come as parameters (a list planned at start, played from the first tick) or live on
`~/gaze_target` (geometry_msgs/Vector3Stamped, a line-of-sight direction in the orbit frame):
each live target is planned, in a worker thread while the ticks go on, from the eye's current
position (its ~/joint_states) and starts at the first tick after its plan is ready. With the four
recti a shift with both a horizontal and a vertical part is the superposition of the two one-axis
plans (the horizontal recti from one, the vertical from the other). With six muscles (the
obliques) every gaze shift is one plan of the 3-D planner (eye_orbit_core.planner3d.ListingPlanner:
all six muscles, ending on Listing's plane). A bad target (zero, not finite, behind
the eye, or in another frame) is logged as an error and dropped; one out of the recti's reach is
clipped to the reach the planner found (per axis, with a warning) and planned again.

Parameters: model, parameter_set, backend, rom, eye (the node's; the planner steps the same
model), eyes (several eyes driven with conjugate targets, one model and planner each; default
[eye]), mode (pulse_step | paper_ramp | live: no parameter targets, live ones only), axis
(horizontal | vertical), targets_deg (positions along the axis, +left / +down, 0 = primary;
the default [-10] looks 10 deg right; docs/validation.md), gaze_targets_deg ((yaw, pitch) gaze
positions as a flat list [yaw1, pitch1, yaw2, pitch2, ...], deg; unset by default; when set it
replaces targets_deg and axis, for any model), or amplitude_deg + direction for one saccade
(used when targets_deg is empty), start_delay and interval (s of simulated time, counted
from the first tick the generator sees), repeat, topic and joint_states_topic (`{eye}` is
replaced by each eye's name), burst_gain, burst_scale_deg, pulse_fraction, slide_tau, search,
search_landings (landings the search may simulate; 0: the pulse aimed by the search's probe
alone where it is long enough, four recti only), activation_dynamics (true: plan the neural
drive for a node with activation_dynamics true).

Ticks: with one eye, the node's /clock; with several, each eye's ~/joint_states stamps (only one
node can publish /clock), so every eye gets its profile at its own simulation time.

Progress: building the model (the resting equilibrium, when not cached) and planning (FE solves
so far) are logged; while a parameter sequence plays, a line every few seconds says how far
through it the clock is, with an ETA.
"""
import math
import signal
import sys
import threading
import time

import numpy as np

import rclpy
from geometry_msgs.msg import Vector3Stamped
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterUninitializedException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from eye_orbit_core.planner3d import ListingPlanner
from eye_orbit_core.progress import log_reporter
from eye_orbit_core.saccade import (AIM_MIN_PULSE_S, BURST_GAIN, BURST_SCALE_DEG, LANDINGS, SLIDE_TAU,
                                    ActivationProfile, OutOfRange, PulseStep, SaccadePlanner, agonist_antagonist,
                                    hold, paper_ramp)
from eye_orbit_core.simulation import Simulation
from eye_orbit_ros.eye_dynamics import REST_SOLVES_MAX
from eye_orbit_ros.parameters import BY_NAME, defaults_for_eye
from eye_orbit_ros.shutdown import shutdown_rclpy

PROGRESS_EVERY_S = 3.0  # wall s between progress lines
MIN_SHIFT_DEG = 0.1     # a live target's component smaller than this is no shift on that axis
CLIP_INSIDE = 0.98      # a target out of reach is clipped to this fraction of the reach the planner found


def _range(lo, hi, text):
    return ParameterDescriptor(description=text,
                               floating_point_range=[FloatingPointRange(from_value=lo, to_value=hi)])


def gaze_target_angles(vector, frame_id, frames):
    """A live target -> (yaw, pitch) in degrees (+left, +down: the node's Fick angles of that line of
    sight). Raises ValueError naming the problem: not finite, zero, not in front of the eye, or in a
    frame that is not one of `frames` ('' is taken as the orbit frame)."""
    v = np.array([vector.x, vector.y, vector.z], dtype=float)
    if not np.all(np.isfinite(v)):
        raise ValueError(f"gaze target {v.tolist()} is not finite")
    n = float(np.linalg.norm(v))
    if not n > 1e-9:
        raise ValueError(f"gaze target {v.tolist()} is the zero vector: it has no direction")
    if frame_id and frame_id not in frames:
        raise ValueError(f"gaze target in frame {frame_id!r}; give it in {' or '.join(map(repr, frames))} "
                         "(the generator does not transform frames)")
    x, y, z = v / n
    if not x > 0:
        raise ValueError(f"gaze target {v.tolist()} is not in front of the eye (x must be > 0 in the orbit frame)")
    # to 1e-4 deg, the planner's resolution (it caches step activations per target at that rounding)
    return round(math.degrees(math.atan2(y, x)), 4), round(math.degrees(math.asin(-z)), 4)


class Sequence:
    """Profiles one after another: each holds from its start until the next one starts."""

    def __init__(self, items, rest):
        self.items = items  # [(t_start, profile)]
        self.rest = rest

    def __call__(self, t):
        current = hold(self.rest)
        for t0, prof in self.items:
            if t >= t0:
                current = prof
        return current(t)

    @property
    def end(self):
        return max((p.end for _, p in self.items), default=0.0)


class Shifted:
    """A profile planned from t = 0, played from t_start (absolute simulation time)."""

    def __init__(self, profile, t_start):
        self.profile, self.t_start = profile, t_start

    def __call__(self, t):
        return self.profile(t - self.t_start)


class Eye:
    """One eye the generator drives: its planning model, publisher, schedule and position."""

    def __init__(self, name, sim, planner):
        self.name, self.sim, self.planner = name, sim, planner
        self.muscles = list(sim.muscles)
        self.sequence = None      # the parameter targets' Sequence, in schedule time (t - offset)
        self.period = 0.0         # > 0: the sequence repeats with this period after start_delay
        self.start_delay = 0.0
        self.live = []            # [Shifted] of live targets, in simulation time
        self.offset = 0.0         # simulation time of the first tick (schedule time 0)
        self.last_t = None
        self.position = None      # (yaw, pitch) deg from the last ~/joint_states
        self.last_target = None   # (yaw, pitch) deg of the last live target started
        self.progress = None
        self.pub = None

    def activations(self, now):
        """What to publish at simulation time `now`: the latest live profile that has started,
        else the parameter sequence."""
        for item in reversed(self.live):
            if now >= item.t_start:
                return item(now)
        t = now - self.offset
        if self.period > 0 and t > self.start_delay:
            t = self.start_delay + (t - self.start_delay) % self.period
        return self.sequence(t)


def uses_listing_planner(sim):
    """Six muscles (the obliques): gaze shifts are planned in 3-D on Listing's plane."""
    return {"SO", "IO"} <= set(sim.muscles)


def gaze_pairs(values):
    """The gaze_targets_deg parameter, a flat [yaw1, pitch1, yaw2, pitch2, ...] (deg), as
    [(yaw, pitch)]; raises ValueError naming the problem (odd length, not finite)."""
    values = [float(v) for v in values]
    if len(values) % 2:
        raise ValueError(f"parameter gaze_targets_deg holds (yaw, pitch) pairs as a flat list [yaw1, pitch1, "
                         f"yaw2, pitch2, ...]; got {len(values)} values, an odd number")
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"parameter gaze_targets_deg must be finite, got {values}")
    return list(zip(values[::2], values[1::2]))


def plan_gaze_shift(planner, start, target, t0=0.0):
    """The moving muscles of a gaze shift from `start` to `target` ((yaw, pitch) deg) for one
    eye, from t0. A ListingPlanner (six muscles): its one 3-D plan, all six muscles. Else one
    planner plan per axis that moves by MIN_SHIFT_DEG or more, its agonist's and antagonist's
    segments taken from it. Returns ({muscle: PulseStep}, info), or None when nothing moves."""
    if all(abs(b - a) < MIN_SHIFT_DEG for a, b in zip(start, target)):
        return None
    if isinstance(planner, ListingPlanner):
        # an axis that moves by less than MIN_SHIFT_DEG keeps its start (as the four-recti path holds it)
        goal = tuple(b if abs(b - a) >= MIN_SHIFT_DEG else a for a, b in zip(start, target))
        prof = planner.plan_shift(start, goal, t0=t0)
        return dict(prof.segments), {"kind": "gaze_shift", "start_deg": list(start), "target_deg": list(goal),
                                     "plans": [prof.info]}
    moving, plans = {}, []
    for axis, (a, b) in enumerate(zip(start, target)):
        shift = b - a
        if abs(shift) < MIN_SHIFT_DEG:
            continue
        direction = ("left" if shift > 0 else "right") if axis == 0 else ("down" if shift > 0 else "up")
        prof = planner.plan(abs(shift), direction, start_deg=a, t0=t0)
        moving.update({m: prof.segments[m] for m in agonist_antagonist(direction, planner.sim.eye)})
        plans.append(prof.info)
    if not plans:
        return None
    return moving, {"kind": "gaze_shift", "start_deg": list(start), "target_deg": list(target), "plans": plans}


def onset_profile(shift, current):
    """A planned shift as played from its onset: every muscle starts from `current` (what is
    published at the onset, so the profile continues what the eye holds), the moving ones follow
    their plan from there, the others hold."""
    moving, info = shift
    segments = {}
    for m, a in current.items():
        seg = PulseStep(float(a))
        if m in moving:
            seg = PulseStep(**{**vars(moving[m]), "base": float(a)})
        segments[m] = seg
    return ActivationProfile(segments, info)


class SaccadeGenerator(Node):
    def __init__(self, **kwargs):
        super().__init__("saccade_generator", **kwargs)
        d = self.declare_parameter
        for name in ("model", "parameter_set", "backend", "rom", "eye"):  # the node's, with the node's defaults
            d(name, BY_NAME[name].default, ParameterDescriptor(description="the node's: " + BY_NAME[name].description,
                                                               read_only=True))
        d("eyes", [self.get_parameter("eye").value],
          ParameterDescriptor(description="eyes driven with conjugate targets (default [eye])", read_only=True))
        d("mode", "pulse_step", ParameterDescriptor(description="pulse_step | paper_ramp | live (live targets only)",
                                                    read_only=True))
        d("axis", "horizontal", ParameterDescriptor(description="horizontal | vertical", read_only=True))
        d("targets_deg", [-10.0], ParameterDescriptor(description="gaze positions along the axis, "
                                                                        "+left/+down", read_only=True))
        d("gaze_targets_deg", Parameter.Type.DOUBLE_ARRAY, ParameterDescriptor(
            description="(yaw, pitch) gaze positions, deg (+left/+down), as a flat list [yaw1, pitch1, yaw2, "
                        "pitch2, ...]; when set it replaces targets_deg and axis", read_only=True))
        d("amplitude_deg", 14.0, _range(0.5, 40.0, "one saccade when targets_deg is empty"))
        d("direction", "", ParameterDescriptor(description="left | right | up | down (default: toward the nose)"))
        d("start_delay", 0.05, _range(0.0, 60.0, "s of simulated time before the first saccade"))
        d("interval", 0.3, _range(0.05, 60.0, "s of simulated time between saccade onsets"))
        d("repeat", False, ParameterDescriptor(description="cycle through the targets forever"))
        d("topic", "/eye_dynamics/activations", ParameterDescriptor(
            description="activations topic of the node; {eye} is replaced by the eye's name", read_only=True))
        d("joint_states_topic", "/eye_dynamics/joint_states", ParameterDescriptor(
            description="the node's ~/joint_states (the eye's position); {eye} is replaced by the eye's name",
            read_only=True))
        d("burst_gain", BURST_GAIN, _range(0.01, 1.0, "agonist burst above its step: gain x (1 - exp(-A / "
                                                     "burst_scale_deg)), at most activation 1"))
        d("burst_scale_deg", BURST_SCALE_DEG, _range(0.5, 90.0, "deg, amplitude scale of the burst's saturation"))
        d("pulse_fraction", 0.6, _range(0.1, 1.5, "pulse duration / main-sequence duration"))
        d("slide_tau", SLIDE_TAU, _range(0.0, 0.2, "s, pulse-to-step slide time constant"))
        d("search", True, ParameterDescriptor(description="search the pulse duration on the model (from the held "
                                                           "start); false: pulse_fraction x main-sequence duration",
                                              read_only=True))
        d("search_landings", LANDINGS, ParameterDescriptor(
            description="landings the search may simulate; 0: aim the pulse by the probe alone where the pulse it "
                        f"gives is at least {AIM_MIN_PULSE_S * 1e3:g} ms (about half the time steps; shorter ones "
                        "are searched), four recti only", read_only=True,
            integer_range=[IntegerRange(from_value=0, to_value=20, step=1)]))
        d("activation_dynamics", False, ParameterDescriptor(
            description="true: plan the neural drive for an eye_dynamics with activation_dynamics true (the "
                        "search simulates the activation stage); false: plan the activations", read_only=True))
        p = {n: self.get_parameter(n).value for n in
             ("model", "parameter_set", "backend", "rom", "eye", "eyes", "mode", "axis", "targets_deg",
              "amplitude_deg", "direction", "start_delay", "interval", "repeat", "topic", "joint_states_topic",
              "burst_gain", "burst_scale_deg", "pulse_fraction", "slide_tau", "search", "search_landings",
              "activation_dynamics")}
        try:
            p["gaze_targets_deg"] = gaze_pairs(self.get_parameter("gaze_targets_deg").value)
        except ParameterUninitializedException:
            p["gaze_targets_deg"] = None
        p["eyes"] = list(p["eyes"])
        for name, allowed in (("mode", ("pulse_step", "paper_ramp", "live")), ("axis", ("horizontal", "vertical")),
                              ("eye", ("left", "right")), ("backend", BY_NAME["backend"].choices)):
            if p[name] not in allowed:
                raise ValueError(f"parameter {name} must be one of {allowed}, got {p[name]!r}")
        if not p["eyes"] or any(e not in ("left", "right") for e in p["eyes"]) or len(set(p["eyes"])) < len(p["eyes"]):
            raise ValueError(f"parameter eyes must list distinct eyes out of 'left', 'right', got {p['eyes']}")
        if len(p["eyes"]) > 1 and not all("{eye}" in p[t] for t in ("topic", "joint_states_topic")):
            raise ValueError("with several eyes, topic and joint_states_topic need {eye} (one topic per eye), got "
                             f"{p['topic']!r}, {p['joint_states_topic']!r}")
        if p["direction"] not in ("", "left", "right", "up", "down"):
            raise ValueError(f"parameter direction must be left, right, up or down, got {p['direction']!r}")
        self.p = p
        log = self.get_logger()
        self.eyes = []
        for name in p["eyes"]:
            log.info(f"building the {p['model']} model ({p['parameter_set']}, {name} eye, backend {p['backend']}) "
                     "to plan with; the first start on a model computes its resting equilibrium (~30 s on coarse), "
                     "later starts read it from the cache")
            drive = {"activation_dynamics": True} if p["activation_dynamics"] else {}
            sim = Simulation(p["model"], p["parameter_set"], name, backend=p["backend"], rom=p["rom"] or None, **drive,
                             progress=log_reporter(log.info, f"resting equilibrium, static solves (at most "
                                                             f"{REST_SOLVES_MAX})", REST_SOLVES_MAX,
                                                   every_s=PROGRESS_EVERY_S))
            kind = ListingPlanner if uses_listing_planner(sim) else SaccadePlanner
            planner = kind(sim, burst_gain=p["burst_gain"], burst_scale_deg=p["burst_scale_deg"],
                           pulse_fraction=p["pulse_fraction"], slide_tau=p["slide_tau"], search=p["search"],
                           landings=p["search_landings"])
            self.eyes.append(Eye(name, sim, planner))
        for eye in self.eyes:
            eye.sequence = self._plan(eye)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
        self.by_clock = len(self.eyes) == 1
        for eye in self.eyes:
            eye.pub = self.create_publisher(Float64MultiArray, p["topic"].replace("{eye}", eye.name), qos)
            self.create_subscription(JointState, p["joint_states_topic"].replace("{eye}", eye.name),
                                     lambda msg, eye=eye: self._on_joint_states(eye, msg), qos)
        if self.by_clock:
            self.create_subscription(Clock, "/clock", self._on_clock, QoSProfile(
                depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST))
        self.frames = (("head",) if len(self.eyes) > 1 else ()) + tuple(defaults_for_eye(e.name)["frame_id"]
                                                                        for e in self.eyes)
        self.create_subscription(Vector3Stamped, "~/gaze_target", self._on_target, qos)
        self.done = False
        self.live_used = p["mode"] == "live"   # live targets keep the generator running
        # live planning: the executor thread queues targets (latest wins), the worker plans
        self._cond = threading.Condition()
        self._pending = None    # (yaw, pitch, arrival wall time)
        self._ready = None      # ({eye name: planned shift}, target, arrival, planning s)
        self._stop = False
        self._busy = False      # the worker is planning
        self._announce = None   # (target, arrival, planning s, t_start) until its first publication
        self.latencies = []     # wall s from each live target's arrival to its first activation
        self._worker = threading.Thread(target=self._plan_live, name="live_targets", daemon=True)
        self._worker.start()
        n = len(self.eyes[0].sequence.items)
        self.get_logger().info(f"ready: {n} movement(s), live targets on {self.resolve_topic_name('~/gaze_target')}, "
                               f"waiting for {'/clock' if self.by_clock else 'the eyes ~/joint_states'}")

    # ------------------------------------------------------------------ parameter targets
    def _plan(self, eye):
        p, sim, planner = self.p, eye.sim, eye.planner
        rest = sim.rest_activations
        eye.start_delay = p["start_delay"]
        if p["mode"] == "live":
            return Sequence([], rest)
        if p["mode"] == "paper_ramp":
            # the paper's increment (w_a 0.1129 -> 0.5 in 20 ms) from the MR's resting value,
            # as the saccade experiment runs it (the printed start is below the pretensioned rest)
            a0 = rest["MR"]
            ramp = paper_ramp(rest, start=a0, end=min(1.0, a0 + (0.5 - 0.1129)), t0=p["start_delay"])
            return Sequence([(p["start_delay"], ramp)], rest)
        log = self.get_logger()
        if p["gaze_targets_deg"] is not None:
            return self._plan_pairs(eye, p["gaze_targets_deg"])
        axis = p["axis"]
        if p["targets_deg"]:
            targets = list(p["targets_deg"])
        else:
            # toward the nose of the `eye` parameter's eye (conjugate: the same for every eye)
            direction = p["direction"] or ("right" if p["eye"] == "left" else "left")
            sign = 1.0 if direction in ("left", "down") else -1.0
            targets = [sign * p["amplitude_deg"]]
            axis = "horizontal" if direction in ("left", "right") else "vertical"
        items, pos, t0 = [], 0.0, p["start_delay"]
        for target in targets:
            shift = target - pos
            if abs(shift) < 1e-6:
                continue
            if axis == "horizontal":
                direction = "left" if shift > 0 else "right"
            else:
                direction = "down" if shift > 0 else "up"
            what = f"planning {abs(shift):.1f} deg {direction} from {pos:+.1f} deg" + (
                f" ({eye.name} eye)" if len(self.eyes) > 1 else "")
            search = (f" (a search of at most {planner.max_trials} trial simulations of the saccade)"
                      if planner.max_trials else " (the pulse aimed by the search's probe run)")
            log.info(what + (search if p["search"] else ""))
            # the planner counts its FE solves (static solves and time steps); how many a search
            # takes is not known beforehand, so the line gives the count and the time so far
            planner.progress = log_reporter(log.info, f"{what}: FE solves", None, every_s=PROGRESS_EVERY_S)
            try:
                items.append((t0, planner.plan(abs(shift), direction, start_deg=pos, t0=t0)))
            except OutOfRange as e:
                raise ValueError(f"target {target:+.1f} deg: {e}") from None
            pos, t0 = target, t0 + p["interval"]
        if p["repeat"] and abs(pos) < 1e-9:
            # the pass ends where it began (primary), so it can be repeated as is
            eye.period = t0 - p["start_delay"]
        return Sequence(items, rest)

    def _plan_pairs(self, eye, targets):
        """The Sequence of (yaw, pitch) parameter targets: each shift planned from the last target
        (plan_gaze_shift), the muscles it does not move holding what the last one left."""
        p, planner, log = self.p, eye.planner, self.get_logger()
        items, pos, t0, current = [], (0.0, 0.0), p["start_delay"], dict(eye.sim.rest_activations)
        for target in targets:
            what = (f"planning gaze ({target[0]:+.1f}, {target[1]:+.1f}) deg from ({pos[0]:+.1f}, {pos[1]:+.1f})"
                    + (f" ({eye.name} eye)" if len(self.eyes) > 1 else ""))
            log.info(what)
            planner.progress = log_reporter(log.info, f"{what}: FE solves", None, every_s=PROGRESS_EVERY_S)
            try:
                shift = plan_gaze_shift(planner, pos, target, t0=t0)
            except OutOfRange as e:
                raise ValueError(f"target ({target[0]:+.1f}, {target[1]:+.1f}) deg: {e}") from None
            if shift is None:
                continue
            prof = onset_profile(shift, current)
            items.append((t0, prof))
            current = {m: seg.step for m, seg in prof.segments.items()}
            pos, t0 = tuple(shift[1]["target_deg"]), t0 + p["interval"]
        if p["repeat"] and max(abs(v) for v in pos) < 1e-9:
            eye.period = t0 - p["start_delay"]
        return Sequence(items, eye.sim.rest_activations)

    # ------------------------------------------------------------------ live targets
    def _on_target(self, msg):
        arrival = time.monotonic()
        try:
            yaw, pitch = gaze_target_angles(msg.vector, msg.header.frame_id, self.frames)
        except ValueError as e:
            self.get_logger().error(f"{e}; target dropped")
            return
        missing = [e.name for e in self.eyes if e.position is None]
        if missing:
            self.get_logger().error(f"gaze target ({yaw:+.2f}, {pitch:+.2f}) deg: no joint_states from the "
                                    f"{', '.join(missing)} eye yet, so no start position; target dropped")
            return
        self.live_used = True
        with self._cond:
            if self._pending is not None:
                self.get_logger().warning(f"gaze target ({self._pending[0]:+.2f}, {self._pending[1]:+.2f}) deg "
                                          "superseded by a newer one before its planning started")
            self._pending = (yaw, pitch, arrival)
            self._cond.notify_all()
        self.get_logger().info(f"gaze target: yaw {yaw:+.2f} deg, pitch {pitch:+.2f} deg (+left, +down)")

    def _start_of(self, eye, axis):
        """The planning start on one axis: the measured position, or the last planned target when
        within the planner's landing tolerance of it (its step is cached: no static solves)."""
        measured = eye.position[axis]
        if eye.last_target is not None and abs(measured - eye.last_target[axis]) <= eye.planner.landing_tolerance_deg:
            return eye.last_target[axis]
        return round(measured, 1)

    def _plan_live(self):
        """Worker thread: plan the latest pending target, one after another."""
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._stop or self._pending is not None)
                if self._stop:
                    return
                yaw, pitch, arrival = self._pending
                self._pending, self._busy = None, True
            try:
                self._plan_target(yaw, pitch, arrival)
            finally:
                with self._cond:
                    self._busy = False

    def _plan_target(self, yaw, pitch, arrival):
        """Plan one target for every eye (each on its own model) and hand it to the ticks; a target
        that cannot be planned is logged as an error and dropped."""
        log = self.get_logger()
        began = time.monotonic()
        shifts = {}
        asked = (yaw, pitch)
        try:
            for _ in range(3):  # a target out of reach is clipped to the reach (per axis) and planned again
                try:
                    for eye in self.eyes:
                        start = (self._start_of(eye, 0), self._start_of(eye, 1))
                        what = (f"planning gaze ({yaw:+.2f}, {pitch:+.2f}) deg from ({start[0]:+.2f}, "
                                f"{start[1]:+.2f})" + (f" ({eye.name} eye)" if len(self.eyes) > 1 else ""))
                        log.info(what)
                        eye.planner.progress = log_reporter(log.info, f"{what}: FE solves", None,
                                                            every_s=PROGRESS_EVERY_S)
                        shifts[eye.name] = plan_gaze_shift(eye.planner, start, (yaw, pitch))
                    break
                except OutOfRange as e:
                    if e.reach_deg is None:
                        raise
                    reach = round(CLIP_INSIDE * e.reach_deg, 4)
                    yaw, pitch = (reach, pitch) if e.horizontal else (yaw, reach)
                    log.warning(f"gaze target ({asked[0]:+.2f}, {asked[1]:+.2f}) deg is out of reach ({e}); "
                                f"clipped to ({yaw:+.2f}, {pitch:+.2f}) deg")
            else:
                raise OutOfRange("still out of reach after clipping both axes")
        except OutOfRange as e:
            log.error(f"gaze target ({yaw:+.2f}, {pitch:+.2f}) deg is out of reach: {e}; target dropped")
            return
        except Exception as e:  # noqa: BLE001 - a failed plan drops the target, the generator keeps running
            log.error(f"gaze target ({yaw:+.2f}, {pitch:+.2f}) deg: planning failed ({type(e).__name__}: {e}); "
                      "target dropped")
            return
        if all(shift is None for shift in shifts.values()):
            log.info(f"gaze target ({yaw:+.2f}, {pitch:+.2f}) deg is within {MIN_SHIFT_DEG} deg of the current "
                     "gaze: nothing to do")
            return
        with self._cond:
            self._ready = (shifts, (yaw, pitch), arrival, time.monotonic() - began)

    def _install_ready(self):
        """On a tick: start a planned live target at the same simulation time for every eye (the
        latest time any eye has reached: the others start when they get there)."""
        with self._cond:
            ready, self._ready = self._ready, None
        if ready is None:
            return
        shifts, target, arrival, planning = ready
        t_start = max(e.last_t for e in self.eyes if e.last_t is not None)
        for eye in self.eyes:
            if shifts[eye.name] is not None:
                current = eye.activations(t_start)
                eye.live.append(Shifted(onset_profile(shifts[eye.name], current), t_start))
                del eye.live[:-2]  # the one before plays on while this eye has not reached t_start
            eye.last_target = target
        self._announce = (target, arrival, planning, t_start)

    # ------------------------------------------------------------------ ticks
    def _on_clock(self, msg):
        self._tick(self.eyes[0], msg.clock.sec + 1e-9 * msg.clock.nanosec)

    def _on_joint_states(self, eye, msg):
        if len(msg.position) >= 2 and all(math.isfinite(v) for v in msg.position[:2]):
            eye.position = (math.degrees(msg.position[0]), math.degrees(msg.position[1]))
        if not self.by_clock:
            self._tick(eye, msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)

    def _tick(self, eye, now):
        if eye.last_t is None or now < eye.last_t - 1e-9:
            # the schedule starts at the first tick seen (planning may take longer than the node
            # has been running), and starts over when the node is reset (its clock jumps back,
            # its eye back to primary: live targets played so far are dropped)
            eye.offset = now
            eye.live.clear()
            eye.last_target = None
            eye.progress = None if self.p["repeat"] or self.p["mode"] == "live" else log_reporter(
                self.get_logger().info, "sequence, simulated s" + (f" ({eye.name} eye)" if len(self.eyes) > 1 else ""),
                round(eye.sequence.end + 0.1, 6), every_s=PROGRESS_EVERY_S)
        eye.last_t = now
        self._install_ready()
        if eye.progress is not None:
            eye.progress(round(min(now - eye.offset, eye.sequence.end + 0.1), 6))
        a = eye.activations(now)
        out = Float64MultiArray()
        out.data = [float(a[m]) for m in eye.muscles]
        eye.pub.publish(out)
        if self._announce is not None and now >= self._announce[3]:
            (yaw, pitch), arrival, planning, t_start = self._announce
            self._announce = None
            self.latencies.append(time.monotonic() - arrival)
            self.get_logger().info(
                f"gaze target ({yaw:+.2f}, {pitch:+.2f}) deg: saccade starts at t = {t_start:.3f} s; first activation "
                f"published {self.latencies[-1]:.3f} s after the target arrived (planning {planning:.3f} s)")
        if not self.live_used and not self.p["repeat"] and all(
                e.last_t is not None and e.last_t - e.offset > e.sequence.end + 0.1 for e in self.eyes):
            self.done = True

    def stop(self):
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        self._worker.join(timeout=5.0)


def main(argv=None):
    rclpy.init(args=argv if argv is not None else sys.argv)
    node = None
    signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))
    try:
        node = SaccadeGenerator()
        while rclpy.ok() and not node.done:
            rclpy.spin_once(node, timeout_sec=0.1)
        if node.done:
            node.get_logger().info("sequence finished")
    except (KeyboardInterrupt, ExternalShutdownException):
        # SIGINT lands either as KeyboardInterrupt or, when rclpy's own handler shuts the
        # context down first, as ExternalShutdownException from spin_once: both are a stop
        pass
    except (ValueError, OSError) as e:  # bad parameters; no reduced model file (names the command that trains one)
        print(f"saccade_generator: {e}", file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.stop()
            node.destroy_node()
        shutdown_rclpy()
    return 0


if __name__ == "__main__":
    sys.exit(main())
