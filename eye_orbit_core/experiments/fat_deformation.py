"""Fat deformation: how much of the eye's rotation the intraconal fat behind the globe follows.

As in the MRI study the paper compares with (Schoemaker et al. 2006 IOVS 47:4819: gaze held at
several positions, fat displacement measured in the horizontal plane), the eye is held in
static equilibrium at several horizontal gaze positions (the planner's step activations), and
intraconal fat nodes near the horizontal plane, 1-5 mm and 15-22 mm behind the posterior
sclera, are followed. A point's rotation is the angle, about the globe centre, between its
reference and deformed position vectors: in 3D, and projected on the horizontal plane (2D, what
a single MRI slice shows). fraction = point rotation / eye rotation. Targets (physics.md 5):
0.37-0.53 (1-5 mm) and 0.07-0.18 (15-22 mm).
"""
import time

import numpy as np

from ..saccade import SaccadePlanner
from . import case_progress

BANDS_MM = {"1-5": (1.0, 5.0), "15-22": (15.0, 22.0)}
TARGETS = {"1-5": (0.37, 0.53), "15-22": (0.07, 0.18)}
PLANE_MM = 1.5      # |z| of the nodes followed (horizontal slice)
MIN_OFFSET_MM = 2.0  # distance from the optic axis: on the axis a point has no defined rotation


def fat_points(sim):
    """Indices and distance behind the sclera (mm) of the followed intraconal fat nodes."""
    m = sim.model
    mesh = m.mesh
    nodes = np.unique(mesh.tets[mesh.region_elements("intraconal_fat")])
    X = mesh.nodes[nodes] - m.globe.centre
    R = m.cfg["globe"]["radius"]
    behind = (np.linalg.norm(X, axis=1) - R) * 1e3  # mm from the globe surface, radially
    ok = (X[:, 0] < 0) & (np.abs(X[:, 2]) * 1e3 < PLANE_MM) & (np.abs(X[:, 1]) * 1e3 > MIN_OFFSET_MM)
    out = {}
    for band, (lo, hi) in BANDS_MM.items():
        sel = ok & (behind >= lo) & (behind <= hi)
        out[band] = (nodes[sel], behind[sel])
    return out


def rotation_angles(sim, state, nodes):
    """Signed rotation (rad) of nodes about the globe centre's reference position: 3D angle
    (signed by the z component of the rotation axis) and horizontal-plane angle."""
    m = sim.model
    u, _, _ = m.problem.node_fields(state, dynamic=False)
    X = m.mesh.nodes[nodes] - m.globe.centre
    x = X + u[nodes]
    cross = np.cross(X, x)
    ang3 = np.arctan2(np.linalg.norm(cross, axis=1), np.sum(X * x, axis=1)) * np.sign(cross[:, 2])
    ang2 = np.arctan2(x[:, 1], x[:, 0]) - np.arctan2(X[:, 1], X[:, 0])
    ang2 = (ang2 + np.pi) % (2 * np.pi) - np.pi
    return ang3, ang2


def run(sim, targets_deg=(-10.0, -5.0, 5.0, 10.0), progress=None, planner=None):
    """Static gaze positions (deg yaw, +left) -> fractions per band and point; progress(x, n):
    x of the n positions done, fractional within a position (its static solves)."""
    t0 = time.perf_counter()
    planner = planner or SaccadePlanner(sim)
    pts = fat_points(sim)
    rows, per_target = [], []
    for i, target in enumerate(targets_deg):
        direction = "left" if target > 0 else "right"
        planner.progress = case_progress(progress, i, len(targets_deg))
        acts = planner.step_activations(target, direction)
        state = planner.static_state(acts)
        eye = float(sim.model.gaze(state)["fick_rad"][0])
        entry = {"target_deg": target, "eye_rotation_rad": eye, "bands": {}}
        for band, (nodes, dist) in pts.items():
            a3, a2 = rotation_angles(sim, state, nodes)
            f3, f2 = a3 / eye, a2 / eye
            entry["bands"][band] = {"n_points": int(len(nodes)), "fraction_3d_mean": float(f3.mean()),
                                    "fraction_2d_mean": float(f2.mean()),
                                    "fraction_3d_std": float(f3.std()), "fraction_2d_std": float(f2.std())}
            for n, d, x3, x2 in zip(nodes, dist, f3, f2):
                rows.append({"node": int(n), "band_mm": band, "distance_mm": float(d), "eye_rotation_rad": eye,
                             "fraction_3d": float(x3), "fraction_2d": float(x2)})
        per_target.append(entry)
        if progress:
            progress(i + 1, len(targets_deg))
    summary = {}
    for band in BANDS_MM:
        f3 = np.array([r["fraction_3d"] for r in rows if r["band_mm"] == band])
        f2 = np.array([r["fraction_2d"] for r in rows if r["band_mm"] == band])
        lo, hi = TARGETS[band]
        summary[band] = {"fraction_3d_mean": float(f3.mean()), "fraction_2d_mean": float(f2.mean()),
                         "target": [lo, hi], "meets_target_3d": bool(lo <= f3.mean() <= hi),
                         "meets_target_2d": bool(lo <= f2.mean() <= hi)}
    return {"targets_deg": list(targets_deg), "gaze_positions": per_target, "bands": summary, "points": rows,
            "plane_mm": PLANE_MM, "static_solves": planner.static_solves,
            "wall_time_s": time.perf_counter() - t0}
