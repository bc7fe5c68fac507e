"""Resting equilibrium at primary gaze with the muscles' pretension.

The pretension is established physically: the resting activations of the muscles are found so
that, in static equilibrium with the globe free, each muscle transmits its target tension
to the globe and the line of sight is primary (yaw and pitch zero). Four recti: 4 unknowns
(activations) for 4 tensions + 2 angles; torsion (roll) is reported but not controlled, the
four recti cannot set it independently. With the obliques (six-muscle models) the problem is
posed per antagonist pair (LR/MR, SR/IR, SO/IO): each pair's mean tension meets the mean of
its two targets, and the three gaze angles are zero (torsion too), 6 equations for 6 unknowns.
Within a pair the difference of the tensions is what turns the eye (LR/MR yaw, SR/IR pitch,
SO/IO torsion), so it is left to the angle targets: the obliques both abduct, and holding
primary gaze against them needs the MR above the LR (docs/obliques.md), which individual
80 mN targets would forbid. The residual is weighted (tension to 1 % of its target, angles to
0.01 deg); the four-recti problem is solved by Levenberg-Marquardt with finite-difference
Jacobians, each evaluation a static solve warm-started from the last equilibrium; the square
six-muscle problem as a root (square_solve: Newton with Broyden updates of a finite-difference
Jacobian), in a quarter of the static solves.

The targets are an argument (default: the parameter set's pretensions) and the activations
of each static solve are a schedule given to that solve (EyeModel.driven_by): solving leaves
the model and its parameter set as they were, also when a solve fails.
"""
import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from .integrators import NewtonSettings, StaticSolver
from .model import activation_to_wa

__all__ = ["TENSION_WEIGHT", "GAZE_WEIGHT_DEG", "PAIRS", "initial_activations", "ramp", "RestSolver", "Rest",
           "solve", "hold", "square_solve"]

TENSION_WEIGHT = 0.01  # fraction of the target
GAZE_WEIGHT_DEG = 0.01
PAIRS = (("LR", "MR"), ("SR", "IR"), ("SO", "IO"))  # the antagonist pairs of the six-muscle rest


def _targets(model, pretension):
    """{muscle: N}: the given targets, or the model's (parameter set); every muscle must have one."""
    pre = model.pretension if pretension is None else pretension
    if set(pre) != set(model.muscles):
        raise ValueError(f"pretension targets are given for {sorted(pre)} but the model has muscles {model.muscles}")
    return {m: float(pre[m]) for m in model.muscles}


def initial_activations(model, pretension=None):
    """Activations that give each muscle its pretension in the uniaxial state at lambda = 1 (a
    cable: at its rest length, where only the active term pulls)."""
    cfg = model.cfg["muscle"]
    pre = _targets(model, pretension)
    out = {}
    for m in model.muscles:
        if m in model.cables:
            law = model.cables[m].law
            out[m] = min(pre[m] / law.tension(law.tendon_length + law.fibre_length, 0.0, 1.0)[0], 1.0)
            continue
        area = model.muscle_area(m)
        target = pre[m] / area
        mat = model.muscle_materials[m]
        lo, hi = 0.0, 1.0
        for _ in range(60):  # bisection on the activation (the law is monotone in it)
            mid = 0.5 * (lo + hi)
            if mat.uniaxial_nominal_stress(1.0, activation_to_wa(mid, cfg)) < target:
                lo = mid
            else:
                hi = mid
        out[m] = 0.5 * (lo + hi)
    return out


def ramp(start, target):
    """Activation schedule along a static solve's pseudo-time 0 -> 1, from `start` to `target`."""
    def schedule(t):
        x = min(max(t, 0.0), 1.0)
        return {k: start[k] + (target[k] - start[k]) * x for k in start}
    return schedule


class RestSolver:
    """The rest's least-squares residual, each evaluation a static solve walked from the last.

    pretension: {muscle: N} targets (default: the parameter set's); start: (activations, state)
    the first solve walks from (default: the model's held activations and its reference state);
    progress(k) after each static solve (how many there will be is not known)."""

    def __init__(self, model, pretension=None, progress=None, steps=4, start=None, gaze_deg=None, held=None):
        """gaze_deg: the Fick angles (yaw, pitch, roll; deg) to hold (default primary) and held:
        {muscle: activation} kept fixed (not solved), both for the six-muscle static holds
        (hold()); a four-recti model supports neither."""
        self.model = model
        self.pretension = _targets(model, pretension)
        self.progress = progress
        self.steps = steps
        self.gaze_target = np.zeros(3) if gaze_deg is None else np.asarray(gaze_deg, float).reshape(3)
        self.held = {k: float(v) for k, v in (held or {}).items()}
        if (self.held or np.any(self.gaze_target)) and not model.cables:
            raise ValueError("gaze targets and held activations need a six-muscle model (the obliques)")
        unknown = set(self.held) - set(model.muscles)
        if unknown:
            raise KeyError(f"held activations for unknown muscles {sorted(unknown)}; muscles are {model.muscles}")
        self.unknowns = [k for k in model.muscles if k not in self.held]  # the order of x
        self.solver = StaticSolver(model.problem, NewtonSettings(max_iterations=40))
        acts, state = start if start is not None else (model.activation, model.problem.initial_state(t=0.0))
        self.activations = {m: float(acts[m]) for m in model.muscles}  # those of `state`
        self.state = state.copy()
        self.evaluations = 0

    def equilibrium(self, activations):
        """Static equilibrium with the given activations (of `unknowns`, in that order; the held
        ones added), walked from the last one along a linear ramp of the activations."""
        m = self.model
        target = dict(self.held)
        target.update(zip(self.unknowns, activations))
        target = {k: target[k] for k in m.muscles}
        s = self.state.copy()
        s.t = 0.0
        with m.driven_by(ramp(self.activations, target)):
            s = self.solver.solve(s, 1.0, steps=self.steps)
        self.activations = {k: float(v) for k, v in target.items()}
        self.state = s
        self.evaluations += 1
        if self.progress:
            self.progress(self.evaluations)
        return s

    def tensions(self, state):
        """Muscle tensions (N) of an equilibrium at the last solved activations."""
        return self.model.muscle_tensions(state, self.activations)

    def residual(self, x):
        s = self.equilibrium(x)
        T = self.tensions(s)
        pre = self.pretension
        if self.model.cables:  # per antagonist pair: the mean tension; the differences set the angles
            rt = []
            for pair in PAIRS:
                if set(pair) & set(self.held):
                    continue
                target = np.mean([pre[k] for k in pair])
                rt.append((np.mean([T[k] for k in pair]) - target) / (TENSION_WEIGHT * target))
            angles = 3 if not {"SO", "IO"} & set(self.held) else 2  # held obliques leave torsion free
            err = (self.model.gaze_deg(s) - self.gaze_target)[:angles]
            return np.array(rt + list(err / GAZE_WEIGHT_DEG))
        rt = [(T[k] - pre[k]) / (TENSION_WEIGHT * pre[k]) for k in self.model.muscles]
        rg = list(self.model.gaze_deg(s)[:2] / GAZE_WEIGHT_DEG)
        return np.array(rt + rg)


@dataclass
class Rest:
    """A resting equilibrium: the activations, the static state, the targets it was solved for."""
    activations: dict
    state: object
    pretension: dict
    static_solves: int
    wall_time_s: float


SQUARE_TOL = 1e-3  # weighted residual units: tensions to 1e-5 of their target, angles to 1e-5 deg


def square_solve(fun, x0, tol=SQUARE_TOL, max_evaluations=60, rel_step=1e-3):
    """Root of a square system fun(x) = 0 (the six-muscle rest and holds: one equation per
    unknown), each evaluation a static solve: Newton on a finite-difference Jacobian updated by
    Broyden's rank-one rule, with step halving when |fun| does not fall and a fresh Jacobian
    when Broyden's stalls. Far fewer static solves than Levenberg-Marquardt, which rebuilds the
    Jacobian every iteration. Returns x with max |fun(x)| <= tol, else raises RuntimeError."""
    x = np.asarray(x0, float).copy()
    r = fun(x)
    evaluations = [1]

    def jacobian(x, r):
        J = np.empty((len(r), len(x)))
        for j in range(len(x)):
            h = rel_step * max(abs(x[j]), 1e-2)
            e = x.copy()
            e[j] += h
            J[:, j] = (fun(e) - r) / h
        evaluations[0] += len(x)
        return J

    J = jacobian(x, r)
    fresh = True
    while np.abs(r).max() > tol:
        if evaluations[0] >= max_evaluations:
            raise RuntimeError(f"no root within {max_evaluations} static solves (max |residual| "
                               f"{np.abs(r).max():.3g}, tolerance {tol:g})")
        dx = np.linalg.solve(J, -r)
        step = 1.0
        while True:
            x_new = x + step * dx
            r_new = fun(x_new)
            evaluations[0] += 1
            if np.linalg.norm(r_new) < np.linalg.norm(r) or step < 0.1:
                break
            step *= 0.5
        if np.linalg.norm(r_new) >= np.linalg.norm(r):  # no descent along Broyden's direction
            if fresh:
                raise RuntimeError(f"no descent from max |residual| {np.abs(r).max():.3g} even on a fresh Jacobian")
            J, fresh = jacobian(x, r), True
            continue
        s_ = x_new - x
        J += np.outer(r_new - r - J @ s_, s_) / (s_ @ s_)
        x, r, fresh = x_new, r_new, False
    return x


def solve(model, pretension=None, progress=None):
    """The resting equilibrium for `pretension` ({muscle: N}; default: the parameter set's),
    from the uniaxial guess: Levenberg-Marquardt (four recti, more targets than unknowns) or
    square_solve (six muscles, square); progress(k) after each static solve."""
    t0 = time.perf_counter()
    rs = RestSolver(model, pretension, progress)
    x0 = initial_activations(model, rs.pretension)
    x = np.array([x0[k] for k in model.muscles])
    if model.cables:
        xs = square_solve(rs.residual, x)
        state = rs.equilibrium(xs) if not np.array_equal(xs, [rs.activations[k] for k in model.muscles]) \
            else rs.state
        return Rest(dict(rs.activations), state, dict(rs.pretension), rs.evaluations, time.perf_counter() - t0)
    sol = least_squares(rs.residual, x, method="lm", diff_step=1e-3, xtol=1e-10, ftol=1e-10, max_nfev=60)
    state = rs.equilibrium(sol.x)
    return Rest({k: float(v) for k, v in zip(model.muscles, sol.x)}, state, dict(rs.pretension), rs.evaluations,
                time.perf_counter() - t0)


def hold(model, gaze_deg, start, held=None, pretension=None, progress=None):
    """A static hold of a six-muscle model at the Fick angles gaze_deg (yaw, pitch, roll; deg),
    posed as the rest: each solved antagonist pair's mean tension at its pretension target (the
    co-contraction), the angles on target. held: {muscle: activation} kept fixed, e.g. the
    obliques at rest (then torsion is free and only yaw and pitch are targets). start:
    (activations, state) to walk from, e.g. the rest. Returns a Rest (its activations, all)."""
    t0 = time.perf_counter()
    rs = RestSolver(model, pretension, progress, start=start, gaze_deg=gaze_deg, held=held)
    x = square_solve(rs.residual, np.array([rs.activations[k] for k in rs.unknowns]))
    state = rs.equilibrium(x) if not np.array_equal(x, [rs.activations[k] for k in rs.unknowns]) else rs.state
    return Rest(dict(rs.activations), state, dict(rs.pretension), rs.evaluations, time.perf_counter() - t0)
