"""Activation profiles that move the eye: the paper's MR ramp and a pulse-slide-step with
antagonist inhibition found by the program for a requested gaze shift.

Physiology (Robinson 1964, 1970; Sparks 2002): an agonist motoneuron burst (pulse) overcomes
the viscous orbit, a slide decays it, a tonic step holds the new position; the antagonist is
silenced during the pulse (Sherrington's reciprocal innervation). Edges are smoothed over
EDGE s (a raised cosine) because a motoneuron population does not switch in zero time, and
because a jump in activation is a shock the implicit solver has to cut into sub-steps.

Profiles are plain data (JSON-able) so a publisher, the node and replay can share them.
"""
from dataclasses import asdict, dataclass, field

import numpy as np

from .equilibrium import ramp
from .integrators import NewtonSettings
from .movements import THRESHOLD

EDGE = 2e-3  # s, rise/fall time of every activation change
# The planner's static solves: it needs their gaze to its 0.05 deg tolerance, so Newton's default
# 1e-8 is three orders tighter than it can use; at 1e-6 (increments 1e-4) the held gaze moves
# by less than 1e-5 deg and the static solves on the reduced model cost about 30 % less
# (docs/benchmarks.md, the reduced model, 2026-12-22).
STATIC_RTOL = 1e-6
STATIC_INCREMENT_TOL = 1e-4

# agonist / antagonist of each direction, in the orbit frame of the eye (REP-103: +yaw = left)
_HORIZONTAL = {"left": {"left": ("LR", "MR"), "right": ("MR", "LR")},
               "right": {"left": ("MR", "LR"), "right": ("LR", "MR")}}
_VERTICAL = {"up": ("SR", "IR"), "down": ("IR", "SR")}


def agonist_antagonist(direction, eye="left"):
    """(agonist, antagonist) rectus for a gaze shift; the recti alone (no obliques)."""
    if direction in ("left", "right"):
        return _HORIZONTAL[eye][direction]
    if direction in _VERTICAL:
        return _VERTICAL[direction]
    raise ValueError(f"direction must be left, right, up or down, got {direction!r}")


def direction_vector(direction):
    """Unit (yaw, pitch) of a direction: +yaw is left, +pitch is down (ros_interface.md)."""
    return {"left": (1.0, 0.0), "right": (-1.0, 0.0), "down": (0.0, 1.0), "up": (0.0, -1.0)}[direction]


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * x)


@dataclass
class PulseStep:
    """One muscle's activation: `base` until t0; rises over EDGE to `pulse`, held to t1; then
    slides to `step`: step + (pulse - step) exp(-(t - t1) / tau) (tau = 0: over EDGE)."""
    base: float
    t0: float = 0.0
    pulse: float = None
    t1: float = 0.0
    step: float = None
    tau: float = 0.0

    def __post_init__(self):
        self.pulse = self.base if self.pulse is None else self.pulse
        self.step = self.pulse if self.step is None else self.step

    def __call__(self, t):
        if t < self.t1:
            a = self.base + (self.pulse - self.base) * _smoothstep((t - self.t0) / EDGE)
        elif self.tau > 0:
            a = self.step + (self.pulse - self.step) * np.exp(-(t - self.t1) / self.tau)
        else:
            a = self.pulse + (self.step - self.pulse) * _smoothstep((t - self.t1) / EDGE)
        return float(min(max(a, 0.0), 1.0))

    def settled(self):
        """Time after which the activation is within 1e-4 of its step."""
        gap = abs(self.pulse - self.step)
        if self.tau > 0 and gap > 1e-4:
            return self.t1 + self.tau * np.log(gap / 1e-4)
        return self.t1 + EDGE


@dataclass
class Ramp:
    """Linear ramp from `start` to `stop` over `duration` s beginning at t0."""
    start: float
    stop: float
    t0: float
    duration: float

    def __call__(self, t):
        x = min(max((t - self.t0) / self.duration, 0.0), 1.0)
        return float(self.start + (self.stop - self.start) * x)

    def settled(self):
        return self.t0 + self.duration


_KINDS = {"pulse_step": PulseStep, "ramp": Ramp}


@dataclass
class ActivationProfile:
    """Activations of every muscle as functions of time; info says how it was made."""
    segments: dict          # muscle -> PulseStep | Ramp
    info: dict = field(default_factory=dict)

    def __call__(self, t):
        return {m: s(t) for m, s in self.segments.items()}

    @property
    def end(self):
        """When every activation has (practically) stopped changing."""
        return max(s.settled() for s in self.segments.values())

    def to_dict(self):
        out = {}
        for m, s in self.segments.items():
            kind = next(k for k, c in _KINDS.items() if isinstance(s, c))
            out[m] = {"kind": kind, **asdict(s)}
        return {"segments": out, "info": self.info}

    @classmethod
    def from_dict(cls, d):
        segs = {}
        for m, s in d["segments"].items():
            s = dict(s)
            segs[m] = _KINDS[s.pop("kind")](**s)
        return cls(segs, dict(d.get("info", {})))


def hold(activations):
    """Constant activations."""
    return ActivationProfile({m: PulseStep(float(a)) for m, a in activations.items()}, {"kind": "hold"})


def paper_ramp(rest_activations, muscle="MR", start=0.1129, end=0.5, ramp=0.020, t0=0.0):
    """The paper's saccade: one muscle's activation (w_a with the seed set) ramps linearly
    from `start` to `end` over `ramp` s at t0; the others hold their resting values."""
    segs = {m: PulseStep(float(a)) for m, a in rest_activations.items()}
    segs[muscle] = Ramp(start, end, t0, ramp)
    return ActivationProfile(segs, {"kind": "paper_ramp", "muscle": muscle, "start": start, "end": end,
                                    "ramp_s": ramp})


# ---------------------------------------------------------------------- planning
# Main sequence used by the planner's burst duration (Carpenter 1988, "Movements of the
# eyes", after Baloh et al. 1975 / Yarbus): saccade duration D = 2.2 ms/deg x A + 21 ms.
DURATION_SLOPE = 2.2e-3   # s/deg
DURATION_INTERCEPT = 21e-3  # s


def main_sequence_duration(amplitude_deg):
    return DURATION_SLOPE * amplitude_deg + DURATION_INTERCEPT


# the agonist's burst above its step activation: gain x (1 - exp(-A / scale)); the scale is of the
# order of the saturation constant of exponential main-sequence fits, Vp = Vmax (1 - exp(-A / C))
# (Baloh et al. 1975); the gain was set once, on the 14 deg saccade, so that its peak velocity is
# inside the main-sequence band (0.5 gave 379 deg/s and a 74 ms pulse; docs/validation.md)
BURST_GAIN = 0.65
BURST_SCALE_DEG = 10.0
# pulse-to-step slide: 10 ms left a 1.3 deg post-saccadic drift back after a 14 deg saccade (the
# soft tissues creep for ~0.2 s), 100 ms overshot by 2.6 deg; 40 ms: 0.8 deg (docs/validation.md)
SLIDE_TAU = 0.040

# the probe run of a pulse search holds the pulse for at most PROBE_SPAN x the rule's duration
# (pulse_fraction x the main sequence's): at 2.5 the 20 deg saccades to the right, up and down of
# the reduced coarse eye fell 0.3-1.2 deg short with the longest pulse (98 ms); at 4 they land
# within 0.13 deg with pulses of 109-132 ms, twice a human's (the plant is slow, issue 15), and
# 30 deg ones still fall 5.4-5.6 deg short (docs/validation.md)
PROBE_SPAN = 4.0
# after a pulse ending at x (signed error along the movement) with speed v, the eye lands near
# x + COAST_S v: the slide to the step and the tissues carry it on. Measured on the reduced
# coarse eye, 10 deg to the right from rest: 19-23 ms for pulses of 8-45 ms; 20 deg left 30 ms.
# It aims a search's first two trials only (the later ones are secants on the landings), so it
# only needs to be of the right order
COAST_S = 0.022
STOP_FRACTION = THRESHOLD  # the eye has stopped below this fraction of its peak speed, as movements.py measures
# a plan aimed by the probe alone (landings=0) takes the pulse end whose coasting landing is on
# the target where that pulse is at least AIM_MIN_PULSE_S long: on the reduced coarse eye, 10-20
# deg saccades from rest and back with such pulses (9-113 ms) are 0.02-0.64 deg off at 350 ms
# (the full search: 0.16-0.90, as the eye drifts after its landing; where the eye first stops
# the aimed ones are up to 0.64 deg off, the searched ones 0.25), 5 deg ones (4-5 ms) 1.6 deg
# past, the burst too strong for them; shorter pulses, and probes that never reach the target,
# are searched with LANDINGS
AIM_MIN_PULSE_S = 0.007
LANDINGS = 6  # landing trials a search may simulate (the planner's default)


class OutOfRange(ValueError):
    """The requested gaze cannot be held by the model's recti (activations would leave [0, 1]).
    reach_deg: the furthest static gaze the search found along the axis (signed, deg; None when
    unknown), horizontal: which axis, so that a caller can clip a target to the reach."""

    def __init__(self, message, reach_deg=None, horizontal=None):
        super().__init__(message)
        self.reach_deg, self.horizontal = reach_deg, horizontal


def _secant_in_bracket(trials, lo, e_lo, hi):
    """Next pulse length (steps) of the landing search: the secant through the two trials that
    landed nearest the target (the landing error is close to linear in the pulse length), kept
    inside the bracket (lo, hi); regula falsi on the bracket while there is no secant. Regula
    falsi alone keeps the assumed end e(lo) = -amplitude while every trial overshoots, and
    creeps toward the root a step or two a trial (its 6 trials left a 10 deg saccade 0.7 deg
    long on the reduced model; the secant lands it in 3)."""
    n = _secant_root(trials)
    if n is None:
        n = lo + (hi - lo) * (-e_lo) / (trials[hi] - e_lo)
    return min(max(int(round(n)), lo + 1), hi - 1)


def _coast_end(coasting, lo, hi):
    """The pulse end n in the open bracket (lo, hi) whose coasting landing (_search_pulse) is
    nearest the target."""
    n = np.arange(lo + 1, hi)
    return int(n[np.argmin(np.abs(coasting[n]))])


def _secant_value(errors, x):
    """The value at x of the secant through the two points of {x: error} whose errors are
    nearest zero, or None while there are not two."""
    near = sorted(errors, key=lambda k: abs(errors[k]))[:2]
    if len(near) < 2 or near[0] == near[1]:
        return None
    (x1, e1), (x2, e2) = ((k, errors[k]) for k in near)
    return e1 + (x - x1) * (e2 - e1) / (x2 - x1)


def _secant_root(errors):
    """Root of the secant through the two points of {x: error} whose errors are nearest zero,
    or None while there are not two distinct ones."""
    near = sorted(errors, key=lambda k: abs(errors[k]))[:2]
    if len(near) == 2 and errors[near[0]] != errors[near[1]]:
        (x1, e1), (x2, e2) = ((k, errors[k]) for k in near)
        return x1 - e1 * (x2 - x1) / (e2 - e1)
    return None


class SaccadePlanner:
    """Pulse-step (with antagonist inhibition) activations for a gaze shift, from the model.

    step: the tonic activations that hold the target in static equilibrium, with reciprocal
      innervation (agonist a_r + k, antagonist max(0, a_r - k), the others at rest), k found by a
      secant search of static FE solves (cached per target);
    pulse: the agonist bursts to burst_activation(A) = step + burst_gain (1 - exp(-A /
      burst_scale_deg)) (at most 1) and the antagonist is silent (where even the shortest
      pulse overshoots, the search lowers the burst, and below none makes the antagonist's
      pause shallower: _search_burst). The burst rate of the
      brainstem's burst neurons grows with the saccade's size and saturates (Van Gisbergen et
      al. 1981), and in a viscous plant the peak velocity follows the pulse force above the step,
      so the burst saturates with the scale of the main sequence's velocity. The pulse duration
      is searched on the model so that the eye lands on the target (`_search_pulse`, from the
      held start: rest, or the start's static equilibrium; with search=False it is
      `pulse_fraction` x the main-sequence duration); then both muscles slide to the step with
      time constant `slide_tau`.
    Nothing is tuned per amplitude: the burst law, slide_tau and the search rule are the same
    for all (burst_gain and slide_tau were set once, on the 14 deg saccade, docs/validation.md).
    landings: how many landings the search may simulate; 0 aims the pulse by the probe alone
    where its pulse is long enough (AIM_MIN_PULSE_S), for live targets: about half the search's
    time steps (shorter pulses are searched as usual).
    progress(k) is called after each FE solve of the planning (static solve or time step; k
    counts them; how many there will be is not known).
    """

    def __init__(self, sim, burst_gain=None, burst_scale_deg=BURST_SCALE_DEG, pulse_fraction=0.6,
                 slide_tau=SLIDE_TAU, tolerance_deg=0.05, search=True, settle=0.080, progress=None, landings=LANDINGS):
        self.sim = sim
        self.search = search
        self.landing_tolerance_deg = 0.25
        # landing trials the search may simulate; 0: the pulse is aimed by the probe alone (its
        # end whose coasting landing is on the target; no landing simulated, the burst kept) where
        # that pulse is at least AIM_MIN_PULSE_S, and searched as usual where it is not
        self.max_trials = int(landings)
        if self.max_trials < 0:
            raise ValueError(f"landings must be >= 0, got {landings}")
        self.settle = float(settle)
        self.progress = progress
        self.burst_gain = BURST_GAIN if burst_gain is None else float(burst_gain)
        self.burst_scale_deg = float(burst_scale_deg)
        if not self.burst_gain > 0 or not self.burst_scale_deg > 0:
            raise ValueError(f"burst_gain and burst_scale_deg must be > 0, got {self.burst_gain}, "
                             f"{self.burst_scale_deg}")
        self.pulse_fraction = float(pulse_fraction)
        self.slide_tau = float(slide_tau)
        self.tolerance = np.radians(tolerance_deg)
        self._steps = {}
        self._held = {}  # the steps' static equilibria (None: rest), where a search starts from
        self._last_static = None  # (activations, state) of the last static solve
        # every static gaze the step searches found, per axis and side: {(horizontal, sign): [(k, gaze
        # rad)]}, where the next search on that side starts its secant (the rest, (0, 0), is implied)
        self._step_gains = {}
        self._solver = None  # _static_solver()
        self.static_solves = 0
        self.solves = 0  # static solves and time steps: what progress(k) counts

    def _reduced(self):
        return getattr(self.sim, "backend", "fe") == "rom"

    def _static_solver(self):
        """The one static solver of this planner's solves. On a reduced model: modified Newton
        with secant updates, as a reduced tangent costs several residuals (2.4x less CPU per
        solve on the coarse eye, the same gaze to 1e-6 deg), its inverse carried over from one
        solve to the next (the secant's candidates are close), and the cheap tangent first;
        static_state walks there in one pseudo-time step, halved where it fails, as the walk's
        intermediate equilibria cost 8-17 iterations each (docs/rom.md, "the planner's static
        solves")."""
        if self._solver is None:
            reduced = self._reduced()
            self._solver = self.sim.static_solver(
                NewtonSettings(rtol=STATIC_RTOL, increment_tol=STATIC_INCREMENT_TOL, max_iterations=40,
                               shift_indefinite=True, reuse_tangent=reduced, reuse_ratio=0.5),
                exact_tangent=not reduced)
        return self._solver

    def _solved(self):
        self.solves += 1
        if self.progress:
            self.progress(self.solves)

    # ------------------------------------------------------------------ statics
    def _static_gaze(self, activations):
        """Yaw, pitch (rad) of the static equilibrium with `activations`, walked from rest."""
        return self.sim.model.gaze(self.static_state(activations))["fick_rad"][:2]

    def static_state(self, activations):
        """The static equilibrium with `activations`, walked from the last one found (the
        secant's candidates are close to each other) or from rest."""
        sim = self.sim
        m = sim.model
        start, s = self._last_static or (sim.rest_activations, sim.rest_state)
        s = s.copy()
        s.t = 0.0
        steps = 1 if self._reduced() else 2 if self._last_static else 4
        with m.driven_by(ramp(start, activations)):
            s = self._static_solver().solve(s, 1.0, steps=steps)
        self.static_solves += 1
        self._solved()
        self._last_static = (dict(activations), s)
        return s

    def _reciprocal(self, agonist, antagonist, k):
        rest = self.sim.rest_activations
        a = dict(rest)
        a[agonist] = rest[agonist] + k
        a[antagonist] = max(0.0, rest[antagonist] - k)
        return a

    def step_activations(self, target_deg, direction):
        """Tonic activations holding gaze `target_deg` (deg along the direction's axis, from
        primary) for saccades in `direction`'s axis; raises OutOfRange past the recti's reach."""
        key = (direction in ("left", "right"), round(float(target_deg), 4))
        if key in self._steps:
            return dict(self._steps[key])
        horizontal = key[0]
        axis = 0 if horizontal else 1
        # positive amplitude in the direction of `pos`
        pos = "left" if horizontal else "down"
        sign = 1.0 if target_deg >= 0 else -1.0
        d = pos if sign > 0 else {"left": "right", "down": "up"}[pos]
        ag, ant = agonist_antagonist(d, self.sim.eye)
        target = np.radians(abs(target_deg)) * sign
        if abs(target_deg) < 1e-9:
            self._steps[key] = dict(self.sim.rest_activations)
            self._held[key] = None  # rest
            return dict(self.sim.rest_activations)
        kmax = 1.0 - self.sim.rest_activations[ag]
        # k -> gaze component: the secant starts from the two equilibria found on this side that
        # are nearest the target (rest, primary, is one), the last the nearest; with none but
        # rest its first trial is k = 0.1 (an eccentric saccade's second search, or a generator's
        # next plan, then needs two or three solves instead of four or five)
        found = self._step_gains.setdefault((horizontal, sign), [])
        # rest listed twice: two points even before any is found (their secant is then refused)
        (k0, g0), (k1, g1) = sorted([(0.0, 0.0), (0.0, 0.0)] + found, key=lambda p: -abs(p[1] - target))[-2:]
        k = k1 + (target - g1) * (k1 - k0) / (g1 - g0) if (g1 - g0) * (k1 - k0) * sign > 0 else np.nan
        if np.isfinite(k) and abs(np.clip(k, 1e-4, kmax) - k1) > 1e-9:
            ks, gs, k = [k0, k1], [g0, g1], float(np.clip(k, 1e-4, kmax))
        else:  # nothing found on this side yet (or no usable secant): from rest
            ks, gs, k = [0.0], [0.0], min(0.1, kmax)
        for _ in range(12):
            g = self._static_gaze(self._reciprocal(ag, ant, k))[axis]
            ks.append(k)
            gs.append(g)
            found.append((k, g))
            if abs(g - target) <= self.tolerance:
                break
            # secant on the last two points (the gain falls as the agonist shortens)
            slope = (gs[-1] - gs[-2]) / (ks[-1] - ks[-2])
            if slope * sign <= 0:
                raise OutOfRange(f"the recti cannot turn the eye further {d}: at k={k:.3f} the gaze "
                                 f"is {np.degrees(g):.2f} deg and no longer grows",
                                 float(np.degrees(max(gs, key=lambda x: sign * x))), horizontal)
            k_new = k + (target - g) / slope
            if k_new > kmax:
                if k >= kmax - 1e-9:
                    raise OutOfRange(f"gaze {target_deg:.1f} deg ({d}) needs the {ag} beyond activation 1; "
                                     f"the recti reach {np.degrees(g):.2f} deg", float(np.degrees(g)), horizontal)
                k_new = kmax
            k = max(k_new, 1e-4)
        else:
            raise OutOfRange(f"no step activation found for {target_deg:.2f} deg in 12 static solves")
        out = self._reciprocal(ag, ant, k)
        self._steps[key] = out
        self._held[key] = self._last_static[1]  # the equilibrium of the last solve: this step's
        return dict(out)

    # ------------------------------------------------------------------ dynamics
    def burst_activation(self, amplitude_deg, step_activation):
        """The agonist's activation during the pulse of a saccade of `amplitude_deg`."""
        extra = self.burst_gain * (1.0 - np.exp(-float(amplitude_deg) / self.burst_scale_deg))
        return float(min(1.0, step_activation + extra))

    def plan(self, amplitude_deg, direction, start_deg=0.0, t0=0.0):
        """Profile for a saccade of `amplitude_deg` in `direction` starting at t0 from the
        held position `start_deg` (deg along the same axis: +left / +down, 0 = primary)."""
        if not amplitude_deg > 0:
            raise ValueError(f"amplitude must be > 0 deg, got {amplitude_deg}")
        yaw_pitch = direction_vector(direction)
        axis_sign = yaw_pitch[0] if yaw_pitch[0] != 0 else yaw_pitch[1]
        target = start_deg + axis_sign * amplitude_deg
        start = self.step_activations(start_deg, direction)
        step = self.step_activations(target, direction)
        ag, ant = agonist_antagonist(direction, self.sim.eye)
        guess = self.pulse_fraction * main_sequence_duration(amplitude_deg)
        pulse_a = self.burst_activation(amplitude_deg, step[ag])
        info = {"kind": "pulse_step", "amplitude_deg": amplitude_deg, "direction": direction,
                "start_deg": start_deg, "target_deg": target, "agonist": ag, "antagonist": ant,
                "burst_gain": self.burst_gain, "burst_scale_deg": self.burst_scale_deg,
                "pulse_activation": pulse_a, "slide_tau_s": self.slide_tau}

        def make(pulse_s, burst=1.0):
            """The pulse-step with a pulse of pulse_s, its burst `burst` x the law's above the
            step; below 0 the agonist holds its step and the antagonist keeps -burst of its step
            (a shallower pause; -1: none, a plain step)."""
            t1 = t0 + pulse_s
            a = step[ag] + max(burst, 0.0) * (pulse_a - step[ag])
            a_ant = -burst * step[ant] if burst < 0 else 0.0
            segs = {m: PulseStep(start[m], t0, start[m], t1, step[m], self.slide_tau) for m in self.sim.muscles}
            segs[ag] = PulseStep(start[ag], t0, a, t1, step[ag], self.slide_tau)
            segs[ant] = PulseStep(start[ant], t0, a_ant, t1, step[ant], self.slide_tau)
            return ActivationProfile(segs, dict(info, pulse_s=pulse_s, pulse_activation=a, burst_fraction=burst,
                                                antagonist_pulse_activation=a_ant))

        if not self.search:
            return make(guess)
        state = self._held[(direction in ("left", "right"), round(float(start_deg), 4))]
        held = None if state is None else (state, start)
        # the pause can be made shallower only where the antagonist has a step to pause from
        floor = -1.0 if step[ant] > 0 else 0.0
        pulse_s, burst, report = self._search_pulse(make, guess, target, amplitude_deg, direction, t0, held,
                                                    burst_floor=floor)
        prof = make(pulse_s, burst)
        prof.info["search"] = report
        return prof

    def _pulse_runs(self, make, t0, t_max, gaze, speed, passed):
        """What the landing searches share, from the state the simulation is in: one probe run
        holding the pulse (make(10 s)), with a snapshot at every step, until the eye passes the
        target (passed(gaze())) or t0 + t_max; and land(n), which restarts from the snapshot at
        step n and runs make(pulse ending at step n)'s slide-step until the eye stops: its
        speed(g, g_prev) falls below STOP_FRACTION of the probe's peak (the saccade's offset,
        as movements.py measures it), at most `settle` s. The pulse is simulated once, not per
        trial. Returns (n_max, land, runs): runs["steps"] counts the time steps run so far,
        runs["path"] holds gaze() at each snapshot, runs["passed"] whether the probe passed the
        target; land leaves the simulation where the eye stopped."""
        sim, dt = self.sim, self.sim.dt
        probe = make(10.0)  # a pulse that does not end
        snaps, runs = {}, {}
        n_max = int(np.ceil((t0 + t_max) / dt))
        peak_speed, g_prev = 0.0, gaze()
        path = [g_prev]
        runs["passed"] = False
        for k in range(n_max):
            snaps[k] = sim.snapshot()
            sim.set_activations(probe(sim.t))
            sim.step()
            self._solved()
            g = gaze()
            path.append(g)
            peak_speed = max(peak_speed, speed(g, g_prev))
            g_prev = g
            if passed(g):  # the pulse alone carries the eye past the target
                n_max = k + 1
                runs["passed"] = True
                break
        snaps[n_max] = sim.snapshot()
        runs["steps"] = n_max
        runs["path"] = path  # the probe's gaze at every snapshot

        def land(n):
            prof = make(n * dt - t0)
            sim.restore(snaps[n])
            g_prev = gaze()
            for _ in range(int(round(self.settle / dt))):
                sim.set_activations(prof(sim.t))
                sim.step()
                self._solved()
                runs["steps"] += 1
                g = gaze()
                if speed(g, g_prev) < STOP_FRACTION * peak_speed:
                    break
                g_prev = g
        return n_max, land, runs

    def _start_held(self, held):
        """Put the simulation at a held start, at rest in time (t = 0, no velocities): where a
        saccade's search starts. held: (static equilibrium, the activations holding it), or
        None: rest. With activation dynamics the activations and excitations are the holding
        ones, as they are after a long hold."""
        sim = self.sim
        sim.reset()
        if held is None:
            return
        state, acts = held
        s = state.copy()
        s.t = 0.0
        for name in ("v", "vdot", "a"):
            getattr(s, name)[:] = 0.0
        dynamics = ((dict(acts), dict(acts)),) if getattr(sim, "activation_dynamics", None) else ()
        sim.restore((s, sim.model.muscle_lengths(sim.full_state(s))) + dynamics)

    def _search_pulse(self, make, guess, target_deg, amplitude_deg, direction, t0, held=None, burst_floor=0.0):
        """Pulse duration (and burst height) that land the eye on the target, from the held
        start `held` (_start_held; None: rest): one probe run holds the pulse and keeps the state at
        every step; each candidate duration restarts from its snapshot and runs the slide-step
        until the eye stops (at most `settle` s); the landing error (gaze there minus target) is
        zeroed on the step grid inside a bracket, each trial aimed by the probe itself: the
        pulse end where the eye, coasting on for COAST_S, would land on the target, then a
        Newton step with that coasting landing's slope, then the secant through the two
        landings nearest the target. The secant alone took three landings for 10-20 deg
        saccades, the first of them the probe's end; aimed so, they take one or two. The pulse is
        simulated once, not per trial (_pulse_runs). Where even the shortest pulse lands past
        the target, the burst is too strong for the saccade: its height is searched at that
        pulse length (_search_burst, down to `burst_floor`). When two pulses longer than that
        overshoot, the secant through their landings estimates the shortest pulse's (report's
        "shortest_pulse_estimate_deg"), which only aims the burst search: that landing is not
        simulated. Returns (pulse_s, burst fraction, report)."""
        sim = self.sim
        axis = 0 if direction in ("left", "right") else 1
        sign = 1.0 if direction in ("left", "down") else -1.0
        target = np.radians(target_deg)
        dt = sim.dt
        self._start_held(held)
        try:
            n_max, land, runs = self._pulse_runs(
                make, t0, PROBE_SPAN * guess, gaze=lambda: sim.model.gaze(sim.state)["fick_rad"][axis],
                speed=lambda g, g_prev: sign * (g - g_prev) / dt, passed=lambda g: sign * (g - target) > 0)

            def error():
                """Gaze error (rad, along the direction) where the simulation is."""
                return sign * (sim.model.gaze(sim.state)["fick_rad"][axis] - target)

            def landing(n):
                """The error where the eye stops after a pulse ending at step n."""
                land(n)
                return error()

            n0 = int(np.ceil(t0 / dt)) + 1
            tol = np.radians(self.landing_tolerance_deg)
            trials = {}

            def trial(n):
                if n not in trials:
                    trials[n] = landing(n)
                return trials[n]

            estimate = None  # the shortest pulse's landing, from the secant, where it is not simulated
            x = sign * (np.asarray(runs["path"]) - target)  # the probe's error at each pulse end
            coasting = x + COAST_S * np.diff(x, prepend=x[0]) / dt  # and where the eye would land from there
            lo, hi = n0, n_max
            aimed = _coast_end(coasting, lo, hi) if runs["passed"] and hi - lo > 1 else None
            if self.max_trials == 0 and aimed is not None and aimed * dt - t0 >= AIM_MIN_PULSE_S - 1e-12:
                # aimed by the probe alone: its coasting estimate is the plan (no landing simulated)
                return aimed * dt - t0, 1.0, {"trials": [], "aimed_by_probe": True, "converged": None,
                                              "landing_estimate_deg": float(np.degrees(coasting[aimed])),
                                              "steps": runs["steps"]}
            # with landings 0, a short aimed pulse (whose coasting estimate misses the slide's push:
            # 5 deg saccades land 1.6 deg past it) or a probe that never reached the target is
            # searched as usual, on the same probe
            budget = self.max_trials or LANDINGS
            if runs["passed"] or trial(hi) >= 0:
                # bracket (lo, hi): e(lo) < 0 (a one-step pulse leaves the eye about where it
                # was, not simulated), e(hi) > 0 (where the probe passed the target, the eye
                # lands further on: not simulated either). The first trial is the pulse end
                # whose coasting landing is on the target, the second a Newton step with the
                # coasting landing's slope there, then the secant through the two landings
                # nearest the target (the landing is close to linear in the pulse length)
                n = aimed if aimed is not None else _coast_end(coasting, lo, hi) if hi - lo > 1 else hi
                while len(trials) < budget:
                    e = trial(n)
                    if abs(e) <= tol:
                        break
                    if e < 0:
                        lo = n
                    else:
                        hi = n
                    if hi - lo <= 1 or n == hi == n_max:
                        break
                    root = _secant_root(trials)
                    if root is None:
                        k = np.clip([n - 1, n + 1], 0, len(x) - 1)
                        slope = (coasting[k[1]] - coasting[k[0]]) / (k[1] - k[0])
                        root = n - e / slope if slope > 0 else 0.5 * (lo + hi)
                    n = min(max(int(round(root)), lo + 1), hi - 1)
                    if n == n0 + 1 and len(trials) >= 2 and min(trials.values()) > 0:
                        # the next trial would be the shortest pulse, and the secant through
                        # two overshooting landings says it overshoots too (the landing is
                        # close to linear in the pulse length): its burst is searched below,
                        # from that estimate, without landing the full burst first
                        estimate = _secant_value(trials, n)
                        if estimate is not None and estimate > 2 * tol:
                            break
                        estimate = None
                if hi not in trials and (not trials or min(map(abs, trials.values())) > tol) \
                        and len(trials) < budget:
                    trial(hi)  # the bracket closed on its untried end: that landing too
            best = min(trials, key=lambda k: abs(trials[k]))
            burst, landed, bursts = 1.0, trials[best], {}
            if estimate is not None:
                best, landed = n0 + 1, estimate
            if landed > tol and best == n0 + 1 and len(trials) < budget:
                bursts, _ = self._search_burst(make, best, t0, held, error, landed, np.radians(amplitude_deg), tol,
                                               budget - len(trials), runs, floor=burst_floor)
                if estimate is not None:
                    del bursts[1.0]  # not landed: the estimate
                burst = min(bursts, key=lambda b: abs(bursts[b]))
                landed = bursts[burst]
        finally:  # also when a trial fails: the simulation is back at rest, holding its activations
            sim.reset()
        report = {"trials": [(k * dt - t0, float(np.degrees(e))) for k, e in trials.items()],  # as tried
                  "converged": bool(abs(landed) <= tol), "landing_error_deg": float(np.degrees(landed)),
                  "steps": runs["steps"]}
        if bursts:
            report["burst_trials"] = [(b, float(np.degrees(e))) for b, e in bursts.items()]
        if estimate is not None:
            report["shortest_pulse_estimate_deg"] = float(np.degrees(estimate))
        return best * dt - t0, burst, report

    def _search_burst(self, make, n, t0, held, error, e_full, amplitude, tol, budget, runs, measure=None,
                      floor=0.0):
        """Burst heights (fractions of the law's burst above the step) tried at the pulse ending
        at step n: ({fraction: landing error}, the full burst's `e_full` included, {fraction:
        measure()} where the eye stopped, for what else a caller reads there; `e_full` may be
        an estimate): a secant on the fraction (_secant_root), the first by the landed
        amplitude taken proportional to it, none below `floor`, at most `budget` runs. The
        floor is 0 where make's pulse at fraction 0 is the step itself (the 3-D planner's:
        its pairs' increments take the antagonist's pause with the burst); the 1-D planner's
        antagonist still pauses at 0, and its floor -1 makes that pause shallower. Each run
        starts at the held start and stops where the eye stops, below STOP_FRACTION of its
        own peak speed after the pulse (at most `settle` s after it).
        Small saccades need this: a burst that saturates with the amplitude is too strong for
        them, and after even the shortest pulse the slide back to the step (slide_tau) carries
        the eye past a near target; at 1-2 deg the antagonist's full pause alone does."""
        sim, dt = self.sim, self.sim.dt
        bursts, measured = {1.0: e_full}, {}

        def run(b):
            prof = make(n * dt - t0, b)
            self._start_held(held)
            peak, e_prev = 0.0, error()
            for _ in range(n + int(round(self.settle / dt))):
                sim.set_activations(prof(sim.t))
                sim.step()
                self._solved()
                runs["steps"] += 1
                e = error()
                v, e_prev = (e - e_prev) / dt, e
                peak = max(peak, v)
                if sim.t > n * dt and v < STOP_FRACTION * peak:
                    break
            if measure is not None:
                measured[b] = measure()
            return e

        b = amplitude / (amplitude + e_full)
        for _ in range(budget):
            bursts[b] = run(b)
            if abs(bursts[b]) <= tol:
                break
            b_next = _secant_root(bursts)
            # where the secant goes below the floor, the floor is tried once, and if even that
            # lands past the target nothing lower will land
            b_next = 0.5 * b if b_next is None else min(max(b_next, floor), 1.0)
            if b_next < 0.0 and 0.0 not in bursts:
                # the pulse changes form at no burst (below it the antagonist's pause), so the
                # secant through bursts above it does not reach below: no burst is landed first
                b_next = 0.0
            if b_next in bursts:
                break
            b = b_next
        return bursts, measured
