"""Resting equilibrium at primary gaze with the muscles' pretension.

The pretension is established physically: the resting activations of the muscles are found so
that, in static equilibrium with the globe free, each muscle transmits its target tension
to the globe and the line of sight is primary (yaw and pitch zero). Four recti: 4 unknowns
(activations) for 4 tensions + 2 angles; torsion (roll) is reported but not controlled, the
four recti cannot set it independently. With the obliques (six-muscle models): 6 unknowns for
4 rectus tensions + the oblique pair's mean tension (the mean of their two targets) + 3 angles
(torsion zero too). The obliques are the torsion pair (SO intorts, IO extorts), so their
difference is left to the torsion target rather than to two separate tension targets: with
both tensions and torsion prescribed the problem would have one target too many for the pair
(no measured oblique tension at primary gaze is exact enough to overrule Listing's primary
position). It is solved as a weighted least-squares problem (tension to 1 % of its target,
angles to 0.01 deg) by Levenberg-Marquardt with finite-difference Jacobians, each evaluation a
static solve warm-started from the last equilibrium.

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

__all__ = ["TENSION_WEIGHT", "GAZE_WEIGHT_DEG", "initial_activations", "ramp", "RestSolver", "Rest", "solve"]

TENSION_WEIGHT = 0.01  # fraction of the target
GAZE_WEIGHT_DEG = 0.01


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

    def __init__(self, model, pretension=None, progress=None, steps=4, start=None):
        self.model = model
        self.pretension = _targets(model, pretension)
        self.progress = progress
        self.steps = steps
        self.solver = StaticSolver(model.problem, NewtonSettings(max_iterations=40))
        acts, state = start if start is not None else (model.activation, model.problem.initial_state(t=0.0))
        self.activations = {m: float(acts[m]) for m in model.muscles}  # those of `state`
        self.state = state.copy()
        self.evaluations = 0

    def equilibrium(self, activations):
        """Static equilibrium with the given activations (in model.muscles order), walked from
        the last one along a linear ramp of the activations."""
        m = self.model
        target = dict(zip(m.muscles, activations))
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
        pre, cables = self.pretension, self.model.cables
        rt = [(T[k] - pre[k]) / (TENSION_WEIGHT * pre[k]) for k in self.model.muscles if k not in cables]
        if cables:  # the pair's mean tension; their difference is set by the torsion target
            mean_t = np.mean([pre[k] for k in cables])
            rt.append((np.mean([T[k] for k in cables]) - mean_t) / (TENSION_WEIGHT * mean_t))
        angles = 3 if cables else 2
        rg = list(self.model.gaze_deg(s)[:angles] / GAZE_WEIGHT_DEG)
        return np.array(rt + rg)


@dataclass
class Rest:
    """A resting equilibrium: the activations, the static state, the targets it was solved for."""
    activations: dict
    state: object
    pretension: dict
    static_solves: int
    wall_time_s: float


def solve(model, pretension=None, progress=None):
    """The resting equilibrium for `pretension` ({muscle: N}; default: the parameter set's),
    by Levenberg-Marquardt from the uniaxial guess; progress(k) after each static solve."""
    t0 = time.perf_counter()
    rs = RestSolver(model, pretension, progress)
    x0 = initial_activations(model, rs.pretension)
    x = np.array([x0[k] for k in model.muscles])
    sol = least_squares(rs.residual, x, method="lm", diff_step=1e-3, xtol=1e-10, ftol=1e-10, max_nfev=60)
    state = rs.equilibrium(sol.x)
    return Rest({k: float(v) for k, v in zip(model.muscles, sol.x)}, state, dict(rs.pretension), rs.evaluations,
                time.perf_counter() - t0)
