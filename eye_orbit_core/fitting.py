"""Fit the passive muscle law to length-tension data (the paper's Fig. 3).

The model curve is the incompressible uniaxial nominal fibre stress at zero
activation, computed by the same material kernel the FE uses. Parameters are
fitted in log space (alpha, beta, mu > 0) and w0 through a logistic map (0 < w0 < 1)
by nonlinear least squares (scipy's trust-region reflective).
"""
import csv
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from .materials import muscle

PARAMETERS = ("alpha", "beta", "w0", "mu")


def passive_force(stretch, alpha, beta, w0, mu, area):
    """Passive fibre force (N) of a muscle of reference cross-section `area` (m^2)."""
    mat = muscle(mu, alpha, beta, w0)
    return np.array([mat.uniaxial_nominal_stress(l, 0.0) for l in np.atleast_1d(stretch)]) * area


def read_length_tension(path):
    """CSV with a header naming `stretch` and `force_N` columns (extra columns ignored)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{path}: no data rows")
    missing = {"stretch", "force_N"} - set(rows[0])
    if missing:
        raise ValueError(f"{path}: missing column(s) {sorted(missing)}; header is {list(rows[0])}")
    try:
        lam = np.array([float(r["stretch"]) for r in rows])
        force = np.array([float(r["force_N"]) for r in rows])
    except ValueError as e:
        raise ValueError(f"{path}: non-numeric value ({e})") from None
    if np.any(~np.isfinite(lam)) or np.any(~np.isfinite(force)) or np.any(lam <= 0):
        raise ValueError(f"{path}: stretches must be finite and > 0, forces finite")
    if len(lam) < len(PARAMETERS) + 1:
        raise ValueError(f"{path}: need at least {len(PARAMETERS) + 1} points to fit {len(PARAMETERS)} parameters")
    return lam, force


@dataclass
class PassiveFit:
    params: dict
    std_errors: dict
    rms_residual_N: float
    stretch: np.ndarray
    force: np.ndarray
    area: float

    def predict(self, stretch):
        return passive_force(stretch, **self.params, area=self.area)


def _to_params(z, fixed):
    free = iter(z)
    out = {}
    for name in PARAMETERS:
        if name in fixed:
            out[name] = fixed[name]
        elif name == "w0":
            out[name] = float(1.0 / (1.0 + np.exp(-next(free))))
        else:
            out[name] = float(np.exp(next(free)))
    return out


def fit_passive(stretch, force, area, initial=None, fixed=None, progress=None):
    """Least-squares fit of (alpha, beta, w0, mu) to (stretch, force) data.

    area: reference cross-section (m^2); initial: starting values (defaults: the seed
    constants); fixed: parameters to hold; progress(k): after each of the k evaluations of
    the model curve (the total is not known). Standard errors from the Jacobian at the optimum.
    """
    fixed = dict(fixed or {})
    unknown = set(fixed) - set(PARAMETERS)
    if unknown:
        raise ValueError(f"unknown parameter(s) {sorted(unknown)}; fittable: {PARAMETERS}")
    start = {"alpha": 15.0, "beta": 1.0, "w0": 0.7866, "mu": 17.92}
    start.update(initial or {})
    names = [p for p in PARAMETERS if p not in fixed]
    z0 = [np.log(start[p] / (1 - start[p])) if p == "w0" else np.log(start[p]) for p in names]
    scale = max(np.max(np.abs(force)), 1e-300)

    evaluations = 0

    def residual(z):
        nonlocal evaluations
        r = (passive_force(stretch, **_to_params(z, fixed), area=area) - force) / scale
        evaluations += 1
        if progress:
            progress(evaluations)
        return r

    sol = least_squares(residual, z0, method="trf", x_scale="jac", xtol=1e-14, ftol=1e-14, gtol=1e-14,
                        max_nfev=2000)
    params = _to_params(sol.x, fixed)
    res = sol.fun * scale
    dof = max(len(force) - len(names), 1)
    sigma2 = float(res @ res) / dof
    # covariance in the fitted coordinates, mapped to the parameters by the chain rule
    J = sol.jac * scale
    try:
        cov = np.linalg.inv(J.T @ J) * sigma2
    except np.linalg.LinAlgError:
        cov = np.full((len(names), len(names)), np.inf)
    std = {}
    for i, p in enumerate(names):
        d = params[p] * (1 - params[p]) if p == "w0" else params[p]
        std[p] = float(abs(d) * np.sqrt(max(cov[i, i], 0.0)))
    for p in fixed:
        std[p] = 0.0
    return PassiveFit(params, std, float(np.sqrt(np.mean(res ** 2))), np.asarray(stretch), np.asarray(force), area)


def plot_fit(fit, path, title="passive length-tension fit"):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    lam = np.linspace(fit.stretch.min(), fit.stretch.max(), 200)
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot(fit.stretch, fit.force * 1e3, "o", label="data")
    label = ", ".join(f"{k}={v:.4g}" for k, v in fit.params.items())
    ax.plot(lam, fit.predict(lam) * 1e3, "-", label=f"fit: {label}")
    ax.set_xlabel("fibre stretch (-)")
    ax.set_ylabel("passive force (mN)")
    ax.set_title(title)
    ax.legend(fontsize=7)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
