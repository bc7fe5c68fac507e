"""The main job, end to end (what `make demo` runs; launch/demo.launch.py does the same on a
ROS 2 install): start `saccade_generator` (it plans its saccades on the model), then
`eye_dynamics` (coarse model, recording a bag) as separate processes through the installed
executables, exactly as `ros2 run` would; when the generator has finished its sequence, stop
the node with SIGINT (the bag is finalized), analyse the bag and print a summary.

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
    ap.add_argument("--targets", default="-10.0", help="horizontal gaze targets, deg (+left), comma separated")
    ap.add_argument("--real-time-factor", type=float, default=1.0)
    ap.add_argument("--timeout", type=float, default=3600.0, help="give up after this many wall seconds")
    args = ap.parse_args(argv)
    try:
        targets = [float(x) for x in args.targets.split(",") if x.strip()]
    except ValueError:
        raise SystemExit(f"demo: --targets must be numbers separated by commas, got {args.targets!r}")
    with Heartbeat() as hb:
        return _run(args, targets, hb)


def _run(args, targets, hb):
    say = hb.say
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    env.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))  # no cross-talk with other runs
    env.update(PYTHONUNBUFFERED="1", RCUTILS_LOGGING_BUFFERED_STREAM="0")
    t_start = time.perf_counter()
    failure = None  # the first ERROR line of the node, if it stops with one
    same = ["-p", f"model:={args.model}", "-p", f"parameter_set:={args.parameter_set}"]
    gen_cmd = [_exe(args.install, "saccade_generator"), "--ros-args", *same, "-p", f"mode:={args.mode}",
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
    node = None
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
        while gen.poll() is None:
            time.sleep(0.5)
            if not running and any("ready:" in line for line in node_lines):
                running = True
                hb.set_phase("eye_dynamics running the saccade sequence (the generator's lines give the progress)")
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
    say(f"analysis: {out / bag.stem} (plots, summary.json)")
    if failure:
        say(f"the node stopped with an error, the bag holds the run up to it: {failure}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
