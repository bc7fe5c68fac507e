"""shutdown_rclpy, every node's last call: it shuts down what is still up, and a context that
rclpy's signal handler shut down between the check and the call is the stop that was asked for,
not an error (a node's exit 1 after a clean SIGINT, "rcl_shutdown already called", seen in CI)."""
import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.context import Context  # noqa: E402
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy  # noqa: E402

from eye_orbit_ros.shutdown import shutdown_rclpy  # noqa: E402


@pytest.fixture
def ctx():
    c = Context()
    rclpy.init(context=c, domain_id=233)
    yield c
    c.try_shutdown()


def test_it_shuts_down_a_context_that_is_up_and_leaves_one_that_is_down(ctx):
    shutdown_rclpy(ctx)
    assert not rclpy.ok(context=ctx)
    shutdown_rclpy(ctx)  # already down: nothing to do


def test_rcl_refuses_a_second_shutdown(ctx):
    """The failure the race ends in: a context shut down twice (the second call is the node's)."""
    ctx.shutdown()
    with pytest.raises(_rclpy.RCLError, match="already called"):
        ctx.shutdown()


def test_a_context_shut_down_by_another_thread_during_the_call_is_not_an_error(ctx, monkeypatch):
    def racing_try_shutdown(context=None):
        context.shutdown()  # the signal handler's thread wins the race ...
        context.shutdown()  # ... and rcl refuses the node's own shutdown
    monkeypatch.setattr(rclpy, "try_shutdown", racing_try_shutdown)
    shutdown_rclpy(ctx)
    assert not rclpy.ok(context=ctx)


def test_an_rcl_error_that_leaves_the_context_up_is_raised(ctx, monkeypatch):
    def failing_try_shutdown(context=None):
        raise _rclpy.RCLError("failed to shutdown: injected")
    monkeypatch.setattr(rclpy, "try_shutdown", failing_try_shutdown)
    with pytest.raises(_rclpy.RCLError, match="injected"):
        shutdown_rclpy(ctx)
    assert rclpy.ok(context=ctx)
