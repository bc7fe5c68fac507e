"""Generalized-alpha on the reduced system: the FE's integrator (same Lie-group update of the
bodies, same Newton, step cuts and tangent reuse), with a dense solver for its r + 6 unknowns.
"""
import numpy as np
import scipy.linalg as sla

from ..integrators import GeneralizedAlpha, NewtonSettings

SHIFT_LEVELS = (0.0, 1e-3, 1e-2, 1e-1, 1.0)  # as linear.SHIFT_LEVELS: K + s diag(|K|)

# Newton settings for stepping a reduced model in real time (docs/rom.md, "Online cost"). A
# tangent costs several residual evaluations and its factorization is free, so the kept inverse
# is improved by secant updates (SecantSolver) and refactored only when an iteration reduces the
# residual by less than half. The residual tolerance is relative to the FE's force level at rest
# (ReducedProblem.force_scale), 1e-4 of it; the increment test asks the last correction to be
# 1e-2 of the step's change. Together they move the coarse eye's gaze by 6e-5 deg from a 1e-10
# solve on the bench's sequence (benchmarks/bench_rom_step.py --variants realtime,tight), over
# three orders of magnitude below the reduced model's own error against the FE, with 7 % fewer
# evaluations than at 1e-5 / 1e-3.
REALTIME_NEWTON = NewtonSettings(rtol=1e-4, increment_tol=1e-2, reuse_tangent=True, reuse_ratio=0.5,
                                 shift_indefinite=True, max_iterations=40)


class DenseSymmetricSolver:
    """Dense Cholesky of a symmetric tangent, kept for reuse (modified Newton); an indefinite
    tangent is shifted (shift_indefinite) or factored by LU. The interface of
    ``linear.SymmetricSolver`` that ``integrators.newton`` uses."""

    def __init__(self, shift_indefinite=False):
        self.shift_indefinite = shift_indefinite
        self._chol = None
        self._lu = None
        self._tag = None
        self.factorizations = 0
        self.shifted = 0
        self.fallbacks = 0

    def has_factor(self, tag=None):
        return (self._chol is not None or self._lu is not None) and self._tag == tag

    def resolve(self, b):
        return self._with_factor(b)

    def _with_factor(self, b):
        if self._chol is not None:
            return sla.cho_solve(self._chol, b, check_finite=False)
        return sla.lu_solve(self._lu, b, check_finite=False)

    def solve(self, A, b, tag=None):
        self._tag = tag
        self._chol = self._lu = None
        levels = SHIFT_LEVELS if self.shift_indefinite else SHIFT_LEVELS[:1]
        diag = np.abs(np.diag(A))
        for s in levels:
            self.factorizations += 1
            try:
                self._chol = sla.cho_factor(A + s * np.diag(diag) if s else A, check_finite=False)
            except np.linalg.LinAlgError:
                self.fallbacks += s == 0
                continue
            self.shifted += s > 0
            return self._with_factor(b)
        self._lu = sla.lu_factor(A, check_finite=False)
        return self._with_factor(b)


class SecantSolver(DenseSymmetricSolver):
    """DenseSymmetricSolver that keeps the inverse of the factored tangent explicitly and
    improves it after every Newton iteration with Broyden's rank-one update (the "good" one,
    applied to the inverse by Sherman-Morrison) from the correction s and the residual change
    y it caused. A reduced tangent costs several residuals to evaluate; the update costs
    O(n^2) for n = r + 6, learns how the tangent drifts within and across time steps (the
    activation and the force-velocity factor change it), and keeps modified Newton's
    convergence fast with far fewer tangent evaluations. The update leaves the inverse
    unsymmetric; the fixed point (r = 0) is what it was."""

    def __init__(self, shift_indefinite=False):
        super().__init__(shift_indefinite)
        self._H = None
        self.updates = 0

    def has_factor(self, tag=None):
        return self._H is not None and self._tag == tag

    def solve(self, A, b, tag=None):
        super().solve(A, b, tag)
        self._H = self._with_factor(np.eye(len(b)))
        return self._H @ b

    def resolve(self, b):
        return self._H @ b

    def observe(self, s, y):
        """H <- H + (s - H y) s^T H / (s^T H y), skipped when the denominator is degenerate."""
        Hy = self._H @ y
        den = float(s @ Hy)
        if not np.isfinite(den) or abs(den) <= 1e-12 * np.linalg.norm(s) * np.linalg.norm(Hy):
            return
        self._H += np.outer(s - Hy, s @ self._H) / den
        self.updates += 1


class ReducedGeneralizedAlpha(GeneralizedAlpha):
    """GeneralizedAlpha stepping a ReducedProblem: advance(state, h) -> new ReducedState,
    last_stats = [(h, NewtonStats)] of the (sub)steps, as the FE's.

    Its predictor stays the constant pseudo-acceleration: the basis holds only smooth modes, and
    on planned saccades (pulse, slide, step and hold) it starts Newton about as close as the
    constant velocity, which the FE eye prefers by far (the planner's 13 plans: 5 % fewer
    residual evaluations; a planned 10 deg saccade and its hold: 3 % fewer; bursts jumping to
    full activation: 20 % more; benchmarks/bench_predictor.py), and its trajectories stay."""

    def __init__(self, reduced_problem, rho_inf=0.8, settings=None, max_cuts=4, predictor="acceleration"):
        super().__init__(reduced_problem, rho_inf, settings, max_cuts, predictor)
        self.solver = SecantSolver(self.settings.shift_indefinite)

    def _step(self, base, h):
        with self.problem.holding_time(base.t + h):  # activations and loads at t_n+1, once per step
            return super()._step(base, h)
