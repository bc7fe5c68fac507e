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
pulse-step: from the held start to the target's step; every pair whose increment changes by at
  least `burst_share` of the largest change bursts: its agonist (the muscle whose activation
  rises) to step + share x burst (the 1-D burst law of the shift's amplitude, saccade.py) and its
  antagonist silent, all with one pulse duration, then every muscle slides to its step with
  slide_tau. A pair that changes less (e.g. the obliques in a horizontal saccade) steps at the
  onset without a burst: silencing its antagonist would kick the eye in torsion. Scaling each
  burst with its pair's share of the step change keeps the components in proportion, so that
  with one pulse duration the smaller component of an oblique saccade is stretched in time to
  match the larger, as in human oblique saccades (reference_values.yaml, main_sequence_shape,
  PMC2605951). The shared pulse duration is searched on the
  model so that the 2-D landing error is smallest: regula falsi on its component along the
  movement, at most `max_trials` landings, each restarted from a snapshot of one probe run of
  the pulse.
"""
import numpy as np

from .equilibrium import ramp
from .gaze import fick_angles
from .integrators import ConvergenceError, NewtonSettings
from .listing import torsion
from .saccade import (ActivationProfile, OutOfRange, PulseStep, SaccadePlanner, direction_vector,
                      main_sequence_duration)

__all__ = ["PAIRS", "ListingPlanner"]

PAIRS = (("LR", "MR"), ("SR", "IR"), ("SO", "IO"))  # k > 0: the first muscle is the agonist
BURST_SHARE = 0.25
FD_STEP = 0.005       # activation step of the rest Jacobian's finite differences
MAX_STATIC = 14       # static solves per step target (the 1-D planner allows 12 for one unknown)


class ListingPlanner(SaccadePlanner):
    """Pulse-step activations of the six muscles for (yaw, pitch) gaze shifts that end on
    Listing's plane. Settings as SaccadePlanner's (burst law, slide, search); burst_share: the
    fraction of the largest increment change from which a pair bursts; tolerance_deg applies to
    yaw, pitch and torsion of the static steps."""

    def __init__(self, sim, burst_share=BURST_SHARE, **settings):
        missing = {m for pair in PAIRS for m in pair} - set(sim.muscles)
        if missing:
            raise ValueError(f"ListingPlanner needs the six-muscle model (the obliques); {sim.model_name!r} has "
                             f"muscles {sim.muscles}, missing {sorted(missing)}")
        super().__init__(sim, **settings)
        self.burst_share = float(burst_share)
        if not 0.0 < self.burst_share <= 1.0:
            raise ValueError(f"burst_share must be in (0, 1], got {self.burst_share}")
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
        share = np.abs(dk) / np.abs(dk).max()
        extra = self.burst_activation(amplitude, 0.0)  # the 1-D law's burst above the step
        guess = self.pulse_fraction * main_sequence_duration(amplitude)
        bursts, pulses = {}, {}
        for (p, n), d, sh in zip(PAIRS, dk, share):
            if sh >= self.burst_share:
                ag, ant = (p, n) if d > 0 else (n, p)
                pulses[ag] = min(1.0, step[ag] + sh * extra)
                pulses[ant] = 0.0
                bursts[f"{p}/{n}"] = {"agonist": ag, "antagonist": ant, "share": float(sh),
                                     "pulse_activation": pulses[ag]}
        info = {"kind": "pulse_step_3d", "start_deg": start_deg.tolist(), "target_deg": target_deg.tolist(),
                "amplitude_deg": amplitude, "k_start": k0.tolist(), "k_step": k1.tolist(), "bursts": bursts,
                "burst_gain": self.burst_gain, "burst_scale_deg": self.burst_scale_deg,
                "burst_share": self.burst_share, "slide_tau_s": self.slide_tau}

        def make(pulse_s):
            t1 = t0 + pulse_s
            segs = {m: PulseStep(start[m], t0, pulses.get(m, step[m]), t1, step[m], self.slide_tau)
                    for m in self.sim.muscles}
            return ActivationProfile(segs, dict(info, pulse_s=pulse_s))

        if not self.search:
            return make(guess)
        pulse_s, report = self._search_pulse_2d(make, guess, start_deg, target_deg, t0)
        prof = make(pulse_s)
        prof.info["search"] = report
        return prof

    def _start_at(self, start_deg):
        """Put the simulation at the held start, at rest in time (t = 0, no velocities)."""
        sim = self.sim
        sim.reset()
        if self._key(start_deg) == (0.0, 0.0):
            return
        s = self.static_of(start_deg)
        s.t = 0.0
        for name in ("v", "vdot", "a"):
            getattr(s, name)[:] = 0.0
        sim.restore((s, sim.model.muscle_lengths(sim.full_state(s))))

    def _search_pulse_2d(self, make, guess, start_deg, target_deg, t0):
        """Pulse duration with the smallest 2-D landing error, as SaccadePlanner._search_pulse in
        1-D, on the same probe run and landings (_pulse_runs): the probe ends when the eye passes
        the target along the movement, a landing where the 2-D speed falls below STOP_FRACTION of
        the probe's peak; regula falsi (Illinois: the end kept twice has its error halved, so an
        assumed error at the short end does not hold the search back) on the error along the
        movement, at most max_trials landings;
        the trial with the smallest 2-D error is kept."""
        sim = self.sim
        target = np.radians(target_deg)
        u = (target - np.radians(start_deg)) / np.linalg.norm(target - np.radians(start_deg))
        dt = sim.dt

        def yaw_pitch():
            return fick_angles(sim.state.bodies[0].R)[:2]

        try:
            self._start_at(start_deg)
            n_max, land, runs = self._pulse_runs(
                make, t0, 2.5 * guess, gaze=yaw_pitch, speed=lambda g, g_prev: float(np.linalg.norm(g - g_prev)) / dt,
                passed=lambda g: (g - target) @ u > 0)

            def landing(n):
                land(n)
                return yaw_pitch() - target, float(torsion(sim.state.bodies[0].R))

            tol = np.radians(self.landing_tolerance_deg)
            trials = {}

            def along(n):
                if n not in trials:
                    trials[n] = landing(n)
                return float(trials[n][0] @ u)

            n0 = int(np.ceil(t0 / dt)) + 1
            hi = n_max
            if along(hi) >= 0:
                lo, e_lo = n0, -np.linalg.norm(target - np.radians(start_deg))
                n = min(max(int(round((t0 + guess) / dt)), lo + 1), hi - 1) if hi - lo > 1 else hi
                kept, scale_hi = None, 1.0  # Illinois: halve the end that stays put twice in a row
                while hi - lo > 1 and len(trials) < self.max_trials:
                    e = along(n)
                    if np.linalg.norm(trials[n][0]) <= tol:
                        break
                    if e < 0:
                        lo, e_lo = n, e
                        scale_hi = scale_hi * 0.5 if kept == "hi" else 1.0
                        kept = "hi"
                    else:
                        hi = n
                        e_lo = e_lo * 0.5 if kept == "lo" else e_lo
                        kept, scale_hi = "lo", 1.0
                    e_hi = along(hi) * scale_hi
                    n = int(round(lo + (hi - lo) * (-e_lo) / (e_hi - e_lo)))
                    n = min(max(n, lo + 1), hi - 1)
                    if n in trials:
                        n = (lo + hi) // 2
                        if n in trials:
                            break
            best = min(trials, key=lambda k: np.linalg.norm(trials[k][0]))
        finally:
            sim.reset()
        err = trials[best][0]
        return best * dt - t0, {
            "trials": [(k * dt - t0, *np.degrees(e).tolist()) for k, (e, _) in sorted(trials.items())],
            "converged": bool(np.linalg.norm(err) <= tol), "landing_error_deg": np.degrees(err).tolist(),
            "landing_torsion_deg": float(np.degrees(trials[best][1])), "steps": runs["steps"]}
