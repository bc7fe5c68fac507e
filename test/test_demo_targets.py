"""The demo's vision-system stand-in (demo.TargetPlayer) publishes a gaze target only once the
generator's subscription is matched: its publisher is volatile, so a target sent before discovery
is lost, and the demo would wait for that target's plan forever."""
import os
import threading
import time

import pytest

pytestmark = pytest.mark.ros

DOMAIN = 180 + os.getpid() % 15  # a range no other test uses: no cross-talk


def _wait(cond, timeout=20.0):
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout:
            return False
        time.sleep(0.05)
    return True


def test_targets_wait_for_the_generators_subscription():
    rclpy = pytest.importorskip("rclpy")
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from geometry_msgs.msg import Vector3Stamped
    from sensor_msgs.msg import JointState
    from eye_orbit_ros.demo import TargetPlayer

    outcomes = [0]
    player = TargetPlayer([(-10.0, 0.0), (0.0, 0.0)], 0.01, DOMAIN, lambda: outcomes[0])
    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    node = rclpy.create_node("stand_in_eye", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    threading.Thread(target=ex.spin, daemon=True).start()
    pub = node.create_publisher(JointState, "/eye_dynamics/joint_states", 50)
    received = []
    stop = threading.Event()

    def eye():  # the node's states, 1 ms of simulated time each
        k = 0
        while not stop.is_set():
            m = JointState()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * 1_000_000, 1_000_000_000)
            m.position = [0.0, 0.0, 0.0]
            pub.publish(m)
            k += 1
            time.sleep(0.002)
    threading.Thread(target=eye, daemon=True).start()
    try:
        assert _wait(lambda: player.t_sim is not None and player.t_sim > 0.2), "the player sees no states"
        assert player.k == 0, "a target went out with nobody subscribed"
        node.create_subscription(Vector3Stamped, "/saccade_generator/gaze_target", received.append, 10)
        assert _wait(lambda: len(received) == 1), "the first target never arrived"
        assert received[0].vector.y < 0  # 10 deg to the right: +y is left
        assert player.k == 1 and player.waiting
        time.sleep(0.3)
        assert len(received) == 1  # the next waits for the first one's plan
        outcomes[0] = 1
        assert _wait(lambda: len(received) == 2)
    finally:
        stop.set()
        player.close()
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
