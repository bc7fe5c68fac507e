"""Real time on the reduced model, measured side by side with the FE model in one run.

1. Planning: one saccade (10 deg to the right from primary, the planner's pulse search on) on the
   reduced model and on the FE model: wall time per saccade, and where each lands (on the reduced
   model also a second time in the same process, as a live generator plans).
2. Live, one eye: eye_dynamics (real_time_factor 1, outputs every step = 1 kHz, recording) and
   saccade_generator (mode live, planning on the reduced model) run as processes, as `ros2 run`
   starts them; this script publishes a sequence of gaze targets (4 directions, returns to primary,
   a 20 deg one) on the generator's ~/gaze_target, each when the previous saccade has had
   `--interval` s of simulated time, and stamps every ~/joint_states and activation message on
   arrival. From those: the real-time factor per 100 ms of simulated time (median, worst), missed
   steps (gaps in the stamps), the spread of the step starts at RTF 1 (inter-arrival time minus dt,
   p99), and the latency from a target to the first activation of its plan (the generator's log).
   Then the same with the FE model behind the node (the generator still plans on the reduced
   model, so both nodes get the same commands), for the first target only (it cannot keep up).
3. Two eyes: the same sequence with a left and a right node in namespaces and one generator
   (launch/two_eyes.launch.py's layout).

Run: .venv/bin/python benchmarks/bench_rom.py [--model coarse] [--rom FILE] [--skip-fe-planning]
"""
import argparse
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402

from support.machine import machine  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
LIB = ROOT / "install" / "eye_orbit_ros" / "lib" / "eye_orbit_ros"
DOMAIN = 200 + os.getpid() % 30
# (yaw, pitch) deg, +yaw left, +pitch down: 4 directions, returns, a 20 deg one
SEQUENCE = [(-10, 0), (0, 0), (10, 0), (0, 0), (0, -10), (0, 0), (0, 10), (0, 0), (-20, 0), (0, 0)]


def ms(x):
    return f"{x * 1e3:.2f} ms"


def planning(model, rom, with_fe):
    from eye_orbit_core.saccade import SaccadePlanner
    from eye_orbit_core.simulation import Simulation
    print("\n1. planning one 10 deg saccade to the right from primary (pulse search on)")
    rows = [("rom", dict(backend="rom", rom=rom))] + ([("fe", {})] if with_fe else [])
    for label, kw in rows:
        t0 = time.perf_counter()
        sim = Simulation(model, **kw)
        build = time.perf_counter() - t0
        # the first plan in a process also loads the compiled kernels; a live generator has
        # planned before, so the same plan by a fresh planner is timed again (ROM only)
        for run in ("first", "again") if label == "rom" else ("first",):
            planner = SaccadePlanner(sim)
            t0 = time.perf_counter()
            prof = planner.plan(10.0, "right")
            wall = time.perf_counter() - t0
            s = prof.info["search"]
            print(f"  {label} ({run} plan in the process): {wall:.2f} s for the plan ({planner.static_solves} static "
                  f"solves, {s['steps']} time steps; model set-up {build:.1f} s); pulse "
                  f"{prof.info['pulse_s'] * 1e3:.0f} ms, lands {s['landing_error_deg']:+.2f} deg from the target")


class Watch:
    """Arrival times (monotonic s) of the stamps of each eye's ~/joint_states, in a spinning rclpy
    node of this process, and a publisher of gaze targets."""

    def __init__(self, ctx, namespaces, target_topic):
        import rclpy
        from geometry_msgs.msg import Vector3Stamped
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile
        from sensor_msgs.msg import JointState
        self.node = rclpy.create_node("bench_rom_watch", context=ctx)
        self.lock = threading.Lock()
        self.states = {ns: [] for ns in namespaces}     # (stamp ns, arrival, position)
        for ns in namespaces:
            self.node.create_subscription(JointState, f"{ns}/eye_dynamics/joint_states",
                                          lambda m, ns=ns: self._state(ns, m), QoSProfile(depth=5000))
        self.target = self.node.create_publisher(Vector3Stamped, target_topic, 10)
        self.Vector3Stamped = Vector3Stamped
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)
        threading.Thread(target=self.ex.spin, daemon=True).start()

    def _state(self, ns, m):
        with self.lock:
            self.states[ns].append((m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, time.monotonic(),
                                    tuple(m.position)))

    def sim_time(self, ns):
        with self.lock:
            return self.states[ns][-1][0] * 1e-9 if self.states[ns] else None

    def publish_target(self, yaw_deg, pitch_deg):
        y, p = np.radians(yaw_deg), np.radians(pitch_deg)
        msg = self.Vector3Stamped()
        msg.header.frame_id = ""  # the orbit frame: x forward, y left, z up
        msg.vector.x, msg.vector.y, msg.vector.z = (float(np.cos(p) * np.cos(y)), float(np.cos(p) * np.sin(y)),
                                                    float(-np.sin(p)))
        self.target.publish(msg)
        return time.monotonic()

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()


def _start(name, params, ns=None, log=None):
    args = [str(LIB / name), "--ros-args"] + [a for p in params for a in ("-p", p)]
    if ns:
        args += ["-r", f"__ns:={ns}"]
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN), PYTHONUNBUFFERED="1")
    return subprocess.Popen(args, env=env, stdout=log or subprocess.DEVNULL, stderr=subprocess.STDOUT)


def _stop(*procs):
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            p.wait(60)
        except subprocess.TimeoutExpired:
            p.kill()


def figures(states, dt, windows_s=0.1):
    """RTF per window of simulated time, gaps, inter-arrival spread, from [(stamp ns, arrival s, pos)]."""
    stamps = np.array([s for s, _, _ in states], dtype=np.int64)
    wall = np.array([w for _, w, _ in states])
    order = np.argsort(stamps)
    stamps, wall = stamps[order], wall[order]
    keep = np.concatenate([[True], np.diff(stamps) > 0])
    stamps, wall = stamps[keep], wall[keep]
    gaps = int(np.sum(np.diff(stamps) > round(dt * 1e9 * 1.5)))
    t = stamps * 1e-9
    edges = np.arange(t[0], t[-1], windows_s)
    rtf = []
    for a, b in zip(edges, edges[1:]):
        i, j = np.searchsorted(t, a), np.searchsorted(t, b)
        if j > i and wall[j - 1] > wall[i]:
            rtf.append((t[j - 1] - t[i]) / (wall[j - 1] - wall[i]))
    spread = np.abs(np.diff(wall) - dt)
    return {"steps": len(t), "simulated_s": float(t[-1] - t[0]), "gaps": gaps,
            "rtf_median": float(np.median(rtf)) if rtf else None, "rtf_worst": float(min(rtf)) if rtf else None,
            "spread_p99": float(np.percentile(spread, 99)) if len(spread) else None,
            "overall_rtf": float((t[-1] - t[0]) / (wall[-1] - wall[0])) if wall[-1] > wall[0] else None}


def live(model, rom, backend, namespaces, sequence, interval, max_wall, bag_dir):
    """One live run; returns per-eye figures and target latencies."""
    import rclpy
    from rclpy.context import Context
    bag_dir.mkdir(parents=True, exist_ok=True)
    eyes = ["left", "right"][:len(namespaces)] if len(namespaces) > 1 else ["left"]
    common = [f"model:={model}"] + ([f"rom:={rom}"] if rom else [])
    nodes = []
    logs = []
    for ns, eye in zip(namespaces, eyes):
        log = open(bag_dir / f"node{ns.replace('/', '_')}.log", "w")
        logs.append(log)
        nodes.append(_start("eye_dynamics", common + [f"backend:={backend}", f"eye:={eye}", "real_time_factor:=1.0",
                                                      "output_rate_hz:=1000.0", "log.enabled:=true",
                                                      f"log.path:={bag_dir}/{eye}.mcap",
                                                      f"publish_clock:={'true' if len(namespaces) == 1 else 'false'}"],
                            ns or None, log))
    gen_params = common + ["backend:=rom", "mode:=live", "search:=false"]
    if len(namespaces) > 1:
        gen_params += [f"eyes:=[{','.join(eyes)}]", "topic:=/{eye}_eye/eye_dynamics/activations",
                       "joint_states_topic:=/{eye}_eye/eye_dynamics/joint_states"]
    else:
        gen_params += [f"topic:={namespaces[0]}/eye_dynamics/activations",
                       f"joint_states_topic:={namespaces[0]}/eye_dynamics/joint_states"]
    gen_log = open(bag_dir / "generator.log", "w")
    logs.append(gen_log)
    gen = _start("saccade_generator", gen_params, None, gen_log)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    watch = Watch(ctx, namespaces, "/saccade_generator/gaze_target")
    try:
        t0 = time.monotonic()
        while any(watch.sim_time(ns) is None for ns in namespaces) or \
                "ready:" not in (bag_dir / "generator.log").read_text():
            if time.monotonic() - t0 > 600 or gen.poll() is not None or any(n.poll() is not None for n in nodes):
                raise RuntimeError(f"the nodes did not start; see the logs in {bag_dir}")
            time.sleep(0.2)
        print(f"  {backend}: started in {time.monotonic() - t0:.1f} s")
        t_run = time.monotonic()
        for k, (yaw, pitch) in enumerate(sequence):
            ns = namespaces[0]
            t_sim0 = watch.sim_time(ns)
            watch.publish_target(yaw, pitch)
            while watch.sim_time(ns) - t_sim0 < interval and time.monotonic() - t_run <= max_wall:
                time.sleep(0.002)
            if time.monotonic() - t_run > max_wall:
                print(f"  {backend}: stopped after {k + 1} of {len(sequence)} targets: {max_wall:.0f} s of wall time")
                break
    finally:
        _stop(gen, *nodes)
        watch.close()
        rclpy.shutdown(context=ctx)
        for f in logs:
            f.close()
    # the generator's own account of each live target: arrival -> first activation of its plan
    said = re.findall(r"first activation published ([0-9.]+) s after the target arrived \(planning ([0-9.]+) s\)",
                      (bag_dir / "generator.log").read_text())
    return {ns: figures(watch.states[ns], 1e-3) for ns in namespaces}, [float(a) for a, _ in said]


def _g(x, spec=".3g"):
    return "n/a" if x is None else format(x, spec)


def report(label, figs, latencies):
    for ns, f in figs.items():
        if f["rtf_median"] is None:
            print(f"  {label} {ns or 'one eye'}: {f['steps']} states over {f['simulated_s']:.3f} s simulated: "
                  f"too few for a 100 ms window; overall RTF {_g(f['overall_rtf'])}")
            continue
        print(f"  {label} {ns or 'one eye'}: {f['steps']} states over {f['simulated_s']:.2f} s simulated, "
              f"{f['gaps']} missed; RTF per 100 ms: median {f['rtf_median']:.3g}, worst {f['rtf_worst']:.3g} "
              f"(overall {f['overall_rtf']:.3g}); step-start spread p99 {ms(f['spread_p99'])}")
    lat = list(latencies)
    if lat:
        print(f"  {label}: target -> first activation of its plan (the generator's log): median "
              f"{statistics.median(lat):.2f} s, max {max(lat):.2f} s ({len(lat)} targets planned)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="coarse")
    ap.add_argument("--rom", default=None, help="reduced-model file (default: the shipped one)")
    ap.add_argument("--interval", type=float, default=0.4, help="s of simulated time per target")
    ap.add_argument("--max-wall", type=float, default=300.0, help="wall s per live run at most")
    ap.add_argument("--skip-fe-planning", action="store_true", help="the FE plan takes minutes")
    args = ap.parse_args()
    print("machine:")
    for line in machine():
        print("  " + line)
    print(f"  load average at start: {os.getloadavg()}")
    planning(args.model, args.rom, not args.skip_fe_planning)
    if not (LIB / "eye_dynamics").exists():
        print(f"\n(skipping the live runs: {LIB} missing; run scripts/setup.sh)")
        return
    tmp = Path(tempfile.mkdtemp(prefix="bench_rom_"))
    print(f"\n2. live, one eye, real_time_factor 1, outputs at 1 kHz, recording (logs and bags in {tmp})")
    figs, lat = live(args.model, args.rom, "rom", [""], SEQUENCE, args.interval, args.max_wall, tmp)
    report("rom", figs, lat)
    figs, lat = live(args.model, args.rom, "fe", [""], SEQUENCE[:1], args.interval, args.max_wall, tmp / "fe")
    report("fe", figs, lat)
    print("\n3. two eyes (one generator, conjugate targets), reduced model")
    figs, lat = live(args.model, args.rom, "rom", ["/left_eye", "/right_eye"], SEQUENCE, args.interval,
                     args.max_wall, tmp / "two")
    report("rom", figs, lat)


if __name__ == "__main__":
    main()
