"""Sparse symmetric linear solves: CHOLMOD with its symbolic analysis reused.

The pattern of the tangent never changes during a run, so the fill-reducing
ordering and symbolic factorization are done once; each Newton iteration only
refactors numerically. Indefinite tangents (e.g. a strongly activated muscle, whose
static tangent loses positive definiteness) fall back to CHOLMOD's simplicial LDL', which
needs no pivoting and is 2-3x faster than SuperLU here; SuperLU is the last resort.
"""
import warnings

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

try:
    from sksparse import cholmod
except ImportError:  # the core still works, only slower
    cholmod = None


class _Wrapped:
    """A CHOLMOD factor behind SuperLU's solve() (what resolve() calls on a fallback)."""

    def __init__(self, factor):
        self.factor = factor

    def solve(self, b):
        return self.factor(b)


# shifts tried on an indefinite tangent, A + s diag(|A|) (0: A itself)
SHIFT_LEVELS = (0.0, 1e-3, 1e-2, 1e-1, 1.0)


class SymmetricSolver:
    def __init__(self, shift_indefinite=False):
        self._factor = None
        self._analyses = {}  # (mode, shape, nnz) -> CHOLMOD factor, its symbolic analysis reused
        self._lu = None
        self._tag = None
        self.fallbacks = 0
        self.shifted = 0
        self.factorizations = 0         # numeric factorizations tried, including refused ones
        self.shift_indefinite = shift_indefinite
        self._level = 0                 # index in SHIFT_LEVELS of the last factorization that held

    def has_factor(self, tag=None):
        """True when a factorization made for `tag` is kept (see resolve)."""
        return (self._factor is not None or self._lu is not None) and self._tag == tag

    def resolve(self, b):
        """Solve with the last factorization (a modified-Newton step)."""
        if self._lu is not None:
            return self._lu.solve(np.asarray(b, dtype=float))
        return self._factor(b)

    def _factorize(self, A, mode):
        """Numeric CHOLMOD factorization of A (supernodal LL' or simplicial LDL'); the symbolic
        analysis is done once per mode and sparsity pattern."""
        key = (mode, A.shape, A.nnz)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", cholmod.CholmodTypeConversionWarning)
            if key not in self._analyses:
                self._analyses[key] = cholmod.analyze(A, mode=mode, ordering_method="default")
            factor = self._analyses[key]
            self.factorizations += 1
            factor.cholesky_inplace(A)
        return factor

    def solve(self, A, b, tag=None):
        """Factor a symmetric A (scipy sparse), keep the factorization under `tag`, solve A x = b."""
        self._tag = tag
        self._lu = None
        # CSR of a symmetric matrix, transposed, is its CSC form without a copy
        A = A.T if sp.issparse(A) and A.format == "csr" else sp.csc_matrix(A)
        if cholmod is not None:
            # a Levenberg-Marquardt-like shift A + s diag(A) on an indefinite A: still a descent
            # direction for Newton (which converges to the same solution, in more but far cheaper
            # iterations). Successive tangents of a run are alike, so the search starts one
            # level below the last shift that held instead of at A itself: each refused level
            # costs a factorization, and this walks back down as soon as a smaller shift holds.
            start = max(self._level - 1, 0) if self.shift_indefinite else 0
            D = None
            for level in range(start, len(SHIFT_LEVELS) if self.shift_indefinite else 1):
                s = SHIFT_LEVELS[level]
                if s > 0 and D is None:
                    D = sp.diags(np.abs(A.diagonal()))
                try:
                    self._factor = self._factorize(A if s == 0 else (A + s * D).tocsc(), "supernodal")
                except cholmod.CholmodNotPositiveDefiniteError:
                    if s == 0:
                        self.fallbacks += 1
                    continue
                self._level = level
                self.shifted += s > 0
                return self._factor(b)
            self._level = 0
            try:
                ldl = self._factorize(A, "simplicial")
                x = ldl(b)
                if np.all(np.isfinite(x)):
                    self._lu = _Wrapped(ldl)
                    return x
            except cholmod.CholmodError:
                pass
        self._lu = spla.splu(sp.csc_matrix(A))
        return self._lu.solve(np.asarray(b, dtype=float))
