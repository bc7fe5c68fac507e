"""Leaving rclpy at a node's exit, where a signal may be shutting it down at the same time.

rclpy's signal handler (installed by rclpy.init on the default context) shuts the context down
from its own thread on SIGINT / SIGTERM. A node's `finally` that checks rclpy.ok() and then calls
rclpy.shutdown() can lose that race: the context goes down between the check and the call, and
rcl raises "rcl_shutdown already called" (seen once in a CI run, at exit 1 after a clean stop).
"""
import rclpy
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.signals import uninstall_signal_handlers


def shutdown_rclpy(context=None):
    """Shut the context (None: the default one) down unless it is, or is being, shut down
    already; an error of rcl's shutdown is raised only where the context is still up after it.
    As rclpy.shutdown() does, the default context's signal handlers are uninstalled."""
    try:
        rclpy.try_shutdown(context=context)
    except _rclpy.RCLError:
        if rclpy.ok(context=context):
            raise
    finally:
        if context is None:
            uninstall_signal_handlers()
