"""A Simulation run live: what the eye_dynamics node does between its messages, without ROS.

The runner owns the command queue (latest value per source wins, applied in arrival order at
the next step start; zero-order hold in between), the command timeout, real-time pacing on a
steady clock at `real_time_factor`, the counters and step statistics for diagnostics, the
policy on solver failure (pause at the last good state, error until reset), and pause / step /
reset requests. Its host (the ROS node, a benchmark, a test) gives it callbacks: outputs to
publish, commands as applied (to record), a reset hook, log lines.

Threads: `start()` runs `run()` in a physics thread, the only one that touches the Simulation;
every other method may be called from any thread. `tick()` is one non-blocking decision of
that loop, so tests drive the runner deterministically with an injected clock and no sleeps.
The calls into the Simulation (set_activations in arrival order, then step) are the same as
replay makes from the recorded commands, so a recorded run replays bit for bit.
"""
import math
import threading
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from .simulation import ConvergenceError

__all__ = ["Runner", "Status", "STOPPED", "IDLE", "STEPPED", "REQUEST", "ns", "outputs_finite"]

MAX_LAG_S = 0.5          # wall seconds behind schedule after which pacing re-anchors (no long bursts)
WARN_THROTTLE_S = 2.0    # throttled warnings: at most one per problem every 2 s
WARN_RTF_FRACTION = 0.9  # status WARN below 90 % of the target real-time factor
RTF_WINDOW_S = 5.0       # measured real-time factor: over the paced step starts of the last 5 s (at least 3)
STATS_KEPT = 100000      # step statistics kept between two status reads (bounded memory)

STOPPED, IDLE, STEPPED, REQUEST = "stopped", "idle", "stepped", "request"


def ns(t):
    """Simulation time (s) -> integer ns (log times, stamps)."""
    return int(round(t * 1e9))


def outputs_finite(o):
    """True when every published value of Simulation.outputs() is finite."""
    values = [o["fick"], o["fick_rate"], o["joint_effort"], o["quaternion_xyzw"], o["line_of_sight"],
              list(o["muscle_length"].values()), list(o["muscle_length_rate"].values()),
              list(o["muscle_tension"].values())]
    return all(np.all(np.isfinite(v)) for v in values)


class _Quiet:
    def info(self, text):
        pass

    warning = error = info


@dataclass
class Status:
    """What diagnostics report: a level ('ok', 'warn', 'error') with its message, and the numbers."""
    level: str
    message: str
    state: str                   # running, paused or error
    sim_time: float
    target_rtf: float
    measured_rtf: float          # None until enough paced steps
    counters: dict
    steps_in_window: int         # steps since the previous status read
    step_wall_mean: float        # s, None without steps in the window
    step_wall_max: float
    iterations_mean: float
    iterations_last: int         # None before the first step
    residual_last: float
    substeps_max: int
    last_output_ns: int          # sim time of the last output handed to on_output
    envelope_warnings: tuple = ()  # the reduced backend's state outside its trained envelope (after the last step)


class Runner:
    """Commands, pacing and requests around one Simulation (see the module docstring).

    Callbacks (all called from the physics thread, or from the caller of step()/reset()):
      on_output(outputs, t_ns)        Simulation.outputs() to publish (finite values only)
      on_command(muscle, value, t_ns) a command as applied: muscle None = all muscles (a list)
      on_reset()                      after the Simulation is back at rest, before its outputs;
                                      may return text appended to the reset message
      on_idle()                       each time the loop goes idle (paused, nothing requested)
    """

    COUNTERS = ("received", "rejected_nonfinite", "rejected_length", "clipped", "superseded", "applied",
                "timeouts", "solver_failures", "nonfinite_outputs", "steps")

    def __init__(self, sim, *, real_time_factor=1.0, output_rate_hz=200.0, command_timeout=0.0,
                 timeout_behavior="hold", paused=False, progress_period=3.0, on_output=None, on_command=None,
                 on_reset=None, on_idle=None, log=None, clock=time.monotonic, alive=lambda: True):
        self.sim = sim
        self.muscles = list(sim.muscles)
        self.rest = [float(sim.rest_activations[m]) for m in self.muscles]
        self.on_output = on_output or (lambda o, t_ns: None)
        self.on_command = on_command or (lambda muscle, value, t_ns: None)
        self.on_reset = on_reset or (lambda: None)
        self.on_idle = on_idle or (lambda: None)
        self.log = log or _Quiet()
        self.clock = clock
        self.alive = alive
        self._cond = threading.Condition()
        self._changes = 0          # bumped on every change the loop must see (never a lost wake-up)
        self._rtf = self._decim = self._timeout = self._timeout_behavior = self._progress_period = None
        self.configure(real_time_factor=real_time_factor, output_rate_hz=output_rate_hz,
                       command_timeout=command_timeout, timeout_behavior=timeout_behavior,
                       progress_period=progress_period)
        self._pending = {}         # muscle or None -> (arrival number, values {muscle: a}, value as received)
        self._arrivals = 0
        self._paused = bool(paused)
        self._error = ""           # solver failure message; non-empty = paused until reset
        self._requests = deque()   # (kind, done)
        self._stop = False
        self._reanchor = True
        self._anchor = (0.0, 0.0)  # (wall, sim time) the pacing counts from
        self._last_cmd_t = 0.0
        self._timed_out = False
        self._t = sim.t            # sim time, readable from any thread
        self.counters = dict.fromkeys(self.COUNTERS, 0)
        self._stats = deque(maxlen=STATS_KEPT)  # (wall_time, iterations, residual, substeps) per step
        self._last = None                       # last StepReport
        self._last_output_ns = 0
        self._envelope = ()        # Simulation.envelope_warnings() after the last step
        self._tension = ()         # Simulation.tension_warnings() after the last step
        self._starts = deque()                  # (wall, sim time) at each paced step start
        self._step_index = 0
        self._warned = {}
        self._next_progress = None
        self._thread = None

    # ------------------------------------------------------------------ settings
    def configure(self, real_time_factor=None, output_rate_hz=None, command_timeout=None, timeout_behavior=None,
                  progress_period=None):
        """Change run-time settings (any thread); a new real-time factor re-anchors the pacing."""
        if output_rate_hz is not None and not output_rate_hz > 0:
            raise ValueError(f"output_rate_hz must be > 0, got {output_rate_hz}")
        if real_time_factor is not None and not real_time_factor >= 0:
            raise ValueError(f"real_time_factor must be >= 0, got {real_time_factor}")
        if timeout_behavior is not None and timeout_behavior not in ("hold", "rest"):
            raise ValueError(f"timeout_behavior must be 'hold' or 'rest', got {timeout_behavior!r}")
        with self._cond:
            if real_time_factor is not None:
                self._rtf, self._reanchor = float(real_time_factor), True
            if output_rate_hz is not None:
                self._decim = max(1, int(round(1.0 / (self.sim.dt * output_rate_hz))))
            if command_timeout is not None:
                self._timeout = float(command_timeout)
            if timeout_behavior is not None:
                self._timeout_behavior = timeout_behavior
            if progress_period is not None:
                self._progress_period = float(progress_period)
            self._changed()

    @property
    def output_every(self):
        """Outputs every this many steps (from output_rate_hz)."""
        return self._decim

    @property
    def paused(self):
        with self._cond:
            return self._paused

    @property
    def error(self):
        with self._cond:
            return self._error

    @property
    def t(self):
        with self._cond:
            return self._t

    def _changed(self):
        self._changes += 1
        self._cond.notify_all()

    # ------------------------------------------------------------------ commands
    def submit(self, data, muscle=None, source="activations"):
        """Queue a command: `data` = one activation per muscle (muscle None) or one value for
        `muscle`. Non-finite or wrong-length input is rejected, values outside [0, 1] are clipped,
        each with a throttled warning naming `source`. Returns the accepted values (a list, or a
        float for one muscle), or None when rejected."""
        if muscle is None:
            a = np.asarray(data, dtype=float).ravel()
            if a.size != len(self.muscles):
                return self._reject("rejected_length", f"{source}: {a.size} values for {len(self.muscles)} muscles "
                                    f"{self.muscles}; message rejected")
            if not np.all(np.isfinite(a)):
                return self._reject("rejected_nonfinite", f"{source}: non-finite activation {a.tolist()}; "
                                    "message rejected")
            c = np.clip(a, 0.0, 1.0)
            if np.any(c != a):
                self._clipped(f"{source}: activations {a.tolist()} outside [0, 1], clipped to {c.tolist()}")
            value = c.tolist()
            values = dict(zip(self.muscles, value))
        else:
            if muscle not in self.muscles:
                raise KeyError(f"unknown muscle {muscle!r}; muscles are {self.muscles}")
            a = float(data)
            if not math.isfinite(a):
                return self._reject("rejected_nonfinite", f"{source}: non-finite activation {a}; message rejected")
            value = min(max(a, 0.0), 1.0)
            if value != a:
                self._clipped(f"{source}: activation {a} outside [0, 1], clipped to {value}")
            values = {muscle: value}
        with self._cond:
            self.counters["received"] += 1
            if muscle in self._pending:
                self.counters["superseded"] += 1
            self._arrivals += 1
            self._pending[muscle] = (self._arrivals, values, value)
            self._last_cmd_t = self._t
            self._timed_out = False
        return value

    def _reject(self, counter, text):
        with self._cond:
            self.counters["received"] += 1
            self.counters[counter] += 1
            n = self.counters[counter]
        self._warn(counter, f"{text} ({counter}: {n} so far)")
        return None

    def _clipped(self, text):
        with self._cond:
            self.counters["clipped"] += 1
            n = self.counters["clipped"]
        self._warn("clipped", f"{text} (clipped: {n} so far)")

    def _warn(self, problem, text):
        """At most one warning per problem every WARN_THROTTLE_S (one problem never hides another)."""
        now = self.clock()
        with self._cond:
            if now - self._warned.get(problem, -math.inf) < WARN_THROTTLE_S:
                return
            self._warned[problem] = now
        self.log.warning(text)

    def _take_commands(self, t_ns):
        """Apply the commands that arrived since the last step (arrival order, latest per source)
        and the timeout fallback; hand each to on_command at the step start time."""
        with self._cond:
            pending = sorted(self._pending.items(), key=lambda kv: kv[1][0])
            self._pending.clear()
            timeout = (self._timeout > 0 and not self._timed_out
                       and self.sim.t - self._last_cmd_t >= self._timeout)
            if timeout:
                self._timed_out = True
                self.counters["timeouts"] += 1
            behavior, limit = self._timeout_behavior, self._timeout
        for muscle, (_, values, value) in pending:
            self.sim.set_activations(values)
            self.on_command(muscle, value, t_ns)
        if pending:
            with self._cond:
                self.counters["applied"] += len(pending)
        if timeout:
            self.log.warning(f"no activation command for {limit:g} s (simulated): "
                             + ("returning to the resting activations" if behavior == "rest"
                                else "holding the last command"))
            if behavior == "rest":
                self.sim.set_activations(list(self.rest))
                self.on_command(None, list(self.rest), t_ns)

    # ------------------------------------------------------------------ requests
    def pause(self, paused):
        """True pauses (the step in progress completes), False resumes (refused after a solver
        failure until reset). Returns (success, message)."""
        with self._cond:
            if paused:
                self._paused = True
                ok, msg = True, f"paused at t = {self._t:.6f} s"
            elif self._error:
                ok, msg = False, f"cannot resume: the solver failed ({self._error}); call ~/reset first"
            else:
                if self._paused:
                    self._paused, self._reanchor = False, True
                ok, msg = True, f"running from t = {self._t:.6f} s"
            self._changed()
        return ok, msg

    def request(self, kind, done):
        """Ask the physics thread for one 'step' (only while paused) or a 'reset'; done((success,
        message)) is called when it is done (at once, from this thread, when refused)."""
        if kind not in ("step", "reset"):
            raise ValueError(f"unknown request {kind!r}; 'step' or 'reset'")
        with self._cond:
            refusal = None
            if self._thread is not None and not self._thread.is_alive():
                refusal = f"the physics thread is not running ({self._error or 'stopped'})"
            elif kind == "step" and self._error:
                refusal = f"the solver failed ({self._error}); call ~/reset first"
            elif kind == "step" and not self._paused:
                refusal = "~/step needs the node paused (call ~/pause true first)"
            if refusal is None:
                self._requests.append((kind, done))
                self._changed()
        if refusal is not None:
            done((False, refusal))

    # ------------------------------------------------------------------ stepping
    def publish_current(self):
        """Hand the current state to on_output (at start, before the loop runs)."""
        self._emit(self.sim.outputs(), ns(self.sim.t))

    def _emit(self, o, t_ns):
        if not outputs_finite(o):
            with self._cond:
                self.counters["nonfinite_outputs"] += 1
            self._warn("nonfinite_output", f"non-finite output at t = {t_ns * 1e-9:.6f} s not published")
            return
        self.on_output(o, t_ns)
        with self._cond:
            self._last_output_ns = max(self._last_output_ns, t_ns)

    def _fail(self, msg, logged):
        self.log.error(logged)
        with self._cond:
            self.counters["solver_failures"] += 1
            self._error, self._paused = msg, True
            self._changed()
        return False, msg

    def step(self, manual=False):
        """Apply pending commands and make one dt step (physics thread only). Outputs go out every
        output_every steps, and after every manual step. A solver failure pauses with an error
        at the last good state. Returns (success, message)."""
        sim = self.sim
        t_ns = ns(sim.t)
        self._take_commands(t_ns)
        try:
            rep = sim.step()
        except Exception as e:  # noqa: BLE001 - Simulation.step keeps the last good state on any failure
            what = (f"Newton failed at t = {sim.t:.6f} s after step halving" if isinstance(e, ConvergenceError)
                    else f"the solver raised {type(e).__name__} at t = {sim.t:.6f} s")
            msg = f"{what} ({e}); paused at the last good state"
            return self._fail(msg, msg + "; call ~/reset to continue")
        body = sim.state.bodies[0]
        # the stepped coordinates (Simulation.coordinates; the tests' stand-ins have only state.u)
        coords = sim.coordinates if hasattr(sim, "coordinates") else sim.state.u
        if not (np.all(np.isfinite(coords)) and np.all(np.isfinite(body.R)) and np.all(np.isfinite(body.c))):
            msg = f"the step to t = {sim.t:.6f} s left a non-finite state; paused (call ~/reset)"
            return self._fail(msg, msg)
        self._step_index += 1
        with self._cond:
            self._t = sim.t
            self.counters["steps"] += 1
            self._stats.append((rep.wall_time, rep.iterations, rep.residual, rep.substeps))
            self._last = rep
            decim = self._decim
        if manual or self._step_index % decim == 0:
            self._emit(sim.outputs(), ns(sim.t))
        # a reduced backend says when its state leaves the envelope it was trained on, and when a
        # tension just published is none the FE gives; each its own warning, so that one does not
        # throttle the other (the FE backend says neither; the tests' stand-in simulations do not
        # have the methods)
        check, tension_check = getattr(sim, "envelope_warnings", None), getattr(sim, "tension_warnings", None)
        envelope = tuple(check()) if check is not None else ()
        tensions = tuple(tension_check()) if tension_check is not None else ()
        if envelope:
            self._warn("envelope", f"t = {sim.t:.6f} s: outside the reduced model's training envelope: "
                       + "; ".join(envelope))
        if tensions:
            self._warn("tension", f"t = {sim.t:.6f} s: a published tension no FE gives: " + "; ".join(tensions))
        with self._cond:
            self._envelope, self._tension = envelope, tensions
        return True, (f"stepped to t = {sim.t:.6f} s ({rep.iterations} Newton iterations, "
                      f"{rep.wall_time * 1e3:.1f} ms)")

    def reset(self):
        """Back to the resting equilibrium at t = 0 (physics thread only): pending commands
        dropped, error and timeout cleared, the pause state kept. Returns the message."""
        self.sim.reset()
        with self._cond:
            self._pending.clear()
            self._error = ""
            self._last_cmd_t = 0.0
            self._timed_out = False
            self._reanchor = True
            self._t = self.sim.t
            self._envelope = self._tension = ()
            self._last_output_ns = 0  # diagnostics are stamped in the new run's time
            self._changed()
        self._step_index = 0
        extra = self.on_reset()
        self._emit(self.sim.outputs(), 0)
        msg = "reset to the resting equilibrium at t = 0" + (f"; {extra}" if extra else "")
        self.log.info(msg)
        return msg

    # ------------------------------------------------------------------ the loop
    def tick(self):
        """One decision of the physics loop, never blocking. Returns STOPPED, IDLE (paused,
        nothing requested), ('wait', s) when the next paced step is due in s wall seconds, or
        what it did: REQUEST (a step or reset request served) or STEPPED."""
        with self._cond:
            if self._stop:
                return STOPPED
            if self._requests:
                kind, done = self._requests.popleft()
            elif self._paused:
                return IDLE
            else:
                kind = None
                now = self.clock()
                if self._reanchor:
                    self._anchor, self._reanchor = (now, self.sim.t), False
                    self._starts.clear()
                if self._rtf > 0.0:
                    due = self._anchor[0] + (self.sim.t - self._anchor[1]) / self._rtf
                    if due > now:
                        return ("wait", due - now)
                    if now - due > MAX_LAG_S:
                        self._anchor = (now, self.sim.t)
                self._starts.append((now, self.sim.t))
        if kind is None:
            self.step(manual=False)
            self._log_progress()
            return STEPPED
        result = (False, f"{kind} failed")
        try:
            result = (True, self.reset()) if kind == "reset" else self.step(manual=True)
        finally:
            done(result)
        return REQUEST

    def _log_progress(self):
        """Every progress_period wall seconds while running: sim time, steps, measured factor."""
        now = self.clock()
        with self._cond:
            period = self._progress_period
        if not period > 0:
            return
        if self._next_progress is None:
            self._next_progress = now + period
        if now < self._next_progress:
            return
        self._next_progress = now + period
        rtf = self.measured_rtf()
        with self._cond:
            steps, target = self.counters["steps"], self._rtf
            recent = list(self._stats)[-50:]
        mean = f", step {1e3 * sum(s[0] for s in recent) / len(recent):.0f} ms mean" if recent else ""
        self.log.info(f"running: sim t = {self.sim.t:.3f} s, {steps} steps, real-time factor "
                      f"{'n/a' if rtf is None else format(rtf, '.3g')} (target {target:g}){mean}")

    def run(self):
        """The physics loop: tick, and wait on the condition when idle or early (woken by pause,
        settings, requests and stop). An unexpected error pauses with an error and ends the loop."""
        try:
            while True:
                with self._cond:
                    seen = self._changes
                r = self.tick()
                if r == STOPPED:
                    return
                if r == IDLE:
                    self.on_idle()
                    with self._cond:
                        self._cond.wait_for(lambda: self._changes != seen)
                elif isinstance(r, tuple):
                    with self._cond:
                        self._cond.wait_for(lambda: self._changes != seen, timeout=r[1])
        except Exception as e:  # noqa: BLE001 - report; the host stays up for services and shutdown
            with self._cond:
                stopping = self._stop
            if stopping or not self.alive():
                return
            self.log.error(f"physics thread stopped: {type(e).__name__}: {e}")
            with self._cond:
                self._error = f"internal error: {type(e).__name__}: {e}"
                self._paused = True
            raise

    def start(self, name="physics"):
        """Publish the current state and run the loop in its own thread."""
        self.publish_current()
        self._thread = threading.Thread(target=self.run, name=name, daemon=True)
        self._thread.start()

    def stop(self, timeout=60.0):
        """End the loop after the step in progress."""
        with self._cond:
            self._stop = True
            self._changed()
        if self._thread is not None and self._thread.is_alive():
            self._thread.join(timeout)

    # ------------------------------------------------------------------ status
    def measured_rtf(self):
        """Simulated over wall time across the paced step starts of the last RTF_WINDOW_S (None
        with fewer than 3 or under 50 ms)."""
        now = self.clock()
        with self._cond:
            while len(self._starts) > 3 and self._starts[0][0] < now - RTF_WINDOW_S:
                self._starts.popleft()
            starts = list(self._starts)
        if len(starts) >= 3 and starts[-1][0] - starts[0][0] > 0.05:
            return (starts[-1][1] - starts[0][1]) / (starts[-1][0] - starts[0][0])
        return None

    def status(self):
        """The Status for diagnostics; the step statistics window restarts with every call.
        WARN below 90 % of a positive target while running, when the reduced state is outside its
        trained envelope or a published tension is none the FE gives, ERROR after a solver failure."""
        measured = self.measured_rtf()
        with self._cond:
            stats = list(self._stats)
            self._stats.clear()
            paused, error, rtf, c, last = self._paused, self._error, self._rtf, dict(self.counters), self._last
            t, last_out, envelope, tension = self._t, self._last_output_ns, self._envelope, self._tension
        warnings = []
        if envelope:
            warnings.append("outside the reduced model's training envelope: " + "; ".join(envelope))
        if tension:
            warnings.append("a published tension no FE gives: " + "; ".join(tension))
        if not paused and rtf > 0 and measured is not None and measured < WARN_RTF_FRACTION * rtf:
            warnings.append(f"real-time factor {measured:.3g} below target {rtf:.3g} (the solver cannot keep up)")
        if error:
            level, message = "error", error
        elif warnings:
            level, message = "warn", "; ".join(warnings)
        elif paused:
            level, message = "ok", "paused"
        else:
            level, message = "ok", "running"
        wall = [s[0] for s in stats]
        return Status(
            level=level, message=message, state="error" if error else "paused" if paused else "running",
            sim_time=t, target_rtf=rtf, measured_rtf=measured, counters=c, steps_in_window=len(stats),
            step_wall_mean=sum(wall) / len(wall) if wall else None, step_wall_max=max(wall) if wall else None,
            iterations_mean=sum(s[1] for s in stats) / len(stats) if stats else None,
            iterations_last=last.iterations if last else None, residual_last=last.residual if last else None,
            substeps_max=max(s[3] for s in stats) if stats else None, last_output_ns=last_out,
            envelope_warnings=envelope + tension)
