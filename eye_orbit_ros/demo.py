"""The main job, end to end (what `make demo` runs; launch/demo.launch.py does the same on a
ROS 2 install): start `saccade_generator` (it plans its saccades on the model), then
`eye_dynamics` (coarse model, recording a bag) as separate processes through the installed
executables, exactly as `ros2 run` would; when the sequence is done, stop the node with SIGINT
(the bag is finalized), analyse the bag and print a summary.

Backend rom (the default): both run on the shipped reduced model at real_time_factor 1, and the
demo itself acts as the vision system of an eye head: it publishes a sequence of gaze targets
(4 directions, returns to primary, a 20 deg saccade) on the generator's ~/gaze_target, each
`--interval` s of the node's simulated time after the previous one's plan is done; the summary
gives each target, where the eye held before the next one, and the measured real-time factor. Backend fe (`--backend fe`) is the FE
demo as before: the generator's planned saccade(s) to `--targets` on the FE model.

The children's output is streamed with a prefix (their progress lines: fraction done and ETA
of the resting equilibrium, the planning and the sequence); when nothing was printed for
HEARTBEAT_S seconds, a heartbeat line says what the demo is waiting for, so it is never silent
for more than 5 s.
"""
import argparse
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HEARTBEAT_S = 4.0  # a line at least this often: never more than 5 s of silence


class Heartbeat:
    """Prints every line of the demo (say), and 'demo: <phase>, <n> s so far' whenever nothing was
    printed for `every_s` seconds (check, called by its own thread twice a second)."""

    def __init__(self, every_s=HEARTBEAT_S, clock=time.monotonic, out=None):
        self.every_s, self.clock = every_s, clock
        self.out = out or (lambda line: print(line, flush=True))
        self.phase = "starting"
        self._lock = threading.Lock()
        self._t0 = self._last = clock()
        self._phase_t0 = self._t0
        self._stop = threading.Event()

    def set_phase(self, phase):
        with self._lock:
            self.phase, self._phase_t0 = phase, self.clock()

    def say(self, line):
        with self._lock:
            self.out(line)
            self._last = self.clock()

    def check(self):
        with self._lock:
            now = self.clock()
            if now - self._last < self.every_s:
                return
            line = f"demo: {self.phase}, {now - self._phase_t0:.0f} s so far"
        self.say(line)

    def __enter__(self):
        def beat():
            while not self._stop.wait(0.5):
                self.check()
        threading.Thread(target=beat, name="demo heartbeat", daemon=True).start()
        return self

    def __exit__(self, *exc):
        self._stop.set()


def _exe(install, name):
    path = Path(install) / "eye_orbit_ros" / "lib" / "eye_orbit_ros" / name
    if not os.access(path, os.X_OK):
        raise SystemExit(f"demo: {path} is missing; run scripts/setup.sh (colcon build) first")
    return str(path)


def _pump(proc, prefix, lines, say, ready=None, word=None):
    """Echo a child's output with a prefix; set `ready` when `word` appears."""
    for raw in proc.stdout:
        line = raw.rstrip()
        lines.append(line)
        say(f"[{prefix}] {line}")
        if ready is not None and word in line:
            ready.set()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--install", default=str(ROOT / "install"), help="colcon install base")
    ap.add_argument("--out", default=str(ROOT / "bags" / "demo"), help="directory for the bag and the analysis")
    ap.add_argument("--model", default="coarse")
    ap.add_argument("--parameter-set", default="calibrated", choices=["calibrated", "seed"])
    ap.add_argument("--mode", default="pulse_step", choices=["pulse_step", "paper_ramp"],
                    help="saccade_generator's profiles: the planner's pulse-steps or the paper's MR ramp")
    ap.add_argument("--backend", default="rom", choices=["rom", "fe"],
                    help="rom: the shipped reduced model, live targets, real time; fe: the FE model (slow motion)")
    ap.add_argument("--rom", default="", help="reduced-model file (default: the shipped one)")
    ap.add_argument("--targets", default=None,
                    help="gaze targets, comma separated: backend fe: horizontal positions in deg (+left; default "
                         "-10); backend rom: yaw:pitch pairs in deg (+left, +down; default: 4 directions with "
                         "returns and a 20 deg saccade)")
    ap.add_argument("--interval", type=float, default=0.4, help="backend rom: s of simulated time per target")
    ap.add_argument("--real-time-factor", type=float, default=1.0)
    ap.add_argument("--timeout", type=float, default=3600.0, help="give up after this many wall seconds")
    args = ap.parse_args(argv)
    try:
        targets = _targets(args)
    except ValueError as e:
        raise SystemExit(f"demo: --targets: {e}")
    with Heartbeat() as hb:
        return _run(args, targets, hb)


LIVE_SEQUENCE = "-10:0,0:0,10:0,0:0,0:-10,0:0,0:10,0:0,-20:0,0:0"


def _targets(args):
    """--targets as floats (backend fe) or (yaw, pitch) pairs (backend rom); ValueError names the problem."""
    text = args.targets if args.targets is not None else ("-10.0" if args.backend == "fe" else LIVE_SEQUENCE)
    items = [x.strip() for x in text.split(",") if x.strip()]
    if not items:
        raise ValueError("no targets")
    try:
        if args.backend == "fe":
            return [float(x) for x in items]
        pairs = [tuple(float(v) for v in x.split(":")) for x in items]
    except ValueError:
        raise ValueError(f"expected {'numbers' if args.backend == 'fe' else 'yaw:pitch pairs'} separated by "
                         f"commas, got {text!r}") from None
    if any(len(p) != 2 for p in pairs):
        raise ValueError(f"each target is yaw:pitch (deg), got {text!r}")
    return pairs


PLAN_OUTCOMES = ("saccade starts at", "nothing to do", "target dropped")  # the generator's line per live target


class TargetPlayer:
    """The demo's vision system: publishes each gaze target on the generator's ~/gaze_target once the
    previous one's plan is done (outcomes(): how many of the generator's lines said so) and the
    node's simulated time (its ~/joint_states stamps) has moved `interval` s past that, and keeps
    the gaze the eye held just before each next target (or the end)."""

    def __init__(self, targets, interval, domain_id, outcomes):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from geometry_msgs.msg import Vector3Stamped
        from sensor_msgs.msg import JointState
        self.targets, self.interval = list(targets), float(interval)
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = rclpy.create_node("demo_targets", context=self.ctx)
        self.pub = self.node.create_publisher(Vector3Stamped, "/saccade_generator/gaze_target", 10)
        self._msg = Vector3Stamped
        self.node.create_subscription(JointState, "/eye_dynamics/joint_states", self._on_state, 50)
        self.t_sim, self.position, self.next_at, self.k = None, None, None, 0
        self.outcomes, self.waiting = outcomes, False
        self.held = []  # (target, (yaw, pitch) deg held before the next target)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        threading.Thread(target=self.ex.spin, daemon=True).start()

    def _on_state(self, m):
        import math
        self.t_sim = m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
        self.position = (math.degrees(m.position[0]), math.degrees(m.position[1]))
        if self.next_at is None:
            self.next_at = self.t_sim + 0.05
        if self.waiting and self.outcomes() >= self.k:  # the last target's plan is done: count from here
            self.waiting, self.next_at = False, self.t_sim + self.interval
        # a target goes out only once the generator's subscription is matched: the publisher is
        # volatile, so one published before discovery is lost and its plan never comes
        matched = self.k >= len(self.targets) or self.pub.get_subscription_count() > 0
        if not self.waiting and self.t_sim >= self.next_at and self.k <= len(self.targets) and matched:
            if self.k > 0:
                self.held.append((self.targets[self.k - 1], self.position))
            if self.k < len(self.targets):
                self._publish(*self.targets[self.k])
                self.waiting = True
            self.k += 1

    def _publish(self, yaw_deg, pitch_deg):
        import math
        y, p = math.radians(yaw_deg), math.radians(pitch_deg)
        msg = self._msg()
        msg.header.frame_id = ""  # the orbit frame: x forward, y left, z up
        msg.vector.x, msg.vector.y, msg.vector.z = math.cos(p) * math.cos(y), math.cos(p) * math.sin(y), -math.sin(p)
        self.pub.publish(msg)

    @property
    def finished(self):
        return self.k > len(self.targets)

    def close(self):
        import rclpy
        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


def _run(args, targets, hb):
    say = hb.say
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    env.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))  # no cross-talk with other runs
    env.update(PYTHONUNBUFFERED="1", RCUTILS_LOGGING_BUFFERED_STREAM="0")
    t_start = time.perf_counter()
    failure = None  # the first ERROR line of the node, if it stops with one
    live = args.backend == "rom"
    same = ["-p", f"model:={args.model}", "-p", f"parameter_set:={args.parameter_set}",
            "-p", f"backend:={args.backend}"] + (["-p", f"rom:={args.rom}"] if args.rom else [])
    gen_cmd = [_exe(args.install, "saccade_generator"), "--ros-args", *same]
    # live targets: the planner's rule for the pulse (no dynamic search), so that a plan takes
    # a few static solves and the next target is not waiting for it (with the search, 2026-12-22:
    # the ten targets held 0.25-1.0 deg off instead of 0.09-2.1, but plans took 2.9-9.3 s beside
    # the stepping node and the demo 124 s instead of 84; docs/benchmarks.md)
    gen_cmd += ["-p", "mode:=live", "-p", "search:=false"] if live else ["-p", f"mode:={args.mode}",
                                                   "-p", f"targets_deg:=[{','.join(repr(t) for t in targets)}]"]
    node_cmd = [_exe(args.install, "eye_dynamics"), "--ros-args", *same,
                "-p", "log.enabled:=true", "-p", f"log.path:={out}/",
                "-p", f"real_time_factor:={args.real_time_factor}",
                "-p", "output_rate_hz:=1000.0"]  # /clock every step: the generator follows it
    say("demo: " + " ".join(gen_cmd))
    hb.set_phase("waiting for saccade_generator to build the model and plan (its lines give the progress)")
    gen = subprocess.Popen(gen_cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    ready, gen_lines, node_lines = threading.Event(), [], []
    threading.Thread(target=_pump, args=(gen, "saccade_generator", gen_lines, say, ready, "ready:"), daemon=True).start()
    node = player = None
    try:
        while not ready.wait(1.0):
            if gen.poll() is not None:
                raise SystemExit(f"demo: saccade_generator exited with {gen.returncode} before it was ready")
            if time.perf_counter() - t_start > args.timeout:
                raise SystemExit("demo: timed out while the generator planned")
        say("demo: " + " ".join(node_cmd))
        hb.set_phase("eye_dynamics starting (loading the model; the first start computes its resting equilibrium)")
        node = subprocess.Popen(node_cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        threading.Thread(target=_pump, args=(node, "eye_dynamics", node_lines, say), daemon=True).start()
        t_run = time.perf_counter()
        running = False
        if live:
            player = TargetPlayer(targets, args.interval, int(env["ROS_DOMAIN_ID"]),
                                  lambda: sum(any(w in line for w in PLAN_OUTCOMES) for line in list(gen_lines)))
        while (gen.poll() is None) if not live else not player.finished:
            time.sleep(0.5)
            if not running and any("ready:" in line for line in node_lines):
                running = True
                hb.set_phase("eye_dynamics running the saccade sequence (the generator's lines give the progress)"
                             if not live else f"eye_dynamics running; the demo publishes {len(targets)} gaze targets")
            if live and gen.poll() is not None:
                raise SystemExit(f"demo: saccade_generator exited with {gen.returncode} during the run")
            if live and running and player.k:
                hb.set_phase(f"gaze target {min(player.k, len(targets))} of {len(targets)} published "
                             f"(simulated time {player.t_sim:.2f} s)")
            if node.poll() is not None:
                raise SystemExit(f"demo: eye_dynamics exited with {node.returncode} during the run")
            errors = [line for line in node_lines if "[ERROR]" in line]
            if errors:  # the node paused (its clock stopped): stop, but keep and analyse the bag
                failure = errors[0]
                break
            if time.perf_counter() - t_start > args.timeout:
                raise SystemExit("demo: timed out")
        wall = time.perf_counter() - t_run
    finally:
        if player is not None:
            player.close()
        hb.set_phase("stopping the processes (the node finalizes its bag)")
        for p in (gen, node):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in (gen, node):
            if p is not None:
                try:
                    p.wait(30)
                except subprocess.TimeoutExpired:
                    p.kill()
    if node.returncode != 0:
        raise SystemExit(f"demo: eye_dynamics ended with exit code {node.returncode}")
    bags = sorted(out.glob("*.mcap"), key=lambda p: p.stat().st_mtime)
    if not bags:
        raise SystemExit(f"demo: no bag was written in {out}")
    bag = bags[-1]
    from eye_orbit_core.analysis import analyze
    hb.set_phase(f"analysing {bag.name}")
    summary = analyze(bag, out / bag.stem, log=lambda s: say(f"demo: {s}"))
    say("")
    say("=== eye-orbit demo summary ===")
    say(f"bag: {bag}  ({summary['bag']['duration_s']:.3f} s simulated, "
          f"{sum(summary['bag']['message_counts'].values())} messages)")
    rtf = summary.get("real_time_factor_measured")
    say(f"real-time factor: target {args.real_time_factor:g}, measured "
          f"{rtf if rtf is None else format(rtf, '.3f')} (wall time of the run {wall:.1f} s)")
    for i, mv in enumerate(summary["movements"], 1):
        forces = ", ".join(f"{k} {v:.3f}" for k, v in (mv.get("peak_force_N") or {}).items())
        say(f"saccade {i}: {mv['amplitude_deg']:.2f} deg {mv['direction']}, duration {mv['duration_ms']:.1f} ms, "
              f"peak velocity {mv['peak_velocity_deg_s']:.0f} deg/s; peak tensions (N): {forces}")
    if not summary["movements"]:
        say("no saccade was detected in the bag")
    if player is not None:
        say("gaze targets (yaw, pitch deg; +left, +down) and where the eye held before the next one:")
        for (ty, tp), (hy, hp) in player.held:
            say(f"  target ({ty:+6.1f}, {tp:+6.1f}): held ({hy:+6.2f}, {hp:+6.2f}), "
                f"off by {((hy - ty) ** 2 + (hp - tp) ** 2) ** 0.5:.2f} deg")
    say(f"analysis: {out / bag.stem} (plots, summary.json)")
    if failure:
        say(f"the node stopped with an error, the bag holds the run up to it: {failure}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
