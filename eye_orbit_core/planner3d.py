"""Saccades in any direction for the six-muscle eye, holding Listing's law (listing.py).

SaccadePlanner (saccade.py) moves one agonist/antagonist pair of recti along one axis. With the
obliques the eye has a third degree of freedom, torsion, and a human eye keeps it on Listing's
plane (issue 13; docs/obliques.md, "3-D planner and Listing's law"). ListingPlanner:

step: three reciprocal increments k = (k_h, k_v, k_t), one per antagonist pair (LR/MR, SR/IR,
  SO/IO): k > 0 raises the pair's first muscle to rest + k and lowers the second to
  max(0, rest - k), k < 0 the other way round (no co-contraction beyond rest). The three k are
  the root of three equations on static equilibria of the Simulation (`sim.static_solver`, FE or
  reduced): Fick yaw and pitch on target and the torsional component of the rotation vector
  from primary zero (Listing's law). The root is found by Newton with Broyden updates, started
  from a finite-difference Jacobian at rest (3 static solves once per planner) and refreshed
  there when Broyden's direction stops descending. A k beyond an activation bound is clipped;
  when the clipped pair is still short the target is out of reach (saccade.OutOfRange, with the
  gaze reached). Steps are cached per target.
pulse-step: from the held start to the target's step, one pulse for all six muscles: the
  pulse's increments are the step's, k_target + burst x dk / max|dk| with dk the change of the
  increments (the 1-D burst law of the shift's amplitude, saccade.py, for the pair that changes
  most), turned into activations by the same reciprocal rule (an antagonist drops by as much as
  its agonist rises, at most to 0: the large pairs' antagonists are silent, a small pair's is
  lowered in proportion); then every muscle slides to its step with slide_tau. Every pair
  follows the movement in proportion, so with one pulse duration the smaller component of an
  oblique saccade is stretched in time to match the larger, as in human oblique saccades
  (reference_values.yaml, main_sequence_shape, PMC2605951). There is no threshold below which a
  pair steps without a pulse (an abrupt rule: a pair just below it got no pulse, one just above
  the whole silencing of its antagonist), and the aim below needs every pair to carry a pulse.
search: the pulse is not straight on the model (in a downward pulse the IR bursts and the SR is
  silenced, which pulls the eye nasally; the obliques pull it back partly: a vertical 15 deg
  saccade landed 0.93 deg nasally on the FE, docs/obliques.md), so two things are
  searched on the model, in polar form about the start: the pulse duration for the landing's
  component along the movement (the 1-D planner's probe run and secant, saccade.py; the second
  landing aimed by how far the eye coasted on after the probe's end), and the
  pulse's aim, a turn of its increments across the movement by the rest Jacobian, for the
  landing's direction. At most `max_trials` landings; the static step is not changed (it holds
  the target, where the eye ends).
"""
import numpy as np

from .equilibrium import ramp
from .gaze import fick_angles
from .integrators import ConvergenceError, NewtonSettings
from .listing import torsion
from .saccade import (COAST_S, PROBE_SPAN, ActivationProfile, OutOfRange, PulseStep, SaccadePlanner, _coast_end,
                      _secant_in_bracket, _secant_root, direction_vector, main_sequence_duration)

__all__ = ["PAIRS", "ListingPlanner"]

PAIRS = (("LR", "MR"), ("SR", "IR"), ("SO", "IO"))  # k > 0: the first muscle is the agonist
FD_STEP = 0.005       # activation step of the rest Jacobian's finite differences
MAX_STATIC = 14       # static solves per step target (the 1-D planner allows 12 for one unknown)


class ListingPlanner(SaccadePlanner):
    """Pulse-step activations of the six muscles for (yaw, pitch) gaze shifts that end on
    Listing's plane. Settings as SaccadePlanner's (burst law, slide, search); tolerance_deg
    applies to yaw, pitch and torsion of the static steps."""

    def __init__(self, sim, **settings):
        missing = {m for pair in PAIRS for m in pair} - set(sim.muscles)
        if missing:
            raise ValueError(f"ListingPlanner needs the six-muscle model (the obliques); {sim.model_name!r} has "
                             f"muscles {sim.muscles}, missing {sorted(missing)}")
        super().__init__(sim, **settings)
        if self.max_trials == 0:
            raise ValueError("landings 0 (a pulse aimed by the probe alone) is the four-recti planner's; the "
                             "six-muscle search needs at least one landing")
        self._k = {}            # target key -> increments k (3)
        self._jacobian = None   # d(yaw, pitch, torsion)/dk at rest (rad per unit activation)
        self._static = {}       # target key -> its static state (a search's start)

    # ------------------------------------------------------------------ statics
    def increments_to_activations(self, k):
        """The six activations of increments k (LR/MR, SR/IR, SO/IO)."""
        rest = self.sim.rest_activations
        a = dict(rest)
        for (p, n), kk in zip(PAIRS, k):
            ag, ant = (p, n) if kk >= 0 else (n, p)
            a[ag] = rest[ag] + abs(float(kk))
            a[ant] = max(0.0, rest[ant] - abs(float(kk)))
        return a

    def _bounds(self):
        rest = self.sim.rest_activations
        return (np.array([-(1.0 - rest[n]) for _, n in PAIRS]), np.array([1.0 - rest[p] for p, _ in PAIRS]))

    @staticmethod
    def angles(state):
        """(yaw, pitch, Listing torsion) in rad of a state of the eye."""
        R = state.bodies[0].R
        return np.array([*fick_angles(R)[:2], torsion(R)])

    def static_state(self, activations):
        """SaccadePlanner.static_state, walked in more pseudo-time steps when the walk from the
        last equilibrium fails (a long walk between far targets can take Newton out of the
        orbit: a cable's pulley inside the globe), then from rest."""
        try:
            return super().static_state(activations)
        except (ConvergenceError, ValueError):
            pass
        sim = self.sim
        starts = [self._last_static] if self._last_static else []
        for start in starts + [(sim.rest_activations, sim.rest_state)]:
            s = start[1].copy()
            s.t = 0.0
            solver = sim.static_solver(NewtonSettings(max_iterations=40, shift_indefinite=True,
                                                      reuse_tangent=getattr(sim, "backend", "fe") == "rom",
                                                      reuse_ratio=0.5))
            try:
                with sim.model.driven_by(ramp(start[0], activations)):
                    s = solver.solve(s, 1.0, steps=8)
            except (ConvergenceError, ValueError):
                continue
            self.static_solves += 1
            self._solved()
            self._last_static = (dict(activations), s)
            return s
        raise ConvergenceError(f"no static equilibrium found for activations {activations}")

    def _evaluate(self, k):
        s = self.static_state(self.increments_to_activations(k))
        return self.angles(s), s

    def rest_jacobian(self):
        """d(yaw, pitch, torsion)/dk at rest by forward differences (3 static solves, kept)."""
        if self._jacobian is None:
            J = np.empty((3, 3))
            for j in range(3):
                k = np.zeros(3)
                k[j] = FD_STEP
                J[:, j] = self._evaluate(k)[0] / FD_STEP  # rest is primary: angles 0
            self._jacobian = J
        return self._jacobian.copy()

    @staticmethod
    def _key(target_deg):
        return tuple(round(float(v), 4) for v in target_deg)

    def step(self, target_deg):
        """Increments k (3) and activations holding (yaw, pitch) `target_deg` (deg, +left / +down)
        in static equilibrium on Listing's plane. Raises OutOfRange past the reach."""
        key = self._key(target_deg)
        if len(key) != 2 or not all(np.isfinite(key)):
            raise ValueError(f"a step target is (yaw, pitch) in deg, got {target_deg!r}")
        if key in self._k:
            return self._k[key].copy(), self.increments_to_activations(self._k[key])
        if key == (0.0, 0.0):
            self._k[key] = np.zeros(3)
            self._static[key] = self.sim.rest_state
            return np.zeros(3), dict(self.sim.rest_activations)
        goal = np.array([*np.radians(key), 0.0])
        lo, hi = self._bounds()
        J = self.rest_jacobian()
        fresh = True
        k = np.zeros(3)
        r = -goal  # at rest (primary)
        solves = 0
        while True:
            dk = np.linalg.solve(J, -r)
            k_try = np.clip(k + dk, lo, hi)
            pinned = (k_try != k + dk) & (np.isclose(k, k_try))
            if np.any(pinned):  # a pair at its bound still asks for more
                self._out_of_range(key, k, r + goal, pinned)
            step_len = 1.0
            while True:
                g, s = self._evaluate(k + step_len * (k_try - k))
                solves += 1
                r_new = g - goal
                if np.linalg.norm(r_new) < np.linalg.norm(r) or step_len < 0.2 or solves >= MAX_STATIC:
                    break
                step_len *= 0.5
            if np.abs(r_new).max() <= self.tolerance:
                k = k + step_len * (k_try - k)
                break
            if solves >= MAX_STATIC:
                raise OutOfRange(f"no step activations found for gaze {key} deg in {MAX_STATIC} static solves "
                                 f"(yaw, pitch, torsion off by {np.round(np.degrees(r_new), 3).tolist()} deg)")
            if np.linalg.norm(r_new) >= np.linalg.norm(r):
                if fresh:
                    raise OutOfRange(f"no descent toward gaze {key} deg (off by "
                                     f"{np.round(np.degrees(r_new), 3).tolist()} deg)")
                J, fresh = self._jacobian_at(k, r + goal), True
                solves += 3
                continue
            k_new = k + step_len * (k_try - k)
            ds = k_new - k
            J += np.outer(r_new - r - J @ ds, ds) / (ds @ ds)
            k, r, fresh = k_new, r_new, False
        self._k[key] = k.copy()
        self._static[key] = s
        return k.copy(), self.increments_to_activations(k)

    def _jacobian_at(self, k, g):
        J = np.empty((3, 3))
        lo, hi = self._bounds()
        for j in range(3):
            e = k.copy()
            h = FD_STEP if k[j] + FD_STEP <= hi[j] else -FD_STEP
            e[j] += h
            J[:, j] = (self._evaluate(e)[0] - g) / h
        return J

    def _out_of_range(self, key, k, g, pinned):
        j = int(np.flatnonzero(pinned)[0])
        muscle = PAIRS[j][0] if k[j] > 0 else PAIRS[j][1]
        reach = np.degrees(g[:2])
        # the axis to clip: the pair's own for the recti, pitch for the obliques (they act on
        # torsion and vertically, and need more as the gaze leaves the horizontal meridian)
        axis = 0 if j == 0 else 1
        e = OutOfRange(f"gaze ({key[0]:+.2f}, {key[1]:+.2f}) deg needs the {muscle} beyond activation 1; with it "
                       f"at 1 the eye holds ({reach[0]:+.2f}, {reach[1]:+.2f}) deg, torsion "
                       f"{np.degrees(g[2]):+.2f} deg", float(reach[axis]), axis == 0)
        e.reach_yaw_pitch_deg = reach.tolist()
        raise e

    def step_activations(self, target_deg, direction=None):
        """SaccadePlanner's interface: with a direction, target_deg is along its axis (the other at
        0); without, (yaw, pitch)."""
        if direction is not None:
            yaw_pitch = direction_vector(direction)
            target_deg = (float(target_deg), 0.0) if yaw_pitch[0] != 0 else (0.0, float(target_deg))
        return self.step(target_deg)[1]

    def static_of(self, target_deg):
        """The static equilibrium of a planned step (after step())."""
        self.step(target_deg)
        return self._static[self._key(target_deg)].copy()  # static_state returns a fresh state

    # ------------------------------------------------------------------ dynamics
    def plan(self, amplitude_deg, direction, start_deg=0.0, t0=0.0):
        """SaccadePlanner's interface: a shift of `amplitude_deg` in `direction` from `start_deg`
        along its axis (the other axis at 0)."""
        if not amplitude_deg > 0:
            raise ValueError(f"amplitude must be > 0 deg, got {amplitude_deg}")
        u = np.array(direction_vector(direction))
        axis = 0 if u[0] != 0 else 1
        start = np.zeros(2)
        start[axis] = start_deg
        return self.plan_shift(start, start + u * amplitude_deg, t0)

    def plan_shift(self, start_deg, target_deg, t0=0.0):
        """Profile of all six muscles for a saccade from the held (yaw, pitch) `start_deg` to
        `target_deg` (deg), starting at t0."""
        start_deg, target_deg = np.asarray(start_deg, float), np.asarray(target_deg, float)
        shift = target_deg - start_deg
        amplitude = float(np.hypot(*shift))
        if not amplitude > 0:
            raise ValueError(f"start and target are the same gaze {start_deg.tolist()} deg: no saccade")
        k0, start = self.step(start_deg)
        k1, step = self.step(target_deg)
        dk = k1 - k0
        extra = self.burst_activation(amplitude, 0.0)  # the 1-D law's burst above the step
        guess = self.pulse_fraction * main_sequence_duration(amplitude)
        across = np.array([-shift[1], shift[0]]) / amplitude  # the gaze direction across the movement
        info = {"kind": "pulse_step_3d", "start_deg": start_deg.tolist(), "target_deg": target_deg.tolist(),
                "amplitude_deg": amplitude, "k_start": k0.tolist(), "k_step": k1.tolist(),
                "burst_gain": self.burst_gain, "burst_scale_deg": self.burst_scale_deg, "slide_tau_s": self.slide_tau}

        def make(pulse_s, aim_deg=0.0, burst=1.0):
            """The profile with a pulse of pulse_s whose direction is turned `aim_deg` across the
            movement (at the target's distance; > 0 toward `across`), its burst `burst` x the
            law's above the step."""
            d = dk if aim_deg == 0.0 else dk + self._increments_across(across, aim_deg)
            share = d / np.abs(d).max()
            pulses = {m: min(1.0, a) for m, a in self.increments_to_activations(k1 + burst * extra * share).items()}
            bursts = {f"{p}/{n}": {"agonist": p if sh > 0 else n, "share": float(abs(sh)),
                                   "pulse_activation": pulses[p if sh > 0 else n]}
                      for (p, n), sh in zip(PAIRS, share) if sh != 0.0}
            t1 = t0 + pulse_s
            segs = {m: PulseStep(start[m], t0, pulses[m], t1, step[m], self.slide_tau) for m in self.sim.muscles}
            return ActivationProfile(segs, dict(info, pulse_s=pulse_s, aim_deg=float(aim_deg), bursts=bursts,
                                                burst_fraction=float(burst)))

        if not self.search:
            return make(guess)
        pulse_s, aim_deg, burst, report = self._search_pulse_2d(make, guess, start_deg, target_deg, t0)
        prof = make(pulse_s, aim_deg, burst)
        prof.info["search"] = report
        return prof

    def _increments_across(self, across, aim_deg):
        """Increments that turn the gaze `aim_deg` along the (yaw, pitch) unit vector `across`
        without torsion, by the rest Jacobian (a correction of the pulse's direction, not a step)."""
        return np.linalg.solve(self.rest_jacobian(), np.radians([*(aim_deg * np.asarray(across)), 0.0]))

    def _held_at(self, start_deg):
        """The held start of a saccade from `start_deg` (SaccadePlanner._start_held; None: rest)."""
        if self._key(start_deg) == (0.0, 0.0):
            return None
        return self.static_of(start_deg), self.step(start_deg)[1]

    def _start_at(self, start_deg):
        """Put the simulation at the held start, at rest in time (t = 0, no velocities)."""
        self._start_held(self._held_at(start_deg))

    def _search_pulse_2d(self, make, guess, start_deg, target_deg, t0):
        """Pulse duration and aim with the smallest 2-D landing error, the landing error taken
        in polar form about the start: its component along the movement (the amplitude) is
        zeroed by the pulse duration as SaccadePlanner._search_pulse does in 1-D (the same probe
        run and landings, _pulse_runs, and the same secant, saccade._secant_in_bracket; the first
        landing is the probe's end, the second the pulse end where the eye, coasting on as far
        as it did after the probe's end, would land on the target; where the bracket closes on
        an end landed at an earlier aim, that end leaves it), its
        direction error by turning the pulse (make's aim): a secant on the aims tried, the first
        turn by the direction error itself (what the rest Jacobian predicts). The direction error
        is the cross component scaled to the target's distance, cross x A / (A + along): a pulse
        off by an angle lands off by that angle times the distance it went, whatever its length,
        so the two unknowns are nearly independent. Each new aim is a new probe run. At most
        max_trials landings; the trial with the smallest 2-D error is kept."""
        sim = self.sim
        target = np.radians(target_deg)
        shift = target - np.radians(start_deg)
        amplitude = float(np.linalg.norm(shift))
        u = shift / amplitude
        across = np.array([-u[1], u[0]])
        dt = sim.dt
        tol = np.radians(self.landing_tolerance_deg)

        def yaw_pitch():
            return fick_angles(sim.state.bodies[0].R)[:2]

        def probe(aim):
            """One probe run of the pulse turned by `aim` from the held start: (n_max, land, runs)."""
            self._start_at(start_deg)
            return self._pulse_runs(
                lambda pulse_s: make(pulse_s, aim), t0, PROBE_SPAN * guess, gaze=yaw_pitch,
                speed=lambda g, g_prev: float(np.linalg.norm(g - g_prev)) / dt, passed=lambda g: (g - target) @ u > 0)

        trials = []      # (n, aim deg, 2-D error rad, torsion rad)
        along = {}       # n -> error along the movement (rad) of the last landing at n (the secant's)
        landed_aim = {}  # n -> the aim of that landing
        direction = {}   # aim deg -> direction error (deg at the target's distance) of its last landing

        try:
            aim = 0.0
            n_max, land, runs = probe(aim)
            probes = [runs]

            def trial(n):
                land(n)
                e = yaw_pitch() - target
                trials.append((n, aim, e, float(torsion(sim.state.bodies[0].R))))
                along[n], landed_aim[n] = float(e @ u), aim
                direction[aim] = float(np.degrees(e @ across) * amplitude / (amplitude + e @ u))
                return e

            def turned():
                """After a landing off in direction: the next aim and its probe run."""
                nonlocal aim, n_max, land
                if abs(direction[aim]) <= 0.5 * self.landing_tolerance_deg:
                    return False
                reach = 0.5 * np.degrees(amplitude)  # a safeguard: at most a half-amplitude turn
                aim = float(np.clip(_secant_zero(direction), -reach, reach))
                n_max, land, runs = probe(aim)
                probes.append(runs)
                return True

            n0 = int(np.ceil(t0 / dt)) + 1
            hi = n_max
            trial(hi)
            if along[hi] >= 0:
                lo, e_lo = n0, -amplitude
                # how far the eye coasts on after the pulse, measured on the model at the
                # probe's end: the landing along the movement after a pulse ending at error x
                # with speed v is near x + coast v (saccade.COAST_S, 22 ms on the four-recti eye)
                x = (np.asarray(runs["path"]) - target) @ u
                v = np.diff(x, prepend=x[0]) / dt
                coast = (along[hi] - x[hi]) / v[hi] if v[hi] > 0 else COAST_S
                turned()  # the direction error hardly depends on the pulse's length: turn at once
                x = (np.asarray(probes[-1]["path"]) - target) @ u  # the turned pulse's probe
                top = min(hi, n_max + 1)  # that probe may have passed the target sooner
                n = _coast_end(x + coast * np.diff(x, prepend=x[0]) / dt, lo, top) if top - lo > 1 else min(hi, n_max)
                while hi - lo > 1 and len(trials) < self.max_trials:
                    e = trial(n)
                    if np.linalg.norm(e) <= tol:
                        break
                    if along[n] < 0:
                        lo, e_lo = n, along[n]
                    else:
                        hi = n
                    was_turned = turned()
                    if hi - lo <= 1:
                        # the bracket closed; an end landed at an earlier aim says little of this
                        # one (a turn moves the landing along the movement too): it leaves the
                        # bracket and the secant, and the bracket reopens to the probe's end or
                        # to the start
                        if landed_aim.get(hi, aim) != aim and n_max > lo + 1:
                            del along[hi]
                            hi = n_max
                        elif landed_aim.get(lo, aim) != aim and hi > n0 + 1:
                            del along[lo]
                            lo, e_lo = n0, -amplitude
                        else:
                            break
                        if _secant_root(along) is None:
                            n = (lo + hi) // 2
                            continue
                    n = _secant_in_bracket(along, lo, e_lo, hi)
                    if not was_turned and n in along:  # the interpolation repeats itself: halve instead
                        n = (lo + hi) // 2
                        if n in along:
                            break
                    n = min(n, n_max)
            best = min(trials, key=lambda tr: np.linalg.norm(tr[2]))
            n, aim, err, tors = best
            burst, bursts = 1.0, {}
            if float(err @ u) > tol and n == n0 + 1 and len(trials) < self.max_trials:
                # even the shortest pulse lands past the target: its burst is searched, as in 1-D
                bursts, landed = self._search_burst(
                    lambda pulse_s, b: make(pulse_s, aim, b), n, t0, self._held_at(start_deg),
                    lambda: float((yaw_pitch() - target) @ u), float(err @ u), amplitude, tol,
                    self.max_trials - len(trials), probes[-1],
                    measure=lambda: (yaw_pitch() - target, float(torsion(sim.state.bodies[0].R))))
                burst = min(landed, key=lambda b: np.linalg.norm(landed[b][0]), default=1.0)
                if burst != 1.0 and np.linalg.norm(landed[burst][0]) < np.linalg.norm(err):
                    err, tors = landed[burst]
                else:
                    burst = 1.0
        finally:
            sim.reset()
        report = {
            "trials": [(k * dt - t0, *np.degrees(e).tolist(), a) for k, a, e, _ in trials],
            "converged": bool(np.linalg.norm(err) <= tol), "landing_error_deg": np.degrees(err).tolist(),
            "landing_torsion_deg": float(np.degrees(tors)), "aim_deg": aim, "probes": len(probes),
            "steps": sum(r["steps"] for r in probes)}
        if bursts:
            report["burst_trials"] = [(b, float(np.degrees(e))) for b, e in bursts.items()]
        return n * dt - t0, aim, burst, report


def _secant_zero(errors):
    """The next aim: the secant through the two aims whose errors are nearest zero; from one
    aim, a turn by minus its error (the rest Jacobian's prediction: turning the pulse by x deg
    moves the landing x deg)."""
    aim = _secant_root(errors)
    if aim is None:
        aim = min(errors, key=lambda a: abs(errors[a]))
        aim -= errors[aim]
    return float(aim)
