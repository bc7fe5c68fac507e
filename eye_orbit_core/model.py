"""The eye orbit model: an eye mesh + a parameter set -> an FE problem with muscles to drive.

Regions expected in the mesh: one per meshed muscle (the recti LR, MR, SR, IR), the
intraconal and extraconal fat, and contact layers (any region whose name ends in
"_contact"). Node sets: globe_surface (carried by the rigid globe), orbit_wall (fixed
bone), <muscle>_origin (fixed at the annulus of Zinn) and <muscle>_insertion.

With obliques=True the superior and inferior oblique join as muscle cables on the globe
(obliques.py, docs/obliques.md): same activation interface, tensions, lengths and section
points as the meshed muscles, their pretensions from the parameter set's `obliques` section.
"""
from contextlib import contextmanager

import numpy as np
from scipy.special import lambertw

from . import config as config_mod
from .assembly import Assembler, fibre_stretch
from .gaze import gaze
from .materials import hill_params, muscle as muscle_material, neo_hooke_from_E_nu
from .problem import Problem
from .rigid import RigidBody

MUSCLE_NAMES = ("LR", "MR", "SR", "IR", "SO", "IO")
OBLIQUE_NAMES = ("SO", "IO")  # cables on the globe in the six-muscle models


def muscles_in(mesh):
    """Muscle names present in a mesh, in the canonical order."""
    return [m for m in MUSCLE_NAMES if m in mesh.region_names]


def activation_to_wa(a, muscle_cfg):
    """Map a physiological activation a in [0, 1] to the law's w_a.

    identity: w_a = a (the seed set); hill: the kernel value is a itself, driving the Hill
    active term (materials.muscle), and w_a = 0. max_active_stress: w_a is the exact inverse of the
    law at the resting fibre length, P(1, w_a) - P(1, 0) = a * sigma_max, where
    P(1, w) = mu/2 [(1 - w0 + w) exp(alpha w) - (1 - w0)], so with c = 1 - w0 and
    y = c + 2 a sigma_max / mu: w_a = W(alpha y exp(alpha c)) / alpha - c (Lambert W).
    """
    a = float(a)
    if muscle_cfg["activation_mapping"] in ("identity", "hill"):
        return a
    mu, alpha, w0 = muscle_cfg["mu"], muscle_cfg["alpha"], muscle_cfg["w0"]
    c = 1.0 - w0
    y = c + 2.0 * a * muscle_cfg["max_active_stress"] / mu
    return float(np.real(lambertw(alpha * y * np.exp(alpha * c)))) / alpha - c


class EyeModel:
    MUSCLE_VOLUMETRIC = "nodal"  # averaged nodal volumes: the bent muscle bands do not lock
    SECTION_GAP = 2.5e-3  # m: where muscle tension is measured, from the globe surface (see __init__)

    def __init__(self, mesh, parameters, gravity=None, obliques=False):
        """mesh: eye Mesh; parameters: a validated config dict or a set name/path; obliques: add
        the SO and IO as muscle cables (needs the Hill mapping and the `obliques` section)."""
        self.cfg = config_mod.load(parameters) if isinstance(parameters, str) else parameters
        self.mesh = mesh
        self.meshed_muscles = muscles_in(mesh)
        if not self.meshed_muscles:
            raise ValueError("the mesh has no muscle regions")
        cable_names = [m for m in OBLIQUE_NAMES if obliques]
        if set(cable_names) & set(self.meshed_muscles):
            raise ValueError(f"the mesh already has regions {sorted(set(cable_names) & set(self.meshed_muscles))}: "
                             "meshed obliques cannot also be cables")
        self.muscles = [m for m in MUSCLE_NAMES if m in self.meshed_muscles or m in cable_names]
        # the lateral rectus inserts on the subject's left (+y) of a left eye
        lat = mesh.nodes[mesh.node_sets["LR_insertion"]].mean(axis=0)[1] if "LR" in self.muscles else 1.0
        self.eye = "left" if lat > 0 else "right"
        pre = dict(self.cfg["muscle"]["pretension"])
        if cable_names:
            if self.cfg["muscle"]["activation_mapping"] != "hill":
                raise ValueError(f"parameter set {self.cfg.get('parameter_set', '?')!r} has activation_mapping "
                                 f"{self.cfg['muscle']['activation_mapping']!r}, not hill: the oblique cables "
                                 "need the Hill active term (their F_max)")
            if "obliques" not in self.cfg:
                raise ValueError(f"parameter set {self.cfg.get('parameter_set', '?')!r} has no `obliques` section "
                                 "(obliques.pretension: {SO: ..., IO: ...}): a six-muscle model needs it")
            pre.update(self.cfg["obliques"]["pretension"])
        if set(pre) ^ set(self.muscles):
            raise ValueError(f"pretension is given for {sorted(pre)} but the model has muscles {self.muscles}")
        self.pretension = {m: float(pre[m]) for m in self.muscles}  # N, the rest's targets
        mc = self.cfg["muscle"]
        mats = {}
        self.muscle_materials = {}
        for m in self.meshed_muscles:
            mats[m] = muscle_material(mc["mu"], mc["alpha"], mc["beta"], mc["w0"], kappa=mc["kappa"],
                                      density=mc["density"], viscosity=mc["viscosity"],
                                      volumetric=self.MUSCLE_VOLUMETRIC, name=m, hill=hill_params(mc))
            self.muscle_materials[m] = mats[m]
        for region in mesh.region_names:
            if region in mats:
                continue
            if region.endswith("_fat"):
                t = self.cfg["fat"][region[:-4]]
            elif region.endswith("_contact"):
                t = self.cfg["contact"]
            else:
                raise ValueError(f"region {region!r} is neither a muscle, a fat nor a contact region")
            mats[region] = neo_hooke_from_E_nu(t["E"], t["nu"], density=t["density"], volumetric="nodal",
                                               viscosity=t["viscosity"], name=region)
        self.problem = Problem(mesh, mats, gravity=gravity,
                               mass_damping=self.cfg["dynamics"]["mass_damping"])
        fixed = [mesh.node_sets["orbit_wall"]] + [mesh.node_sets[f"{m}_origin"] for m in self.meshed_muscles]
        self.problem.fix(np.unique(np.concatenate(fixed)))
        g = self.cfg["globe"]
        self.globe = RigidBody.sphere("globe", mesh.node_sets["globe_surface"], g["radius"], g["density"])
        self.problem.add_rigid_body(self.globe)
        if g.get("retraction_stiffness", 0.0) > 0:  # along the primary line of sight (x) only
            self.problem.add_body_spring("globe", [g["retraction_stiffness"], 0.0, 0.0])
        self.activation = {m: 0.0 for m in self.muscles}  # physiological activation (or w_a for seed)
        self._schedule = None  # t -> {muscle: activation} inside driven_by(), else the held `activation`
        for m in self.meshed_muscles:
            self.problem.set_activation(m, lambda t, m=m: self.w_a(m, t))
        # the obliques: cables wrapping the globe sphere (its radius, as the recti's line of
        # action), the calibrated law with each muscle's F_max; a cable's activation is the
        # physiological one (the Hill mapping's w_a = a)
        self.cables = {}
        if cable_names:
            from .obliques import oblique_cables
            acts = {m: (lambda t, m=m: self.w_a(m, t)) for m in cable_names}
            self.cables = oblique_cables(self.eye, g["radius"], self.globe.centre, self.cfg, acts, cable_names)
            for c in self.cables.values():
                self.problem.add_body_element("globe", c)
        self.problem.finalize()
        # Muscle tension: the force the rest of the muscle exerts, across a section, on its part
        # wrapping the globe (reference nodes within SECTION_GAP of the globe surface). The
        # elements inside that part add nothing to the sum (each element's node forces sum to zero),
        # so the sum over its nodes of the muscle's own internal forces is the section force.
        self._muscle_asm = {m: Assembler(mesh, {m: mats[m]}) for m in self.meshed_muscles}
        r = np.linalg.norm(mesh.nodes - self.globe.centre, axis=1)
        self.path_length0 = self._reference_path_lengths()
        self._distal = {}
        for m in self.meshed_muscles:
            nodes = np.unique(self._muscle_asm[m].tets)
            self._distal[m] = nodes[r[nodes] < self.cfg["globe"]["radius"] + self.SECTION_GAP]

    def w_a(self, m, t=None, activations=None):
        """The law's w_a of muscle m: from the schedule at time t inside driven_by(), else from
        `activations` (default: the held ones)."""
        if self._schedule is not None and t is not None:
            a = self._schedule(t)[m]
        else:
            a = (self.activation if activations is None else activations)[m]
        return activation_to_wa(a, self.cfg["muscle"])

    @contextmanager
    def driven_by(self, schedule):
        """Within the block the FE problem takes its activations from schedule(t) -> {muscle: a}
        (e.g. a ramp along a static solve's pseudo-time) instead of the held ones; afterwards,
        also when the block fails, the model is as it was."""
        previous = self._schedule
        self._schedule = schedule
        try:
            yield self
        finally:
            self._schedule = previous

    def muscle_area(self, m):
        """Mean reference cross-section (m^2): muscle volume over its reference path length (a
        cable: its physiological cross-section F_max / sigma_max)."""
        if m in self.cables:
            return float(self.cables[m].law.area)
        return float(self._muscle_asm[m].V0.sum() / self.path_length0[m])

    def cable_spec(self):
        """What defines the cables (for model hashes): [] without cables."""
        return [c.describe() for c in self.cables.values()]

    def _reference_path_lengths(self):
        """Reference path lengths (m): the generator's origin-pulley-tangent-arc-insertion paths
        for the anatomical muscles; the origin-insertion distance for any other."""
        from . import anatomy
        known = [m for m in self.meshed_muscles if m in anatomy.MUSCLES]
        paths = anatomy.muscle_paths(eye=self.eye, muscles=known) if known else {}
        out = {}
        for m in self.muscles:
            if m in self.cables:
                out[m] = float(self.cables[m].reference_length)
            elif m in paths:
                out[m] = float(paths[m].length)
            else:
                o = self.mesh.nodes[self.mesh.node_sets[f"{m}_origin"]].mean(axis=0)
                i = self.mesh.nodes[self.mesh.node_sets[f"{m}_insertion"]].mean(axis=0)
                out[m] = float(np.linalg.norm(i - o))
        return out

    def muscle_lengths(self, state):
        """Current path length (m) of each muscle: reference length x volume-mean fibre stretch."""
        u, _, _ = self.problem.node_fields(state, dynamic=False)
        bs = state.bodies[0]
        return {m: (self.cables[m].length(bs.c, bs.R) if m in self.cables else self.path_length(m, u))
                for m in self.muscles}

    def path_length(self, m, u):
        """Path length (m) of muscle m for node displacements u (n, 3; only its nodes are read)."""
        asm = self._muscle_asm[m]
        stretch = fibre_stretch(u, asm.tets, asm.dN, asm.fibre)
        return float(self.path_length0[m] * np.sum(stretch * asm.V0) / asm.V0.sum())

    def section_points(self, state):
        """{muscle: current centroid of its globe-wrapping part}: where its tension acts."""
        u, _, _ = self.problem.node_fields(state, dynamic=False)
        out = {m: (self.mesh.nodes[n] + u[n]).mean(axis=0) for m, n in self._distal.items()}
        bs = state.bodies[0]
        out.update({m: c.line_of_action(bs.c, bs.R)[0] for m, c in self.cables.items()})  # where it leaves the globe
        return {m: out[m] for m in self.muscles}

    def set_activations(self, values):
        for m, a in values.items():
            if m not in self.activation:
                raise KeyError(f"unknown muscle {m!r}; muscles are {self.muscles}")
            self.activation[m] = float(a)

    # ------------------------------------------------------------------ outputs
    def muscle_forces(self, state, activations=None):
        """Force vector (N) each muscle pulls its globe-wrapping part with: its tension (elastic,
        active and rate-dependent stresses: force-velocity and viscosity; no inertia), at
        `activations` (default: the held ones)."""
        u, v, _ = self.problem.node_fields(state, dynamic=True)
        out = {}
        z = np.zeros_like(u)
        for m in self.muscles:
            if m in self.cables:
                out[m] = self._cable_force(m, state, activations)
                continue
            asm = self._muscle_asm[m]
            asm.activation[:] = self.w_a(m, activations=activations)
            f, _, _ = asm.assemble(u, v, z, want_K=False)
            out[m] = -f[self._distal[m]].sum(axis=0)
        return out

    def _cable_force(self, m, state, activations=None):
        """A cable's force on the globe (N): its tension (elastic, active, force-velocity at the
        globe's velocity) along its line of action."""
        c, bs = self.cables[m], state.bodies[0]
        d = self.problem.body_dof0[0]
        ell, g, _ = c.length_derivatives(bs.c, bs.R)
        T = c.law.tension(ell, float(g @ state.v[d:d + 6]), self.w_a(m, activations=activations))[0]
        return T * c.line_of_action(bs.c, bs.R)[1]

    def muscle_tensions(self, state, activations=None):
        return {m: float(np.linalg.norm(v)) for m, v in self.muscle_forces(state, activations).items()}

    def gaze(self, state):
        return gaze(state.bodies[0].R)

    def gaze_deg(self, state):
        return np.degrees(self.gaze(state)["fick_rad"])
