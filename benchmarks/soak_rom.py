"""Soak: the node on the reduced model for a long run at real_time_factor 1, with random
activations at 1 kHz.

eye_dynamics (backend rom, outputs every step, recording) runs as a process; this script publishes
a new activation vector on ~/activations every millisecond of wall time (band-limited random: each
muscle a low-passed random walk, 20 ms time constant, kept in [0, max_activation]) and counts
every ~/joint_states on arrival. It reports the node's resident memory (VmRSS, every 10 s) and its
growth after the first minute, non-finite published values, missed steps (gaps in the stamps), and
at the end whether the bag reads back complete and replays (`--replay`; a replay costs as long as
the run).

Run: .venv/bin/python benchmarks/soak_rom.py [--minutes 10] [--rom FILE] [--replay]
"""
import argparse
import math
import os
import signal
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
EXE = ROOT / "install" / "eye_orbit_ros" / "lib" / "eye_orbit_ros" / "eye_dynamics"
DOMAIN = 1 + os.getpid() % 19  # Fast DDS takes domain ids up to 232; 1-19 is clear of the tests
NS = "/eye_dynamics"


def rss_mb(pid):
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--model", default="coarse")
    ap.add_argument("--rom", default=None, help="reduced-model file (default: the shipped one)")
    ap.add_argument("--max-activation", type=float, default=0.6)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--replay", action="store_true", help="replay the bag afterwards and compare its gaze")
    args = ap.parse_args()
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    print("machine:")
    for line in machine():
        print("  " + line)
    print(f"  load average at start: {os.getloadavg()}")
    tmp = Path(tempfile.mkdtemp(prefix="soak_rom_"))
    params = [f"model:={args.model}", "backend:=rom", "real_time_factor:=1.0", "output_rate_hz:=1000.0",
              "log.enabled:=true", f"log.path:={tmp}/soak.mcap"] + ([f"rom:={args.rom}"] if args.rom else [])
    log = open(tmp / "node.log", "w")
    proc = subprocess.Popen([str(EXE), "--ros-args"] + [a for p in params for a in ("-p", p)],
                            env=dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN)), stdout=log, stderr=subprocess.STDOUT)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    node = rclpy.create_node("soak", context=ctx)
    lock = threading.Lock()
    got = {"n": 0, "bad": 0, "last": None, "gaps": 0}

    def on_state(m):
        s = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        with lock:
            if got["last"] is not None and s - got["last"] > 1_500_000:
                got["gaps"] += 1
            got["last"] = s
            got["n"] += 1
            if not all(math.isfinite(x) for x in (*m.position, *m.velocity, *m.effort)):
                got["bad"] += 1
    node.create_subscription(JointState, f"{NS}/joint_states", on_state, QoSProfile(depth=5000))
    pub = node.create_publisher(Float64MultiArray, f"{NS}/activations", 10)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    threading.Thread(target=ex.spin, daemon=True).start()
    t0 = time.monotonic()
    while got["n"] == 0:
        if proc.poll() is not None or time.monotonic() - t0 > 600:
            raise SystemExit(f"soak: the node did not start; see {tmp / 'node.log'}")
        time.sleep(0.2)
    print(f"node up in {time.monotonic() - t0:.1f} s; soaking {args.minutes:g} min (bag and log in {tmp})")
    rng = np.random.default_rng(args.seed)
    n_muscles = 4
    a = np.full(n_muscles, 0.1)
    drive = a.copy()
    rss, sent = [], 0
    start = t_next = time.monotonic()
    end = start + 60.0 * args.minutes
    next_report = start
    while time.monotonic() < end and proc.poll() is None:
        drive = np.clip(drive + 0.03 * rng.standard_normal(n_muscles), 0.0, args.max_activation)
        a += (drive - a) * (1e-3 / 0.020)
        pub.publish(Float64MultiArray(data=[float(x) for x in a]))
        sent += 1
        now = time.monotonic()
        if now >= next_report:
            rss.append((now - start, rss_mb(proc.pid)))
            with lock:
                print(f"  {now - start:6.0f} s: {got['n']} states, {got['gaps']} gaps, {got['bad']} non-finite, "
                      f"node RSS {rss[-1][1]:.1f} MB", flush=True)
            next_report += 10.0
        t_next += 1e-3
        d = t_next - time.monotonic()
        if d > 0:
            time.sleep(d)
    alive = proc.poll() is None
    proc.send_signal(signal.SIGINT)
    proc.wait(120)
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown(context=ctx)
    log.close()
    wall = time.monotonic() - start
    after_1min = [m for t, m in rss if t >= 60.0]
    growth = (max(after_1min) - after_1min[0]) if len(after_1min) > 1 else float("nan")
    print(f"\nsoak: {wall:.0f} s, {sent} activation messages sent ({sent / wall:.0f}/s), node "
          f"{'ran to the end' if alive else 'EXITED EARLY'} (exit code {proc.returncode})")
    print(f"  states received {got['n']} ({got['n'] / wall:.0f}/s = measured RTF {got['n'] * 1e-3 / wall:.3f}), "
          f"missed steps {got['gaps']}, non-finite outputs {got['bad']}")
    print(f"  node RSS: {rss[0][1]:.1f} MB at start, {rss[-1][1]:.1f} MB at the end; growth after the first minute "
          f"{growth:.1f} MB (limit 20 MB)")
    from eye_orbit_core.bag import open_bag
    _, bag = open_bag(tmp / "soak.mcap")
    print(f"  bag: {'TRUNCATED: ' + bag.message if bag.truncated else 'complete'}; "
          f"{sum(len(v) for v in bag.topics.values())} messages")
    if args.replay:
        from eye_orbit_core.progress import bar
        from eye_orbit_core.replay import replay
        r = replay(tmp / "soak.mcap", log=lambda s: print("  " + s), progress=bar("  replay: steps"))
        print(f"  replay: {r['steps']} steps, largest gaze difference {r['max_difference_rad']:.3e} rad "
              f"({'PASS' if r['passed'] else 'FAIL'})")


if __name__ == "__main__":
    main()
