"""The two fits a reduced model is built with: the tolerance-driven NNLS of ECSW and the POD
basis with an energy tolerance."""
import numpy as np
import pytest
from scipy.optimize import nnls as scipy_nnls

from eye_orbit_core.reduced.basis import pod
from eye_orbit_core.reduced.nnls import nnls


def ecsw_like(rng, rows=120, cols=600):
    """Non-negative contributions whose all-ones sum is the target, as in ECSW training."""
    G = rng.random((rows, cols)) * rng.lognormal(0.0, 1.0, cols)[None, :]
    return G, G.sum(axis=1)


@pytest.mark.parametrize("tol", [1e-2, 1e-4, 1e-8])
def test_nnls_meets_its_tolerance_with_sparse_non_negative_weights(rng, tol):
    G, b = ecsw_like(rng)
    res = nnls(G, b, tol)
    assert res.converged
    rel = np.linalg.norm(G @ res.x - b) / np.linalg.norm(b)
    assert rel <= tol and abs(rel - res.residual) < 1e-12 * max(rel, 1e-300) + 1e-15
    assert np.all(res.x >= 0)
    n = np.count_nonzero(res.x)
    assert n <= G.shape[0], f"{n} non-zero weights for {G.shape[0]} rows"
    # it stops early: a looser tolerance keeps fewer units than the optimum, which keeps one per row
    x_opt, _ = scipy_nnls(G, b)
    if tol >= 1e-4:
        assert n < np.count_nonzero(x_opt), f"{n} units at tol {tol} vs {np.count_nonzero(x_opt)} at the optimum"


def test_nnls_weights_fewer_units_as_the_tolerance_loosens(rng):
    G, b = ecsw_like(rng)
    counts = [np.count_nonzero(nnls(G, b, tol).x) for tol in (1e-6, 1e-4, 1e-2, 1e-1)]
    assert all(a > b for a, b in zip(counts, counts[1:])), counts


def test_nnls_reports_an_unreachable_tolerance(rng):
    G, b = ecsw_like(rng, 40, 100)
    res = nnls(G, -b, 1e-3)  # outside the cone of non-negative columns: the optimum is x = 0
    assert not res.converged and abs(res.residual - 1.0) < 1e-12 and not np.any(res.x)
    with pytest.raises(ValueError, match="tol must be > 0"):
        nnls(G, b, 0.0)
    with pytest.raises(ValueError, match="b must have 40 entries"):
        nnls(G, b[:-1], 1e-3)


def test_nnls_matches_the_exact_optimum_when_the_tolerance_cannot_stop_it(rng):
    G = rng.standard_normal((60, 30))  # overdetermined, mixed signs: the optimum has a residual
    b = rng.standard_normal(60)
    res = nnls(G, b, 1e-12)
    x_opt, r_opt = scipy_nnls(G, b)
    assert not res.converged
    assert abs(np.linalg.norm(G @ res.x - b) - r_opt) < 1e-10 * r_opt
    assert np.allclose(res.x, x_opt, atol=1e-10)


def test_pod_keeps_the_modes_the_energy_tolerance_asks_for(rng):
    n, k = 200, 30
    Q, _ = np.linalg.qr(rng.standard_normal((n, k)))
    sigma = 10.0 ** -np.arange(k, dtype=float) * 0.5  # energies 1/4, 1/400, ...
    S = Q @ np.diag(sigma) @ np.linalg.qr(rng.standard_normal((k, k)))[0]
    for tol, r_expected in ((1e-1, 1), (1e-3, 2), (1e-7, 4)):
        V, s = pod(S, tol)
        assert V.shape == (n, r_expected), (tol, V.shape)
        assert np.allclose(V.T @ V, np.eye(r_expected), atol=1e-12)
        left = np.sum(s[r_expected:] ** 2) / np.sum(s ** 2)
        assert left <= tol < np.sum(s[r_expected - 1:] ** 2) / np.sum(s ** 2)
        # the span is that of the leading singular vectors
        assert np.allclose(np.abs(np.sum(V * Q[:, :r_expected], axis=0)), 1.0, atol=1e-8)
    assert pod(S, 1e-12, max_modes=3)[0].shape[1] == 3
    with pytest.raises(ValueError, match="nothing to build a basis from"):
        pod(np.zeros((5, 3)))
