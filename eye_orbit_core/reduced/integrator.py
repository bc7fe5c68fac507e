"""Generalized-alpha on the reduced system: the FE's integrator (same Lie-group update of the
bodies, same Newton, step cuts and tangent reuse), with a dense solver for its r + 6 unknowns.
"""
import numpy as np
import scipy.linalg as sla

from ..integrators import GeneralizedAlpha

SHIFT_LEVELS = (0.0, 1e-3, 1e-2, 1e-1, 1.0)  # as linear.SHIFT_LEVELS: K + s diag(|K|)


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
            return self.resolve(b)
        self._lu = sla.lu_factor(A, check_finite=False)
        return self.resolve(b)


class ReducedGeneralizedAlpha(GeneralizedAlpha):
    """GeneralizedAlpha stepping a ReducedProblem: advance(state, h) -> new ReducedState,
    last_stats = [(h, NewtonStats)] of the (sub)steps, as the FE's."""

    def __init__(self, reduced_problem, rho_inf=0.8, settings=None, max_cuts=4):
        super().__init__(reduced_problem, rho_inf, settings, max_cuts)
        self.solver = DenseSymmetricSolver(self.settings.shift_indefinite)
