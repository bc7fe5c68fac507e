"""Resting equilibrium at primary gaze with the muscles' pretension.

The pretension is established physically: the resting activations of the muscles are found so
that, in static equilibrium with the globe free, each muscle transmits its configured tension
to the globe and the line of sight is primary (yaw and pitch zero). That is 4 unknowns
(activations) for 4 tensions + 2 angles; it is solved as a weighted least-squares problem
(tension to 1 % of its target, angles to 0.01 deg) by Levenberg-Marquardt with finite-difference
Jacobians, each evaluation a static solve warm-started from the last equilibrium. Torsion (roll)
is reported but not controlled: the four recti cannot set it independently (the obliques do).
"""
import time

import numpy as np
from scipy.optimize import least_squares

from ..integrators import NewtonSettings, StaticSolver
from ..model import activation_to_wa

TENSION_WEIGHT = 0.01  # fraction of the target
GAZE_WEIGHT_DEG = 0.01


def initial_activations(model):
    """Activations that give each muscle its pretension in the uniaxial state at lambda = 1."""
    cfg = model.cfg["muscle"]
    out = {}
    for m in model.muscles:
        area = model.muscle_area(m)
        target = cfg["pretension"][m] / area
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


class RestSolver:
    def __init__(self, model, progress=None, steps=4):
        self.model = model
        self.progress = progress
        self.steps = steps
        self.solver = StaticSolver(model.problem, NewtonSettings(max_iterations=40))
        self.state = model.problem.initial_state(t=0.0)
        self.evaluations = 0

    def equilibrium(self, activations):
        """Static equilibrium with the given activations, walked from the last one."""
        m = self.model
        start = dict(m.activation)
        target = dict(zip(m.muscles, activations))

        def ramp(t):  # pseudo-time 0 -> 1 from the last activations to the new ones
            return {k: start[k] + (target[k] - start[k]) * min(max(t, 0.0), 1.0) for k in m.muscles}

        m.activation_path = ramp
        s = self.state.copy()
        s.t = 0.0
        s = self.solver.solve(s, 1.0, steps=self.steps)
        m.activation_path = None
        m.set_activations(target)
        self.state = s
        self.evaluations += 1
        if self.progress:
            self.progress(self.evaluations)
        return s

    def residual(self, x):
        s = self.equilibrium(x)
        T = self.model.muscle_tensions(s)
        pre = self.model.cfg["muscle"]["pretension"]
        rt = [(T[k] - pre[k]) / (TENSION_WEIGHT * pre[k]) for k in self.model.muscles]
        rg = list(self.model.gaze_deg(s)[:2] / GAZE_WEIGHT_DEG)
        return np.array(rt + rg)


def run(model, progress=None):
    t0 = time.perf_counter()
    rs = RestSolver(model, progress)
    x0 = initial_activations(model)
    x = np.array([x0[k] for k in model.muscles])
    sol = least_squares(rs.residual, x, method="lm", diff_step=1e-3, xtol=1e-10, ftol=1e-10, max_nfev=60)
    state = rs.equilibrium(sol.x)
    tensions = model.muscle_tensions(state)
    pre = model.cfg["muscle"]["pretension"]
    result = {
        "muscle_tension_N": tensions,
        "pretension_target_N": dict(pre),
        "tension_error_percent": {k: 100.0 * (tensions[k] / pre[k] - 1.0) for k in model.muscles},
        "gaze_deg": [float(v) for v in model.gaze_deg(state)],
        "gaze_quaternion_xyzw": [float(v) for v in model.gaze(state)["quaternion_xyzw"]],
        "line_of_sight": [float(v) for v in model.gaze(state)["line_of_sight"]],
        "muscle_length_m": model.muscle_lengths(state),
        "muscle_reference_length_m": dict(model.path_length0),
        "rest_activations": {k: float(v) for k, v in zip(model.muscles, sol.x)},
        "rest_w_a": {k: model.w_a(k) for k in model.muscles},
        "globe_centre_displacement_mm": [float(v) * 1e3 for v in state.bodies[0].c],
        "static_solves": rs.evaluations,
        "wall_time_s": time.perf_counter() - t0,
    }
    result["line_of_sight_error_deg"] = float(np.degrees(np.arccos(np.clip(
        model.gaze(state)["line_of_sight"][0], -1.0, 1.0))))
    result["meets_targets"] = {
        "tension_within_5_percent": bool(max(abs(v) for v in result["tension_error_percent"].values()) <= 5.0),
        "line_of_sight_within_0.1_deg": result["line_of_sight_error_deg"] <= 0.1,
        "torsion_within_0.1_deg": abs(result["gaze_deg"][2]) <= 0.1,
    }
    return result, state
