"""eye_orbit_core.runner without ROS and without the FE model: a stand-in Simulation that
records the calls it gets, a clock the test sets, and Runner.tick() instead of the thread, so
every case is deterministic and needs no wall-clock sleeps."""
import threading
import types

import numpy as np
import pytest

from eye_orbit_core import runner as runner_mod
from eye_orbit_core.runner import IDLE, REQUEST, STEPPED, STOPPED, Runner
from eye_orbit_core.simulation import ConvergenceError, StepReport

MUSCLES = ["LR", "MR", "SR", "IR"]
REST = [0.28, 0.24, 0.26, 0.23]
DT = 1e-3


class FakeSim:
    """What Runner uses of Simulation; `calls` logs set_activations / step / reset in order."""

    def __init__(self):
        self.muscles = list(MUSCLES)
        self.rest_activations = dict(zip(MUSCLES, REST))
        self.dt = DT
        self.calls = []
        self.fail = None       # an exception the next step raises
        self.poison = False    # the next step leaves NaN in the state
        self.reset()
        self.calls.clear()

    def reset(self):
        self.calls.append(("reset",))
        self.state = types.SimpleNamespace(t=0.0, u=np.zeros(3),
                                           bodies=[types.SimpleNamespace(R=np.eye(3), c=np.zeros(3))])
        self.act = dict(self.rest_activations)

    @property
    def t(self):
        return self.state.t

    @property
    def activations(self):
        return dict(self.act)

    def set_activations(self, values):
        if not isinstance(values, dict):
            values = dict(zip(self.muscles, values))
        self.calls.append(("set", dict(values)))
        self.act.update(values)

    def step(self):
        if self.fail is not None:
            raise self.fail
        self.calls.append(("step", self.state.t))
        self.state.t = round(self.state.t + self.dt, 12)
        if self.poison:
            self.state.u[0] = np.nan
        return StepReport(iterations=3, substeps=1, residual=1e-9, wall_time=0.02)

    def outputs(self):
        yaw = self.act["LR"] - self.act["MR"]
        return {"t": self.state.t, "fick": np.array([yaw, 0.0, 0.0]), "fick_rate": np.zeros(3),
                "joint_effort": np.zeros(3), "quaternion_xyzw": np.array([0.0, 0.0, 0.0, 1.0]),
                "line_of_sight": np.array([1.0, 0.0, 0.0]), "muscle_length": dict.fromkeys(MUSCLES, 0.04),
                "muscle_length_rate": dict.fromkeys(MUSCLES, 0.0), "muscle_tension": dict.fromkeys(MUSCLES, 0.1)}


class Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


class Log:
    def __init__(self):
        self.lines = []

    def info(self, text):
        self.lines.append(("info", text))

    def warning(self, text):
        self.lines.append(("warning", text))

    def error(self, text):
        self.lines.append(("error", text))

    def text(self, level):
        return [t for lv, t in self.lines if lv == level]


@pytest.fixture
def make():
    def make(**kw):
        sim, clock, log = FakeSim(), Clock(), Log()
        got = types.SimpleNamespace(outputs=[], commands=[], sim=sim, clock=clock, log=log)
        kw.setdefault("real_time_factor", 0.0)
        kw.setdefault("output_rate_hz", 1000.0)
        r = Runner(sim, clock=clock, log=log, on_output=lambda o, t: got.outputs.append((t, o["fick"][0])),
                   on_command=lambda m, v, t: got.commands.append((m, v, t)), **kw)
        got.runner = r
        return got
    return make


def test_commands_latest_per_source_in_arrival_order(make):
    g = make()
    r, sim = g.runner, g.sim
    assert r.submit([0.1, 0.2, 0.3, 0.4]) == [0.1, 0.2, 0.3, 0.4]
    assert r.submit(0.5, muscle="MR") == 0.5
    assert r.submit([0.11, 0.21, 0.31, 0.41]) is not None  # supersedes the first array, keeps its new place
    assert r.tick() == STEPPED
    # MR came before the second array: the array's MR wins; then the step
    assert sim.calls == [("set", {"MR": 0.5}), ("set", dict(zip(MUSCLES, [0.11, 0.21, 0.31, 0.41]))), ("step", 0.0)]
    assert g.commands == [("MR", 0.5, 0), (None, [0.11, 0.21, 0.31, 0.41], 0)]
    c = r.counters
    assert (c["received"], c["superseded"], c["applied"], c["steps"]) == (3, 1, 2, 1)
    # zero-order hold: the next steps apply nothing new
    r.tick()
    r.tick()
    assert sim.calls[3:] == [("step", 0.001), ("step", 0.002)]
    assert sim.activations["MR"] == 0.21


def test_bad_input_rejected_clipped_counted_and_throttled(make):
    g = make()
    r, log = g.runner, g.log
    assert r.submit([0.1, np.nan, 0.1, 0.1], source="/x/activations") is None
    assert r.submit([0.1, 0.2], source="/x/activations") is None
    assert r.submit([]) is None
    assert r.submit(float("inf"), muscle="SR", source="/x/activation/SR") is None
    assert r.submit(1.7, muscle="MR") == 1.0
    assert r.submit([-0.5, 0.2, 0.2, 0.2]) == [0.0, 0.2, 0.2, 0.2]
    c = r.counters
    assert (c["rejected_nonfinite"], c["rejected_length"], c["clipped"], c["received"]) == (2, 2, 2, 6)
    warnings = log.text("warning")
    # one warning per problem in 2 s: nonfinite, wrong length, clipped
    assert len(warnings) == 3, warnings
    assert "/x/activations: non-finite activation" in warnings[0]
    assert "2 values for 4 muscles" in warnings[1] and "rejected_length: 1 so far" in warnings[1]
    assert "clipped to 1.0" in warnings[2]
    g.clock.now += runner_mod.WARN_THROTTLE_S
    r.submit(3.0, muscle="LR")
    assert "clipped: 3 so far" in log.text("warning")[-1]
    r.tick()
    assert g.sim.calls[:2] == [("set", {"MR": 1.0}), ("set", dict(zip(MUSCLES, [0.0, 0.2, 0.2, 0.2])))]
    with pytest.raises(KeyError, match="unknown muscle 'XX'"):
        r.submit(0.1, muscle="XX")


def test_output_decimation_and_manual_steps(make):
    g = make(output_rate_hz=200.0)  # every 5th step at dt = 1 ms
    r = g.runner
    assert r.output_every == 5
    for _ in range(10):
        r.tick()
    assert [t for t, _ in g.outputs] == [5_000_000, 10_000_000]
    r.pause(True)
    assert r.tick() == IDLE
    results = []
    r.request("step", results.append)
    assert r.tick() == REQUEST and results[0][0] and "stepped to t = 0.011000 s" in results[0][1]
    assert g.outputs[-1][0] == 11_000_000  # a manual step is always published
    r.configure(output_rate_hz=1000.0)
    assert r.output_every == 1


def test_pacing_on_the_injected_clock(make):
    g = make(real_time_factor=0.5)
    r, clock = g.runner, g.clock
    assert r.tick() == STEPPED          # anchored now: the step from t = 0 is due at once
    kind, wait = r.tick()               # the step from 1 ms is due 2 ms (wall) after the anchor
    assert kind == "wait" and wait == pytest.approx(0.002)
    clock.now += 0.002
    assert r.tick() == STEPPED
    # far behind (a slow Newton step): no burst, the schedule re-anchors at now
    clock.now += 3.0
    assert r.tick() == STEPPED
    kind, wait = r.tick()
    assert kind == "wait" and wait == pytest.approx(0.002)
    # a new factor re-anchors too
    r.configure(real_time_factor=0.1)
    assert r.tick() == STEPPED
    assert r.tick()[1] == pytest.approx(0.01)


def test_measured_rtf_and_warn_status(make):
    g = make(real_time_factor=1.0)
    r, clock = g.runner, g.clock
    for _ in range(20):
        assert r.tick() == STEPPED
        clock.now += 0.004  # each step takes 4 ms of wall time: factor 0.25
    st = r.status()
    assert st.measured_rtf == pytest.approx(0.25)
    assert st.level == "warn" and "below target 1" in st.message
    assert st.steps_in_window == 20 and st.step_wall_mean == pytest.approx(0.02) and st.iterations_last == 3
    assert r.status().steps_in_window == 0  # the window restarts with every read
    r.configure(real_time_factor=0.25)
    for _ in range(20):
        while r.tick() != STEPPED:
            clock.now += 0.0005
        clock.now += 0.001
    st = r.status()
    assert st.level == "ok" and st.message == "running"
    assert st.measured_rtf == pytest.approx(0.25, rel=0.1)


def test_timeout_rest_and_hold(make):
    g = make(command_timeout=0.002, timeout_behavior="rest")
    r, sim = g.runner, g.sim
    cmd = [REST[0], REST[1] + 0.01, REST[2], REST[3]]
    r.submit(cmd)
    r.tick()                     # applies cmd at t = 0
    r.tick()                     # t = 1 ms: no timeout yet
    assert r.counters["timeouts"] == 0
    r.tick()                     # t = 2 ms: 2 ms without a command -> rest, recorded as an array command
    assert r.counters["timeouts"] == 1
    assert [sim.activations[m] for m in MUSCLES] == REST
    assert g.commands == [(None, cmd, 0), (None, REST, 2_000_000)]
    assert "returning to the resting activations" in g.log.text("warning")[-1]
    for _ in range(5):
        r.tick()
    assert r.counters["timeouts"] == 1  # once per silence
    g2 = make(command_timeout=0.001, timeout_behavior="hold")
    g2.runner.submit(cmd)
    g2.runner.tick()
    g2.runner.tick()
    assert g2.runner.counters["timeouts"] == 1 and g2.sim.activations["MR"] == cmd[1]
    assert "holding the last command" in g2.log.text("warning")[-1]


def test_solver_failure_pauses_at_last_good_state_until_reset(make):
    g = make()
    r, sim = g.runner, g.sim
    r.tick()
    t = sim.t
    sim.fail = ConvergenceError("Newton did not converge in 25 iterations (residual 3.1e+02)")
    assert r.tick() == STEPPED  # the loop tried: the step failed
    assert sim.t == t and r.paused and "Newton failed" in r.error and "residual 3.1e+02" in r.error
    assert "call ~/reset" in g.log.text("error")[-1]
    st = r.status()
    assert st.level == "error" and st.state == "error" and st.counters["solver_failures"] == 1
    ok, msg = r.pause(False)
    assert not ok and "reset" in msg
    done = []
    r.request("step", done.append)
    assert done == [(False, done[0][1])] and "solver failed" in done[0][1]
    assert r.tick() == IDLE
    sim.fail = None
    r.request("reset", done.append)
    assert r.tick() == REQUEST and done[-1][0] and "reset to the resting equilibrium" in done[-1][1]
    assert sim.t == 0.0 and r.error == "" and r.paused  # the pause state is kept
    assert g.outputs[-1][0] == 0 and r.status().last_output_ns == 0  # diagnostics stamped in the new run
    assert r.pause(False)[0] and r.status().level == "ok"


def test_other_exception_and_non_finite_state(make):
    g = make()
    r, sim = g.runner, g.sim
    sim.fail = RuntimeError("factorization blew up")
    ok, msg = r.step()
    assert not ok and "the solver raised RuntimeError" in msg
    g2 = make()
    g2.sim.poison = True
    ok, msg = g2.runner.step(manual=True)
    assert not ok and "non-finite state" in msg and g2.runner.paused and g2.runner.status().level == "error"
    assert g2.outputs == []  # nothing non-finite goes out


def test_non_finite_outputs_are_dropped(make):
    g = make()
    real = g.sim.outputs
    g.sim.outputs = lambda: dict(real(), fick=np.array([np.nan, 0.0, 0.0]))
    g.runner.tick()
    assert g.outputs == [] and g.runner.counters["nonfinite_outputs"] == 1
    assert "non-finite output" in g.log.text("warning")[-1]


def test_step_request_refused_while_running(make):
    g = make()
    done = []
    g.runner.request("step", done.append)
    assert done and not done[0][0] and "needs the node paused" in done[0][1]
    with pytest.raises(ValueError, match="unknown request"):
        g.runner.request("jump", done.append)


def test_reset_drops_pending_and_calls_the_hook(make):
    g = make()
    hooks = []
    g.runner.on_reset = lambda: hooks.append("rotated") or "recording continues in b_1.mcap"
    g.runner.submit([0.5, 0.5, 0.5, 0.5])
    msg = g.runner.reset()
    assert hooks == ["rotated"] and msg.endswith("; recording continues in b_1.mcap")
    g.runner.tick()
    assert g.sim.calls == [("reset",), ("step", 0.0)]


def test_progress_log_every_period(make):
    g = make(progress_period=3.0)
    r, clock = g.runner, g.clock
    for _ in range(10):
        r.tick()
        clock.now += 1.0
    lines = [t for t in g.log.text("info") if t.startswith("running:")]
    assert len(lines) == 3, lines  # after 3, 6 and 9 s
    assert "sim t = 0.0" in lines[0] and "steps" in lines[0] and "real-time factor" in lines[0]
    g2 = make(progress_period=0.0)
    for _ in range(10):
        g2.runner.tick()
        g2.clock.now += 1.0
    assert not [t for t in g2.log.text("info") if t.startswith("running:")]


def test_settings_are_checked(make):
    g = make()
    with pytest.raises(ValueError, match="output_rate_hz"):
        g.runner.configure(output_rate_hz=0.0)
    with pytest.raises(ValueError, match="timeout_behavior"):
        g.runner.configure(timeout_behavior="later")


def test_thread_pauses_steps_and_stops(make):
    """The real loop in its thread (real clock, as fast as possible): pause wakes it, a step
    request is served while paused, stop ends it."""
    g = make()
    r = g.runner
    r.clock = runner_mod.time.monotonic
    idle = threading.Event()
    r.on_idle = idle.set
    r.pause(True)
    r.start()
    assert idle.wait(5)
    done = threading.Event()
    result = []
    r.request("step", lambda res: (result.append(res), done.set()))
    assert done.wait(5) and result[0][0]
    assert r.counters["steps"] == 1
    r.pause(False)
    deadline = runner_mod.time.monotonic() + 5
    while r.counters["steps"] < 50 and runner_mod.time.monotonic() < deadline:
        runner_mod.time.sleep(0.01)
    assert r.counters["steps"] >= 50
    r.stop(5)
    assert not r._thread.is_alive() and r.tick() == STOPPED


def test_runner_and_parameter_table_import_no_ros():
    """The runner is ROS-free; the parameter table is what launch files import (nothing heavy)."""
    import subprocess
    import sys
    code = ("import sys, eye_orbit_core.runner, eye_orbit_ros.parameters; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rcl_interfaces', 'std_msgs')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", out
    code = "import sys, eye_orbit_ros.parameters; print(sorted(m for m in sys.modules if m.startswith(('numpy', 'eye_orbit_core'))))"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip() == "[]"
