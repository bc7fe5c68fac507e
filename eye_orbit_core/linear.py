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


class SymmetricSolver:
    def __init__(self, shift_indefinite=False):
        self._factor = None
        self._analyses = {}  # (mode, shape, nnz) -> CHOLMOD factor, its symbolic analysis reused
        self._lu = None
        self._tag = None
        self.fallbacks = 0
        self.shifted = 0
        self.shift_indefinite = shift_indefinite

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
            factor.cholesky_inplace(A)
        return factor

    def solve(self, A, b, tag=None):
        """Factor a symmetric A (scipy sparse), keep the factorization under `tag`, solve A x = b."""
        self._tag = tag
        self._lu = None
        # CSR of a symmetric matrix, transposed, is its CSC form without a copy
        A = A.T if sp.issparse(A) and A.format == "csr" else sp.csc_matrix(A)
        if cholmod is not None:
            try:
                self._factor = self._factorize(A, "supernodal")
                return self._factor(b)
            except cholmod.CholmodNotPositiveDefiniteError:
                self.fallbacks += 1
            if self.shift_indefinite:
                # a Levenberg-Marquardt-like shift A + s diag(A): still a descent direction for
                # Newton (which converges to the same solution, in more but far cheaper iterations)
                D = sp.diags(np.abs(A.diagonal()))
                for s in (1e-3, 1e-2, 1e-1, 1.0):
                    try:
                        self._factor = self._factorize((A + s * D).tocsc(), "supernodal")
                        self.shifted += 1
                        return self._factor(b)
                    except cholmod.CholmodNotPositiveDefiniteError:
                        continue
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
