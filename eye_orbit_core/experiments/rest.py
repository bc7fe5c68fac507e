"""The rest experiment: the resting equilibrium (equilibrium.py) and how well it meets its
targets (each rectus at its pretension, the line of sight primary)."""
import numpy as np

from .. import equilibrium
from ..model import activation_to_wa


def run(model, progress=None):
    """Solve the rest of `model` for its parameter set's pretensions; returns (result dict,
    state). On success the model is left holding the resting activations (what a result
    series written from the state records); on failure it is unchanged."""
    rest = equilibrium.solve(model, progress=progress)
    state, acts, pre = rest.state, rest.activations, rest.pretension
    tensions = model.muscle_tensions(state, acts)
    gaze = model.gaze(state)
    result = {
        "muscle_tension_N": tensions,
        "pretension_target_N": dict(pre),
        "tension_error_percent": {k: 100.0 * (tensions[k] / pre[k] - 1.0) for k in model.muscles},
        "gaze_deg": [float(v) for v in model.gaze_deg(state)],
        "gaze_quaternion_xyzw": [float(v) for v in gaze["quaternion_xyzw"]],
        "line_of_sight": [float(v) for v in gaze["line_of_sight"]],
        "muscle_length_m": model.muscle_lengths(state),
        "muscle_reference_length_m": dict(model.path_length0),
        "rest_activations": dict(acts),
        "rest_w_a": {k: activation_to_wa(acts[k], model.cfg["muscle"]) for k in model.muscles},
        "globe_centre_displacement_mm": [float(v) * 1e3 for v in state.bodies[0].c],
        "static_solves": rest.static_solves,
        "wall_time_s": rest.wall_time_s,
    }
    result["line_of_sight_error_deg"] = float(np.degrees(np.arccos(np.clip(gaze["line_of_sight"][0], -1.0, 1.0))))
    result["meets_targets"] = {
        "tension_within_5_percent": bool(max(abs(v) for v in result["tension_error_percent"].values()) <= 5.0),
        "line_of_sight_within_0.1_deg": result["line_of_sight_error_deg"] <= 0.1,
        "torsion_within_0.1_deg": abs(result["gaze_deg"][2]) <= 0.1,
    }
    model.set_activations(acts)
    return result, state
