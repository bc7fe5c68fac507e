"""saccade_generator: publishes muscle activations that make `eye_dynamics` saccade.

Profiles come from the core (eye_orbit_core.saccade): the pulse-step with antagonist
inhibition that the planner finds for each gaze shift on the same model, or the paper's MR
ramp. The generator follows the node's simulation clock (/clock): at every tick it publishes
the profile's activations for that time, so it keeps step with the physics at any
real-time factor.

Parameters: model, parameter_set, eye (the node's; the planner steps the same model),
mode (pulse_step | paper_ramp), axis (horizontal | vertical), targets_deg (positions along the
axis, +left / +down, 0 = primary; the default [-10] looks 10 deg right; docs/validation.md),
or amplitude_deg + direction for one saccade (used when targets_deg is empty), start_delay and
interval (s of simulated time, counted from the first /clock tick the generator sees), repeat,
topic, burst_gain, burst_scale_deg, pulse_fraction, slide_tau, search.

Progress: building the model (the resting equilibrium, when not cached) and planning (one line
per trial simulation of the pulse search) are logged with the fraction done and an ETA; while
the sequence plays, a line every few seconds says how far through it the clock is.
"""
import signal
import sys

import rclpy
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray

from eye_orbit_core.progress import log_reporter
from eye_orbit_core.saccade import BURST_GAIN, BURST_SCALE_DEG, SLIDE_TAU, OutOfRange, SaccadePlanner, hold, paper_ramp
from eye_orbit_core.simulation import Simulation
from eye_orbit_ros.eye_dynamics import REST_SOLVES_MAX
from eye_orbit_ros.parameters import BY_NAME

PROGRESS_EVERY_S = 3.0  # wall s between progress lines


def _range(lo, hi, text):
    return ParameterDescriptor(description=text,
                               floating_point_range=[FloatingPointRange(from_value=lo, to_value=hi)])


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


class SaccadeGenerator(Node):
    def __init__(self):
        super().__init__("saccade_generator")
        d = self.declare_parameter
        for name in ("model", "parameter_set", "eye"):  # the node's, with the node's defaults
            d(name, BY_NAME[name].default, ParameterDescriptor(description="the node's: " + BY_NAME[name].description,
                                                               read_only=True))
        d("mode", "pulse_step", ParameterDescriptor(description="pulse_step | paper_ramp", read_only=True))
        d("axis", "horizontal", ParameterDescriptor(description="horizontal | vertical", read_only=True))
        d("targets_deg", [-10.0], ParameterDescriptor(description="gaze positions along the axis, "
                                                                        "+left/+down", read_only=True))
        d("amplitude_deg", 14.0, _range(0.5, 40.0, "one saccade when targets_deg is empty"))
        d("direction", "", ParameterDescriptor(description="left | right | up | down (default: toward the nose)"))
        d("start_delay", 0.05, _range(0.0, 60.0, "s of simulated time before the first saccade"))
        d("interval", 0.3, _range(0.05, 60.0, "s of simulated time between saccade onsets"))
        d("repeat", False, ParameterDescriptor(description="cycle through the targets forever"))
        d("topic", "/eye_dynamics/activations", ParameterDescriptor(read_only=True))
        d("burst_gain", BURST_GAIN, _range(0.01, 1.0, "agonist burst above its step: gain x (1 - exp(-A / "
                                                     "burst_scale_deg)), at most activation 1"))
        d("burst_scale_deg", BURST_SCALE_DEG, _range(0.5, 90.0, "deg, amplitude scale of the burst's saturation"))
        d("pulse_fraction", 0.6, _range(0.1, 1.5, "pulse duration / main-sequence duration"))
        d("slide_tau", SLIDE_TAU, _range(0.0, 0.2, "s, pulse-to-step slide time constant"))
        d("search", True, ParameterDescriptor(description="search the pulse duration on the model (from rest); "
                                                           "false: pulse_fraction x main-sequence duration",
                                              read_only=True))
        p = {n: self.get_parameter(n).value for n in
             ("model", "parameter_set", "eye", "mode", "axis", "targets_deg", "amplitude_deg", "direction",
              "start_delay", "interval", "repeat", "topic", "burst_gain", "burst_scale_deg", "pulse_fraction",
              "slide_tau", "search")}
        for name, allowed in (("mode", ("pulse_step", "paper_ramp")), ("axis", ("horizontal", "vertical")),
                              ("eye", ("left", "right"))):
            if p[name] not in allowed:
                raise ValueError(f"parameter {name} must be one of {allowed}, got {p[name]!r}")
        if p["direction"] not in ("", "left", "right", "up", "down"):
            raise ValueError(f"parameter direction must be left, right, up or down, got {p['direction']!r}")
        self.p = p
        log = self.get_logger()
        log.info(f"building the {p['model']} model ({p['parameter_set']}) to plan with; the first start on a "
                 "model computes its resting equilibrium (~30 s on coarse), later starts read it from the cache")
        self.sim = Simulation(p["model"], p["parameter_set"], p["eye"], progress=log_reporter(
            log.info, f"resting equilibrium, static solves (at most {REST_SOLVES_MAX})", REST_SOLVES_MAX,
            every_s=PROGRESS_EVERY_S))
        self.muscles = self.sim.muscles
        self.sequence = self._plan()
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
        self.pub = self.create_publisher(Float64MultiArray, p["topic"], qos)
        self.create_subscription(Clock, "/clock", self._on_clock, QoSProfile(
            depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST))
        self.offset = 0.0
        self.done = False
        self.last_t = None
        self._progress = None
        self.get_logger().info(f"ready: {len(self.sequence.items)} movement(s), waiting for /clock")

    def _plan(self):
        p, sim = self.p, self.sim
        rest = sim.rest_activations
        if p["mode"] == "paper_ramp":
            # the paper's increment (w_a 0.1129 -> 0.5 in 20 ms) from the MR's resting value,
            # as the saccade experiment runs it (the printed start is below the pretensioned rest)
            a0 = rest["MR"]
            ramp = paper_ramp(rest, start=a0, end=min(1.0, a0 + (0.5 - 0.1129)), t0=p["start_delay"])
            self.period, self.final = 0.0, 0.0
            return Sequence([(p["start_delay"], ramp)], rest)
        planner = SaccadePlanner(sim, burst_gain=p["burst_gain"], burst_scale_deg=p["burst_scale_deg"],
                                 pulse_fraction=p["pulse_fraction"], slide_tau=p["slide_tau"], search=p["search"])
        log = self.get_logger()
        if p["targets_deg"]:
            targets = list(p["targets_deg"])
        else:
            direction = p["direction"] or ("right" if p["eye"] == "left" else "left")
            sign = 1.0 if direction in ("left", "down") else -1.0
            targets = [sign * p["amplitude_deg"]]
            p["axis"] = "horizontal" if direction in ("left", "right") else "vertical"
        items, pos, t0 = [], 0.0, p["start_delay"]
        for target in targets:
            shift = target - pos
            if abs(shift) < 1e-6:
                continue
            if p["axis"] == "horizontal":
                direction = "left" if shift > 0 else "right"
            else:
                direction = "down" if shift > 0 else "up"
            what = f"planning {abs(shift):.1f} deg {direction} from {pos:+.1f} deg"
            log.info(what + (f" (a search of at most {planner.max_trials} trial simulations of the saccade)"
                             if p["search"] else ""))
            # the planner counts its FE solves (static solves and time steps); how many a search
            # takes is not known beforehand, so the line gives the count and the time so far
            planner.progress = log_reporter(log.info, f"{what}: FE solves", None, every_s=PROGRESS_EVERY_S)
            try:
                items.append((t0, planner.plan(abs(shift), direction, start_deg=pos, t0=t0)))
            except OutOfRange as e:
                raise ValueError(f"target {target:+.1f} deg: {e}") from None
            pos, t0 = target, t0 + p["interval"]
        self.period = t0 - p["start_delay"]  # one pass through the targets
        self.final = pos
        return Sequence(items, rest)

    def _on_clock(self, msg):
        now = msg.clock.sec + 1e-9 * msg.clock.nanosec
        if self.last_t is None or now < self.last_t - 1e-9:
            # the schedule starts at the first tick seen (planning may take longer than the node
            # has been running), and starts over when the node is reset (its clock jumps back)
            self.offset = now
            self._progress = None if self.p["repeat"] else log_reporter(
                self.get_logger().info, "sequence, simulated s", round(self.sequence.end + 0.1, 6),
                every_s=PROGRESS_EVERY_S)
        self.last_t = now
        t = now - self.offset
        if self._progress is not None:
            self._progress(round(t, 6))
        local = t
        if self.p["repeat"] and self.period > 0 and abs(self.final) < 1e-9:
            # the pass ends where it began (primary), so it can be repeated as is
            local = self.p["start_delay"] + (t - self.p["start_delay"]) % self.period if t > self.p["start_delay"] else t
        a = self.sequence(local)
        out = Float64MultiArray()
        out.data = [float(a[m]) for m in self.muscles]
        self.pub.publish(out)
        if not self.p["repeat"] and t > self.sequence.end + 0.1:
            self.done = True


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
    except ValueError as e:
        print(f"saccade_generator: {e}", file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
