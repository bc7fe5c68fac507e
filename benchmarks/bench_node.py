"""What the ROS layer costs on top of the physics, and how fast it answers.

1. Overhead per step: a bare Simulation.step (coarse model, holding the resting activations, the
   cheapest step there is) against the node's step (Runner.step with the node's callbacks: commands,
   stepping, outputs, publishing, recording), interleaved so that machine load hits both alike; and the cost of one output set
   (Simulation.outputs + 5-7 messages + /clock) with and without the recorder.
2. Maximum output rate without drops: the node's publishing path driven at fixed rates (no
   physics in the loop), a subscriber in another process counting what arrives; and the
   end-to-end rate of a running node publishing every step.
3. Latency: an activation message published from another process -> the first published state
   that used it (the bag tells at which step start the command was applied).
Run: .venv/bin/python benchmarks/bench_node.py
"""
import os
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

from support.machine import machine  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
EXE = ROOT / "install" / "eye_orbit_ros" / "lib" / "eye_orbit_ros" / "eye_dynamics"
DOMAIN = 150 + os.getpid() % 50
NS = "/eye_dynamics"

COUNTER = r"""
import sys, time, rclpy
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
rclpy.init()
n = rclpy.create_node('bench_counter')
got = []
n.create_subscription(JointState, '/eye_dynamics/joint_states', lambda m: got.append(m.header.stamp.nanosec), QoSProfile(depth=1000))
print('ready', flush=True)
end = time.monotonic() + float(sys.argv[1])
last = None
while time.monotonic() < end and (last is None or time.monotonic() - last < 3.0):
    k = len(got)
    rclpy.spin_once(n, timeout_sec=0.05)
    if len(got) > k:
        last = time.monotonic()
print(len(got), len(set(got)), flush=True)
"""


def ms(x):
    return f"{x * 1e3:.2f} ms"


def overhead():
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter
    from eye_orbit_ros.eye_dynamics import EyeDynamics

    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    tmp = tempfile.mkdtemp()
    print("\n1. overhead per step (coarse, holding rest; medians)")
    sets = {}
    for label, params in [("publish", {}), ("publish + record", dict(log__enabled=True)),
                          ("publish + record + markers", dict(log__enabled=True, publish_markers=True))]:
        params["log__path"] = f"{tmp}/bench.mcap"
        node = EyeDynamics(autostart=False, context=ctx,
                           parameter_overrides=[Parameter(k.replace("__", "."), value=v) for k, v in params.items()])
        sim = node.sim
        o = sim.outputs()
        times = []
        for i in range(300):
            t0 = time.perf_counter()
            node._publish_outputs(o, (i + 1) * 1_000_000)
            times.append(time.perf_counter() - t0)
        sets[label] = statistics.median(times)
        if label == "publish + record":
            outs = []
            for _ in range(40):
                t0 = time.perf_counter()
                sim.outputs()
                outs.append(time.perf_counter() - t0)
            sets["Simulation.outputs"] = statistics.median(outs)
            for _ in range(3):
                node.runner.step()
            bare, full = [], []
            for _ in range(30):  # interleaved, so that the machine's load hits both alike
                t0 = time.perf_counter()
                sim.step()
                bare.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                node.runner.step()
                full.append(time.perf_counter() - t0)
            b, f, k = statistics.median(bare), statistics.median(full), node.runner.output_every
        node.shutdown()
        node.destroy_node()
    rclpy.shutdown(context=ctx)
    print(f"  bare Simulation.step {ms(b)}; node step (recording, output every {k} steps = 200 Hz) {ms(f)}: "
          f"difference {ms(f - b)} ({100 * (f - b) / b:+.1f} %; 30 interleaved steps, noisy under load)")
    print(f"  per output set: Simulation.outputs {ms(sets['Simulation.outputs'])}; messages + publish "
          f"{ms(sets['publish'])}; + recording {ms(sets['publish + record'])}; + markers "
          f"{ms(sets['publish + record + markers'])}")
    rec = sets["publish + record"] - sets["publish"]
    node_cost = sets["Simulation.outputs"] + sets["publish + record"]
    print(f"  node cost per step from the parts: {ms(node_cost / k)} at 200 Hz ({100 * node_cost / k / b:.1f} % of the "
          f"bare step), {ms(node_cost)} when every step is published ({100 * node_cost / b:.1f} %)")
    print(f"  recording alone: {ms(rec)} per output set = {100 * rec / k / b:.2f} % of the bare step at 200 Hz, "
          f"{100 * rec / b:.2f} % when every step is published (limit 5 %)")


def publish_rate():
    """The node's publishing path at fixed rates, a subscriber process counting."""
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter
    from eye_orbit_ros.eye_dynamics import EyeDynamics

    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    node = EyeDynamics(autostart=False, context=ctx, parameter_overrides=[Parameter("output_rate_hz", value=1000.0)])
    o = node.sim.outputs()
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN))
    print("\n2. output rate without drops (publishing path only: prebuilt outputs, 5 topics + /clock per set)")
    results = []
    for rate in (200, 500, 1000, 2000):
        n = max(400, rate * 2)
        proc = subprocess.Popen([sys.executable, "-c", COUNTER, str(n / rate + 60.0)], env=env, stdout=subprocess.PIPE,
                                text=True)
        proc.stdout.readline()
        time.sleep(2.0)  # discovery
        t_next = t0 = time.perf_counter()
        for i in range(n):
            node._publish_outputs(o, (i + 1) * 1000)  # distinct stamps (ns)
            t_next += 1.0 / rate
            d = t_next - time.perf_counter()
            if d > 0:
                time.sleep(d)
        achieved = n / (time.perf_counter() - t0)
        got, distinct = (int(x) for x in proc.communicate()[0].split())
        results.append((rate, achieved, got, n))
        print(f"  target {rate} sets/s: achieved {achieved:.0f}/s, received {distinct} of {n} joint_states "
              f"({n - distinct} dropped; subscriber: Python rclpy spin_once, QoS reliable depth 1000)")
    node.destroy_node()
    rclpy.shutdown(context=ctx)
    return results


def running_node(bag_dir, *params):
    args = [str(EXE), "--ros-args"] + [a for p in params for a in ("-p", p)]
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN + 1))
    return subprocess.Popen(args, cwd=bag_dir, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)


def end_to_end_and_latency():
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64
    from rcl_interfaces.srv import GetParameters
    from eye_orbit_ros.mcap_log import read_bag

    if not EXE.exists():
        print(f"\n(skipping end-to-end: {EXE} missing; run scripts/setup.sh)")
        return
    tmp = Path(tempfile.mkdtemp())
    proc = running_node(tmp, "real_time_factor:=0.0", "output_rate_hz:=1000.0", "log.enabled:=true",
                        "log.path:=run.mcap")
    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN + 1)
    node = rclpy.create_node("bench_latency", context=ctx)
    recv = {}
    lock = threading.Lock()

    def keep(m):
        with lock:
            recv[m.header.stamp.sec * 10**9 + m.header.stamp.nanosec] = time.monotonic()
    node.create_subscription(JointState, f"{NS}/joint_states", keep, QoSProfile(depth=1000))
    pub = node.create_publisher(Float64, f"{NS}/activation/MR", 10)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    th = threading.Thread(target=ex.spin, daemon=True)
    th.start()
    cli = node.create_client(GetParameters, f"{NS}/get_parameters")
    cli.wait_for_service(timeout_sec=120)
    fut = cli.call_async(GetParameters.Request(names=["rest_activations"]))
    while not fut.done():
        time.sleep(0.05)
    rest_mr = fut.result().values[0].double_array_value[1]
    time.sleep(3.0)
    with lock:
        n0 = len(recv)
    time.sleep(8.0)
    with lock:
        hold = sorted(recv.items())[n0:]
    sent = []
    for i in range(8):
        value = rest_mr + 0.004 * (1 if i % 2 == 0 else -1) * (1 + i // 2)
        sent.append((value, time.monotonic()))
        pub.publish(Float64(data=value))
        time.sleep(2.5)
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    proc.wait(120)
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown(context=ctx)
    bag = read_bag(tmp / "run.mcap")
    stamps = [t for t, _ in hold]
    gaps = sum(1 for a, b in zip(stamps, stamps[1:]) if b - a != 1_000_000)
    span = hold[-1][1] - hold[0][1]
    print(f"\n   running node, rest holding, output every step, recording: {len(hold)} states in {span:.1f} s "
          f"= {len(hold) / span:.1f} states/s (the solver's pace), {gaps} gaps in the stamps "
          f"(of {len(bag.topics[NS + '/joint_states'])} recorded in all)")
    cmds = bag.topics[f"{NS}/activation/MR"]
    lat = []
    for (value, t_pub), (t_log, msg) in zip(sent, cmds):
        assert abs(msg.data - value) < 1e-15, (msg.data, value)
        t_first = recv.get(t_log + 1_000_000)
        if t_first is not None:
            lat.append(t_first - t_pub)
    print("\n3. latency, activation message -> first published state that used it (coarse, every step published)")
    print(f"  {len(lat)} of {len(sent)} commands matched; median {ms(statistics.median(lat))}, "
          f"min {ms(min(lat))}, max {ms(max(lat))}")
    print("  (= waiting for the step in progress + the step that applies it, a Newton solve after a change "
          "of activation, + publishing)")


def main():
    print("machine:")
    for line in machine():
        print("  " + line)
    print(f"  load average at start: {os.getloadavg()}")
    overhead()
    publish_rate()
    end_to_end_and_latency()


if __name__ == "__main__":
    main()
