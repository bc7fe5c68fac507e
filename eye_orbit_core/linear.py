"""Sparse symmetric linear solves: CHOLMOD with its symbolic analysis reused.

The pattern of the tangent never changes during a run, so the fill-reducing
ordering and symbolic factorization are done once; each Newton iteration only
refactors numerically. Indefinite tangents (e.g. past a buckling point) fall
back to SuperLU.
"""
import warnings

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

try:
    from sksparse import cholmod
except ImportError:  # the core still works, only slower
    cholmod = None


class SymmetricSolver:
    def __init__(self):
        self._factor = None
        self._pattern = None
        self.fallbacks = 0

    def solve(self, A, b):
        """Solve A x = b for a symmetric A (scipy sparse)."""
        A = sp.csc_matrix(A)
        if cholmod is not None:
            try:
                key = (A.shape, A.nnz)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", cholmod.CholmodTypeConversionWarning)
                    if self._factor is None or self._pattern != key:
                        self._factor = cholmod.analyze(A, mode="supernodal", ordering_method="default")
                        self._pattern = key
                    self._factor.cholesky_inplace(A)
                return self._factor(b)
            except cholmod.CholmodNotPositiveDefiniteError:
                self.fallbacks += 1
        return spla.splu(A).solve(np.asarray(b, dtype=float))
