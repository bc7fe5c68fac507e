"""Forced duction: a tangential force at the limbus rotates the passive eye (Collins et al. 1981).

The muscles are passive (activation 0, as under the anaesthesia of the clinical test); with no
activation and no load the model's equilibrium is its stress-free reference at primary gaze,
so the test starts there. A force of 200 mN is applied at the nasal or temporal limbus, tangential to the
globe in the horizontal plane, in fixed spatial direction. The rotational stiffness is the
applied torque over the horizontal rotation it causes from the relaxed state, in N*mm/deg (the
unit the seed paper prints as "mN/deg"; physics.md 3.2).
"""
import time

import numpy as np

from ..integrators import NewtonSettings, StaticSolver

LIMBUS_RADIUS = 0.006  # m, corneal radius at the limbus (visible iris ~11.7 mm)


def limbus_point_and_direction(model, side):
    """Reference point on the limbus on the horizontal meridian and the force direction that
    turns the eye toward `side` ('nasal' or 'temporal')."""
    R = model.cfg["globe"]["radius"]
    nasal_sign = -1.0 if model.eye == "left" else 1.0  # nasal is -y for the left eye
    s = nasal_sign if side == "nasal" else -nasal_sign
    p = np.array([np.sqrt(R ** 2 - LIMBUS_RADIUS ** 2), s * LIMBUS_RADIUS, 0.0])
    # tangent in the horizontal plane, pointing toward `side`
    t = np.array([-p[1], p[0], 0.0]) / R
    if np.sign(t[1]) != s:
        t = -t
    return p, t


def run(model, side, force=0.2, steps=10, progress=None, writer=None):
    """Apply `force` (N) in `steps` load steps; returns the stiffness and the force-rotation curve.
    writer: an export.SeriesWriter receiving every load step (pseudo-time = load fraction)."""
    if side not in ("nasal", "temporal"):
        raise ValueError(f"side must be 'nasal' or 'temporal', got {side!r}")
    t0 = time.perf_counter()
    pb = model.problem
    solver = StaticSolver(pb, NewtonSettings(max_iterations=40))
    passive = {m: 0.0 for m in model.muscles}
    p, d = limbus_point_and_direction(model, side)
    load = pb.add_body_force(0, lambda t: force * d * min(max(t, 0.0), 1.0), point=p)
    curve = []
    try:
        with model.driven_by(lambda t: passive):  # the writer records these activations too
            s = pb.initial_state(t=0.0)
            for k in range(1, steps + 1):
                s = solver.solve(s, k / steps, steps=1)
                curve.append((force * k / steps, float(np.degrees(model.gaze(s)["fick_rad"][0]))))
                if writer is not None:
                    writer.write(s)
                if progress:
                    progress(k, steps)
    finally:
        pb.remove_body_force(load)
    arm = s.bodies[0].R @ (p - model.globe.centre)
    torque = np.cross(arm, force * d)[2]  # about z, N m
    rotation = curve[-1][1]
    return {
        "side": side,
        "force_N": force,
        "torque_Nmm": float(torque * 1e3),
        "rotation_deg": rotation,
        "stiffness_Nmm_per_deg": float(abs(torque * 1e3 / rotation)) if rotation else float("inf"),
        "final_gaze_deg": [float(v) for v in np.degrees(model.gaze(s)["fick_rad"])],
        "muscle_length_change_mm": {m: (L - model.path_length0[m]) * 1e3
                                    for m, L in model.muscle_lengths(s).items()},
        "force_rotation_curve": [{"force_N": f, "rotation_deg": r} for f, r in curve],
        "newton_iterations": sum(st.iterations for _, st in solver.history),
        "wall_time_s": time.perf_counter() - t0,
    }
