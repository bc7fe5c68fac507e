"""POD basis of the tissue displacement: the leading left singular vectors of the snapshots
u - u_rest (free components), as many as an energy tolerance asks for."""
import numpy as np


def pod(snapshots, energy_tol=1e-6, max_modes=None):
    """snapshots: (n_free, k) displacements from u_rest. Returns (V, sigma): the smallest
    orthonormal basis V (n_free, r) whose discarded energy sum_{i>r} sigma_i^2 is at most
    energy_tol of the total, and all singular values sigma (to judge the choice)."""
    S = np.asarray(snapshots, float)
    if S.ndim != 2 or S.shape[1] == 0:
        raise ValueError(f"snapshots must be (n_free, k) with k >= 1, got shape {S.shape}")
    if not 0.0 <= energy_tol < 1.0:
        raise ValueError(f"energy_tol must be in [0, 1), got {energy_tol}")
    U, sigma, _ = np.linalg.svd(S, full_matrices=False)
    e = sigma ** 2
    total = e.sum()
    if total == 0.0:
        raise ValueError("all snapshots equal u_rest: nothing to build a basis from")
    left = total - np.cumsum(e)  # energy discarded when keeping 1, 2, ... modes
    r = int(np.argmax(left <= energy_tol * total)) + 1
    r = min(r, int(np.sum(sigma > sigma[0] * 1e-12)))  # never keep round-off directions
    if max_modes is not None:
        r = min(r, int(max_modes))
    return np.ascontiguousarray(U[:, :r]), sigma
