"""SymmetricSolver on definite and indefinite matrices (the fallbacks of an indefinite tangent)."""
import numpy as np
import scipy.sparse as sp

from eye_orbit_core.linear import SymmetricSolver


def _laplacian(n, shift):
    main = 2.0 * np.ones(n) - shift
    return sp.diags([-np.ones(n - 1), main, -np.ones(n - 1)], [-1, 0, 1], format="csr")


def test_definite_and_indefinite_solves_are_exact():
    rng = np.random.default_rng(3)
    b = rng.standard_normal(200)
    s = SymmetricSolver()
    A = _laplacian(200, 0.0)
    assert np.allclose(A @ s.solve(A, b), b, atol=1e-10)
    assert s.fallbacks == 0
    B = _laplacian(200, 1.1)  # eigenvalues 0.9 - 2 cos(k pi / 201): both signs, none zero
    x = s.solve(B, b)
    assert s.fallbacks == 1
    assert np.allclose(B @ x, b, atol=1e-8)
    assert np.allclose(B @ s.resolve(b), b, atol=1e-8)  # the kept (LDL') factorization


def test_shifted_direction_is_a_positive_definite_solve():
    b = np.ones(50)
    B = _laplacian(50, 0.5)
    s = SymmetricSolver(shift_indefinite=True)
    x = s.solve(B, b)
    assert s.shifted == 1
    # x solves B + s diag(|B|) for the first shift that is positive definite, not B itself
    D = np.abs(B.diagonal())
    shifts = [c for c in (1e-3, 1e-2, 1e-1, 1.0) if np.linalg.eigvalsh(B.toarray() + c * np.diag(D)).min() > 0]
    assert np.allclose((B + shifts[0] * sp.diags(D)) @ x, b, atol=1e-9)


def test_shift_search_starts_below_the_last_shift_that_held():
    """A run's tangents are alike: the next solve starts one level below the shift that held
    (fewer refused factorizations), and walks back down to the unshifted matrix."""
    b = np.ones(50)
    B = _laplacian(50, 0.5)
    D = np.abs(B.diagonal())

    def smallest_shift(M):
        return next(c for c in (0.0, 1e-3, 1e-2, 1e-1, 1.0)
                    if np.linalg.eigvalsh(M.toarray() + c * np.diag(D)).min() > 0)

    need = smallest_shift(B)
    assert need >= 1e-2  # so that the first search refuses at least two levels
    s = SymmetricSolver(shift_indefinite=True)
    s.solve(B, b)
    first = s.factorizations
    x = s.solve(B, b)
    assert s.factorizations - first == 2  # one level below (refused), then the one that held
    assert np.allclose((B + need * sp.diags(D)) @ x, b, atol=1e-9)
    assert s.factorizations - first < first
    A = _laplacian(50, 0.0)  # definite: the search walks down a level per solve, to A itself
    for _ in range(4):
        x = s.solve(A, b)
    assert np.allclose(A @ x, b, atol=1e-10)
