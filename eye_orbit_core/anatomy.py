"""The anatomy the eye-orbit mesh is built from: muscle table, orbit shape, layer thicknesses, and
each rectus muscle's path origin -> pulley -> tangent point on the globe -> arc -> insertion.

No meshing here: the path lengths of the model (eye_orbit_core.model) and the CAD construction
(eye_orbit_core.eye_mesher) both read this one description, so they cannot drift apart.

Orbit frame (REP-103, ros_interface.md "Frames and angles"): x forward along the primary line of
sight, y to the subject's left, z up, origin at the globe centre. Default eye: LEFT; the right eye is
the exact mirror image (y -> -y). Lengths in the parameter tables are millimetres; muscle_paths()
returns metres.
"""
import math

import numpy as np

# Muscle path points, RIGHT eye, frame x anterior, y superior, z lateral, metres.
# Source: reference_values.yaml geometry.muscle_path_points_eye_frame (mitkof6/upat_eye_model,
# UPAT_Eye_Model_Passive_Pulleys_v4.osim, after Iskander et al. 2018).
# Widths: reference_values.yaml geometry.eom_cadaver_dimensions.width_mm (Ridyard 2015), mm.
# "cone": the muscle is one of the cone muscles (intraconal / extraconal fat boundary).
# Add SO / IO rows here later; nothing downstream assumes four muscles.
MUSCLES = {
    "LR": {"origin": [-0.034, 0.0006, -0.013], "pulley": [-0.0102, 0.0003, 0.012],
           "insertion": [0.0065, 0.0, 0.0101], "width_mm": 6.7, "cone": True},
    "MR": {"origin": [-0.030, 0.0006, -0.017], "pulley": [-0.0053, 0.00014, -0.0146],
           "insertion": [0.0088, 0.0, -0.0096], "width_mm": 7.9, "cone": True},
    "SR": {"origin": [-0.0317, 0.0036, -0.016], "pulley": [-0.0092, 0.012, -0.002],
           "insertion": [0.0076, 0.0104, 0.0], "width_mm": 6.5, "cone": True},
    "IR": {"origin": [-0.0317, -0.0024, -0.016], "pulley": [-0.0042, -0.0128, -0.0042],
           "insertion": [0.00805, -0.0102, 0.0], "width_mm": 6.2, "cone": True},
}

# Orbit (bony cavity) as a loft of ellipses in planes x = const (left eye, mm):
# columns x, half-width (y), half-height (z), centre y, centre z. First row = anterior opening
# (rim plane), last row = apex (optic canal side). Scaled by the 'orbit_scale' parameter
# about the rim centre (only the half-axes, not the x stations).
ORBIT_SECTIONS_MM = [
    # x      a     b     cy     cz
    [11.0, 17.5, 20.0, 0.0, 0.0],
    [1.0, 17.5, 18.5, 0.0, 0.0],
    [-10.0, 16.5, 16.5, -1.0, 0.3],
    [-20.0, 12.5, 13.0, -6.0, 0.6],
    [-30.0, 8.5, 9.0, -11.5, 1.0],
    [-38.0, 5.0, 5.5, -16.0, 1.3],
    [-43.0, 2.5, 2.5, -19.0, 1.5],
]

# The shape of what is meshed; the same for every mesh preset (presets differ only in resolution).
DEFAULTS = {
    "globe_radius_mm": 12.0,
    "contact_thickness_mm": 0.75,     # globe_contact shell
    "muscle_thickness_mm": 2.0,       # float or {muscle: value}
    "muscle_widths_mm": None,         # None -> MUSCLES[...]["width_mm"]; or {muscle: value}
    "origin_width_fraction": 0.45,    # width at the origin / width at pulley and insertion
    "inner_corner_depth_mm": 0.4,     # from the tangent point on, the band section reaches into
                                      # the globe (its inner corners this deep); the contact shell
                                      # and the globe cut it, so its inner face there lies on the
                                      # shell, and it lifts off at a finite angle (no cusp)
    "insertion_length_mm": 2.0,       # arc length of the insertion footprint (muscle on the globe)
    "orbit_sections_mm": ORBIT_SECTIONS_MM,
    "orbit_scale": 1.0,
    "anterior_cone_radius_mm": 7.5,   # radius, in the rim plane, of the cone (apex at the globe
                                      # centre) that closes the opening between globe and rim
    "muscles": None,                  # None -> all of MUSCLES; or list of names
}


def parameters(**overrides):
    """DEFAULTS with overrides, checked, plus 'muscles' as a list and per-muscle 'thickness' and
    'width' (mm)."""
    for k in overrides:
        if k not in DEFAULTS:
            raise ValueError(f"unknown anatomy parameter {k!r}; known: {', '.join(sorted(DEFAULTS))}")
    p = dict(DEFAULTS, **overrides)
    names = list(MUSCLES) if p["muscles"] is None else list(p["muscles"])
    for n in names:
        if n not in MUSCLES:
            raise ValueError(f"unknown muscle {n!r}; known: {', '.join(MUSCLES)}")
    p["muscles"] = names
    th = p["muscle_thickness_mm"]
    p["thickness"] = {n: float(th[n] if isinstance(th, dict) else th) for n in names}
    w = p["muscle_widths_mm"] or {}
    p["width"] = {n: float(w.get(n, MUSCLES[n]["width_mm"])) for n in names}
    for key in ("globe_radius_mm", "contact_thickness_mm"):
        if not float(p[key]) > 0:
            raise ValueError(f"{key} must be > 0, got {p[key]}")
    return p


def to_orbit(v, eye):
    """Right-eye data frame (x ant, y sup, z lat) -> orbit frame of the requested eye."""
    x, y, z = (float(c) for c in v)
    if eye == "left":
        return np.array([x, z, y])
    if eye == "right":
        return np.array([x, -z, y])
    raise ValueError(f"eye must be 'left' or 'right', got {eye!r}")


def unit(v):
    return v / np.linalg.norm(v)


def anterior_cone_sin_cos(p):
    """sin, cos of the half-angle of the cone (apex at the globe centre) that closes the orbit's
    opening between globe and rim."""
    x_rim = float(np.asarray(p["orbit_sections_mm"], float)[0, 0])
    th = math.atan2(p["anterior_cone_radius_mm"], x_rim)
    return math.sin(th), math.cos(th)


class MusclePath:
    """Muscle path: origin O -> pulley P (straight), P -> T tangent to the sphere of radius r in
    the plane through the globe centre, P and the insertion, then the great-circle arc T -> I.
    Units as given (mm inside the mesher, m from muscle_paths())."""

    def __init__(self, O, P, I_dir, r):
        self.O, self.P, self.r = np.asarray(O, float), np.asarray(P, float), float(r)
        nP = np.linalg.norm(self.P)
        if nP <= r * 1.01:
            raise ValueError(f"pulley at {nP:.2f} from the globe centre is not outside the path radius {r:.2f}")
        self.e1 = self.P / nP
        self.m = unit(np.cross(self.P, I_dir))            # normal of the muscle plane
        self.e2 = np.cross(self.m, self.e1)
        self.phi_I = math.atan2(float(I_dir @ self.e2), float(I_dir @ self.e1))
        self.beta = math.acos(r / nP)
        if self.phi_I <= self.beta:
            raise ValueError("insertion lies before the tangent point: no arc of contact")
        self.T = self.at_angle(self.beta)
        self.I = self.at_angle(self.phi_I)
        self.L1 = float(np.linalg.norm(self.P - self.O))
        self.L2 = float(np.linalg.norm(self.T - self.P))
        self.L3 = r * (self.phi_I - self.beta)
        self.length = self.L1 + self.L2 + self.L3
        self.t1 = (self.P - self.O) / self.L1
        self.t2 = (self.T - self.P) / self.L2

    def at_angle(self, phi):
        return self.r * (math.cos(phi) * self.e1 + math.sin(phi) * self.e2)

    def tangent_at_angle(self, phi):
        return -math.sin(phi) * self.e1 + math.cos(phi) * self.e2

    def tangents(self, pts):
        """Unit path tangent at the point of the path nearest to each of pts (n, 3)."""
        pts = np.atleast_2d(pts)
        best_d = np.full(len(pts), np.inf)
        tang = np.zeros_like(pts)
        for A, t, L in ((self.O, self.t1, self.L1), (self.P, self.t2, self.L2)):
            s = np.clip((pts - A) @ t, 0.0, L)
            d = np.linalg.norm(pts - (A + s[:, None] * t), axis=1)
            sel = d < best_d
            best_d[sel], tang[sel] = d[sel], t
        u, v = pts @ self.e1, pts @ self.e2
        phi = np.clip(np.arctan2(v, u), self.beta, self.phi_I)
        q = self.r * (np.cos(phi)[:, None] * self.e1 + np.sin(phi)[:, None] * self.e2)
        d = np.linalg.norm(pts - q, axis=1)
        sel = d < best_d
        tang[sel] = -np.sin(phi[sel])[:, None] * self.e1 + np.cos(phi[sel])[:, None] * self.e2
        return tang

    def polyline(self, n_arc=20):
        """Points along the path (for plots, markers and the cone test)."""
        phis = np.linspace(self.beta, self.phi_I, n_arc)
        return np.vstack([self.O, self.P] + [self.at_angle(f) for f in phis])


def paths(p, eye="left", centreline=False, scale=1e-3):
    """{muscle: MusclePath} for parameters p (from parameters()), in metres (scale 1e-3) or in
    millimetres (scale 1, the mesher's CAD). centreline=False: the line of action on the globe
    (radius R); True: the band's centre line (radius R + contact thickness + half the band
    thickness), along which the mesher lofts the band."""
    R = p["globe_radius_mm"]
    out = {}
    for n in p["muscles"]:
        d = MUSCLES[n]
        O, P, I = (to_orbit(d[k], eye) * 1e3 for k in ("origin", "pulley", "insertion"))
        r = R + p["contact_thickness_mm"] + 0.5 * p["thickness"][n] if centreline else R
        out[n] = MusclePath(O * scale, P * scale, unit(I), r * scale)
    return out


def muscle_paths(eye="left", centreline=False, **overrides):
    """{muscle: MusclePath} in METRES (see paths()) for the anatomy DEFAULTS with overrides."""
    return paths(parameters(**overrides), eye, centreline)
