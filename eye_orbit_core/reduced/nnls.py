"""Non-negative least squares stopped at a tolerance: the Lawson-Hanson active-set method,
greedy from x = 0, ended as soon as ||G x - b|| <= tol ||b|| (Chapman, Avery, Collins &
Farhat 2016). ECSW wants that sparse, inexact solution, not the optimum (scipy.optimize.nnls
has no stopping tolerance, and its optimum has as many non-zeros as rows). The least-squares
solves on the support reuse one economic QR, updated column by column."""
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla


@dataclass
class NNLSResult:
    x: np.ndarray
    residual: float       # ||G x - b|| / ||b||
    iterations: int
    converged: bool       # residual <= tol (False: the optimum or max_iterations came first)


def nnls(G, b, tol, max_iterations=None):
    """min ||G x - b|| subject to x >= 0, stopped at ||G x - b|| <= tol ||b||."""
    G = np.asarray(G, float)
    b = np.asarray(b, float)
    m, n = G.shape
    if b.shape != (m,):
        raise ValueError(f"b must have {m} entries, got shape {b.shape}")
    if not tol > 0:
        raise ValueError(f"tol must be > 0, got {tol}")
    max_iterations = 3 * n if max_iterations is None else int(max_iterations)
    bn = np.linalg.norm(b)
    x = np.zeros(n)
    if bn == 0.0:
        return NNLSResult(x, 0.0, 0, True)
    support = []                      # indices of the positive entries, in QR column order
    Q, R = np.zeros((m, 0)), np.zeros((0, 0))
    refused = np.zeros(n, bool)       # columns whose entry came out non-positive when added
    res = b.copy()
    it = 0
    while np.linalg.norm(res) > tol * bn and it < max_iterations:
        it += 1
        w = G.T @ res
        w[support] = -np.inf
        w[refused] = -np.inf
        j = int(np.argmax(w))
        if not w[j] > 0:
            break  # Kuhn-Tucker point: the optimum is above the tolerance
        Q, R = sla.qr_insert(Q, R, G[:, j], len(support), which="col")
        support.append(j)
        while True:
            z = sla.solve_triangular(R, Q.T @ b, check_finite=False)
            if np.all(z > 0):
                x[support] = z
                break
            if z[-1] <= 0 and support[-1] == j and x[j] == 0.0:
                # round-off refused the column the gradient asked for: leave it out for good
                refused[j] = True
                Q, R = sla.qr_delete(Q, R, len(support) - 1, 1, which="col")
                support.pop()
                break
            xs = x[support]
            neg = z <= 0
            alpha = np.min(xs[neg] / (xs[neg] - z[neg]))
            xs = xs + alpha * (z - xs)
            drop = [k for k in range(len(support)) if xs[k] <= 1e-14 * max(xs.max(), 1e-300) or neg[k] and
                    xs[k] <= 0]
            x[support] = np.maximum(xs, 0.0)
            for k in sorted(drop, reverse=True):
                Q, R = sla.qr_delete(Q, R, k, 1, which="col")
                x[support[k]] = 0.0
                support.pop(k)
            if not support:
                break
        res = b - G[:, support] @ x[support] if support else b.copy()
    rel = float(np.linalg.norm(res) / bn)
    return NNLSResult(x, rel, it, rel <= tol)
