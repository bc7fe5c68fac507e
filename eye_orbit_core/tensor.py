"""Small 3x3 tensor algebra for the numba kernels.

Everything is written in terms of the deformation gradient F so that stress
P = dPsi/dF and tangent A = d2Psi/dFdF follow from the chain rule over a few
invariants. The tensor cross product of Bonet, Gil & Ortigosa (2015),
(A x B)_kL = e_kim e_LJN A_iJ B_mN, gives the cofactor H = 1/2 F x F and its
derivative dH : dF = F x dF without any inverse.
Tangents are 9x9 arrays indexed [3 i + J, 3 k + L].

The ``*_into`` / ``add_*`` helpers write into caller-owned arrays: the element
loops call them once per element, where a heap allocation costs more than the
arithmetic.
"""
import numba as nb
import numpy as np

# error_model="numpy": an inverted element gives inf/nan (which Newton rejects), not an exception.
# inline="always": these helpers and the material laws built on them (material_kernels) are
# merged into each element kernel that calls them, so the per-element calls pass no array
# structs: a reduced residual evaluation 15 % faster, results bit for bit the same, at the price
# of about 40 s more compilation on a fresh checkout (docs/benchmarks.md, 2026-12-22). Inlining
# the element kernels themselves too made a cold compile of the reduced model take 7 minutes.
_njit = nb.njit(cache=True, fastmath=False, error_model="numpy", inline="always")


@_njit
def cross_into(A, B, C):
    """C = A x B (symmetric in A, B); C must not alias A or B."""
    C[0, 0] = A[1, 1] * B[2, 2] - A[1, 2] * B[2, 1] - A[2, 1] * B[1, 2] + A[2, 2] * B[1, 1]
    C[0, 1] = A[1, 2] * B[2, 0] - A[1, 0] * B[2, 2] + A[2, 0] * B[1, 2] - A[2, 2] * B[1, 0]
    C[0, 2] = A[1, 0] * B[2, 1] - A[1, 1] * B[2, 0] - A[2, 0] * B[1, 1] + A[2, 1] * B[1, 0]
    C[1, 0] = A[0, 2] * B[2, 1] - A[0, 1] * B[2, 2] + A[2, 1] * B[0, 2] - A[2, 2] * B[0, 1]
    C[1, 1] = A[0, 0] * B[2, 2] - A[0, 2] * B[2, 0] - A[2, 0] * B[0, 2] + A[2, 2] * B[0, 0]
    C[1, 2] = A[0, 1] * B[2, 0] - A[0, 0] * B[2, 1] + A[2, 0] * B[0, 1] - A[2, 1] * B[0, 0]
    C[2, 0] = A[0, 1] * B[1, 2] - A[0, 2] * B[1, 1] - A[1, 1] * B[0, 2] + A[1, 2] * B[0, 1]
    C[2, 1] = A[0, 2] * B[1, 0] - A[0, 0] * B[1, 2] + A[1, 0] * B[0, 2] - A[1, 2] * B[0, 0]
    C[2, 2] = A[0, 0] * B[1, 1] - A[0, 1] * B[1, 0] - A[1, 0] * B[0, 1] + A[1, 1] * B[0, 0]


@_njit
def cross(A, B):
    """Tensor cross product A x B (symmetric in A, B)."""
    C = np.empty((3, 3))
    cross_into(A, B, C)
    return C


@_njit
def det3(F):
    return (F[0, 0] * (F[1, 1] * F[2, 2] - F[1, 2] * F[2, 1])
            - F[0, 1] * (F[1, 0] * F[2, 2] - F[1, 2] * F[2, 0])
            + F[0, 2] * (F[1, 0] * F[2, 1] - F[1, 1] * F[2, 0]))


@_njit
def cofactor_into(F, H):
    """H = cof F = det(F) F^-T = 1/2 F x F."""
    cross_into(F, F, H)
    for i in range(3):
        for j in range(3):
            H[i, j] *= 0.5


@_njit
def cofactor(F):
    """H = cof F = det(F) F^-T = 1/2 F x F."""
    H = np.empty((3, 3))
    cofactor_into(F, H)
    return H


@_njit
def matmul_into(A, B, C):
    """C = A B for 3x3 (an explicit loop: numba's ``@`` calls BLAS and allocates)."""
    for i in range(3):
        for j in range(3):
            C[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


@_njit
def ddot(A, B):
    """A : B for 3x3."""
    s = 0.0
    for i in range(3):
        for j in range(3):
            s += A[i, j] * B[i, j]
    return s


@_njit
def add_outer(A, c, X, Y):
    """A += c * (X (x) Y) for 3x3 X, Y, as a 9x9 block."""
    for a in range(9):
        xa = X[a // 3, a % 3] * c
        if xa != 0.0:
            for b in range(9):
                A[a, b] += xa * Y[b // 3, b % 3]


@_njit
def _levi(i, j, k):
    """e_ijk for indices in 0..2."""
    return 0.5 * (i - j) * (j - k) * (k - i)


@_njit
def add_cross_hessian(A, c, X):
    """A += c * d/dF (X x F), i.e. the bilinear form dF1 : (X x dF2).

    This is the second derivative of J (X = F) and the constant part of d2K.
    Entry [3k+L, 3m+N] is c e_kim e_LJN X_iJ: at most one i and one J are
    non-zero, so it is written directly (no unit-tensor loop).
    """
    for k in range(3):
        for m in range(3):
            if k == m:
                continue
            i = 3 - k - m
            ekim = _levi(k, i, m)
            for L in range(3):
                for N in range(3):
                    if L == N:
                        continue
                    J = 3 - L - N
                    A[3 * k + L, 3 * m + N] += c * ekim * _levi(L, J, N) * X[i, J]
