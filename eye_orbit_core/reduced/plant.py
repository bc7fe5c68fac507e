"""The reduced eye behind ``Simulation(backend="rom")``: a trained ReducedModel on its FE
EyeModel, and what the simulation reads of a state (muscle forces, path lengths, the points
the tensions act at, the full field), computed from the reduced state without a full
assembly. Also the trained envelope (where the model's error bound was measured) and the
tensions no FE gives.
"""
import hashlib
from importlib import resources
from pathlib import Path

import numpy as np

from ..integrators import ConvergenceError, StaticSolver
from .integrator import REALTIME_NEWTON, ReducedGeneralizedAlpha, SecantSolver
from .outputs import region_elements
from .reduced_model import ReducedModel
from .reduced_problem import Lift

ROM_DIR = resources.files("eye_orbit_core") / "data" / "rom"
ENVELOPE_MARGIN = 0.1  # of a trained range, on either side, before a state counts as outside it
# A meshed muscle's tension above this many times its maximal active force (max_active_stress x
# its mean cross-section, 1.2-1.5 N for the calibrated recti) is no FE tension: the FE's stay
# below 0.8 N in every validated movement (docs/validation.md), while a reduced state can put
# tens of newtons on the few elements across the section inside the trained envelope (docs/rom.md)
TENSION_LIMIT = 2.0


def shipped_path(model_name):
    """The reduced model shipped for a model preset (FileNotFoundError naming the fix if none)."""
    path = Path(str(ROM_DIR / f"{model_name}.npz"))
    if not path.is_file():
        raise FileNotFoundError(f"no reduced model is shipped for model {model_name!r} ({path}); "
                                f"train one with `eye-orbit rom train --model {model_name} --out FILE` "
                                "and pass it as rom=FILE, or use backend fe")
    return path


def file_sha256(path):
    """Hex SHA-256 of a file (what a bag records of the reduced model it ran on)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


class ReducedStaticSolver(StaticSolver):
    """StaticSolver on a ReducedProblem: dense solver with secant updates (used when the settings
    reuse the tangent: a reduced tangent costs several residuals, its factorization nothing);
    prescribed values are constants of u_rest, so there is nothing to predict.

    exact_tangent: the full tangent (the groups' volume Hessians too), or False: the stepper's
    tangent without them first, a quarter of the cost per tangent and as many iterations at the
    planner's tolerances (docs/rom.md), and the full tangent only where that fails."""

    def __init__(self, reduced_problem, settings=None, max_cuts=6, exact_tangent=True):
        super().__init__(reduced_problem, settings, max_cuts)
        # a kept inverse per tangent (with the volume Hessians: True), so one is never reused for the other
        self.solvers = {v: SecantSolver(self.settings.shift_indefinite) for v in (False, True)}
        self.solver = self.solvers[True]
        self.exact_tangent = exact_tangent

    def _predict(self, trial, t):
        pass

    def solve(self, state, t_end=None, steps=1):
        """The static solve with the full tangent: the stepper leaves the volume Hessians out
        (the mass dominates its tangent), but without them the static Newton converges only
        linearly (a 25 deg hold of coarse6 at 40 modes stalled at 8e-8 against a tolerance of
        1.7e-9 after 40 iterations; with them it converges). Without exact_tangent the cheap
        tangent is tried first."""
        if not self.exact_tangent:
            try:
                return self._solve_with(False, state, t_end, steps)
            except ConvergenceError:
                pass
        return self._solve_with(True, state, t_end, steps)

    def _solve_with(self, volume_hessian, state, t_end, steps):
        pb = self.problem
        self.solver = self.solvers[volume_hessian]
        kept, pb.volume_hessian = pb.volume_hessian, volume_hessian
        try:
            return super().solve(state, t_end, steps)
        finally:
            pb.volume_hessian = kept


class ReducedEye:
    """A ReducedModel serving one eye of an EyeModel whose FE model hash is `model_hash` (the
    trained eye's model, or its mirror image for the other eye)."""

    def __init__(self, model, rom, model_hash):
        if not isinstance(rom, ReducedModel):
            path = Path(rom)
            if not path.is_file():
                raise ValueError(f"reduced model file {path} does not exist")
            self.file, self.sha256 = str(path), file_sha256(path)
            rom = ReducedModel.load(path)
        else:
            self.file, self.sha256 = None, None
        eye = rom.check(model_hash)
        if eye != rom.metadata.get("trained_eye", "left"):
            rom = rom.mirrored(model.problem)
        self.rom, self.model = rom, model
        self.problem = rp = rom.problem_for(model.problem)
        # the tangent without the groups' volume Hessians: the same residual and states, a third
        # of the tangent's cost, the same Newton iterations on the eye (docs/rom.md, online cost)
        rp.volume_hessian = False
        pb = model.problem
        # tensions from the trained section weights where the file has them, else exact; the
        # oblique cables act on the globe body, which the reduced state holds exactly: their
        # tension, length and line of action are the FE's functions of the body's pose and velocity
        meshed = list(model.meshed_muscles)
        self.section = {m: rom.section_for(rp, m, region_elements(pb, m), model._distal[m]) for m in meshed}
        self.stretch = {m: rom.stretch_for(rp, m) for m in meshed if m in rom.stretch}
        # muscles without trained stretch weights: their exact length from their own nodes
        self._length_lift = {m: Lift(pb, rp.Vn, rp.u_rest, np.unique(model._muscle_asm[m].tets))
                             for m in meshed if m not in self.stretch}
        self._distal = Lift(pb, rp.Vn, rp.u_rest, np.concatenate([model._distal[m] for m in meshed]))
        self._distal_split = np.cumsum([len(model._distal[m]) for m in meshed])[:-1]
        self._meshed = meshed
        stress = model.cfg["muscle"].get("max_active_stress") \
            if model.cfg["muscle"]["activation_mapping"] != "identity" else None
        self.tension_limit = {m: TENSION_LIMIT * stress * model.muscle_area(m) for m in meshed} if stress else {}
        self._tensions = (None, None, {})  # (state key, activations, {muscle: N}) of the last muscle_forces
        # at the held activations
        env = rom.metadata.get("envelope") or {}
        self.envelope = {k: np.asarray(v, float) for k, v in env.items() if k in ("q_min", "q_max")}
        self.activation_range = {k: env[k] for k in ("activation_min", "activation_max") if k in env}

    # ------------------------------------------------------------------ solvers and states
    def rest_activations(self):
        acts = self.rom.metadata.get("rest_activations")
        return None if acts is None else {m: float(acts[m]) for m in self.model.muscles}

    def rest_state(self):
        return self.rom.rest_state()

    def integrator(self, rho_inf, newton, max_cuts):
        """Generalized-alpha on the reduced system; newton None: REALTIME_NEWTON."""
        return ReducedGeneralizedAlpha(self.problem, rho_inf, newton or REALTIME_NEWTON, max_cuts=max_cuts)

    def static_solver(self, settings=None, max_cuts=6, exact_tangent=True):
        return ReducedStaticSolver(self.problem, settings, max_cuts, exact_tangent)

    def full_state(self, state):
        return self.problem.lift(state)

    # ------------------------------------------------------------------ outputs
    def muscle_forces(self, state, activations=None):
        m = self.model
        out = {k: -self.section[k](state, m.w_a(k, activations=activations)) for k in self._meshed}
        if activations is None:  # the held activations: what the node publishes, checked by tension_warnings
            self._tensions = (_state_key(state), dict(m.activation),
                              {k: float(np.linalg.norm(out[k])) for k in self._meshed})
        if m.cables:
            bs, d = state.bodies[0], self.problem.body_dof0[0]
            for k, c in m.cables.items():
                ell, g, _ = c.length_derivatives(bs.c, bs.R)
                T = c.law.tension(ell, float(g @ state.v[d:d + 6]), m.w_a(k, activations=activations))[0]
                out[k] = T * c.line_of_action(bs.c, bs.R)[1]
        return {k: out[k] for k in m.muscles}

    def muscle_lengths(self, state):
        m = self.model
        out = {}
        for k in m.muscles:
            if k in m.cables:
                out[k] = float(m.cables[k].length(state.bodies[0].c, state.bodies[0].R))
            elif k in self.stretch:
                out[k] = float(m.path_length0[k] * self.stretch[k](state))
            else:
                lift = self._length_lift[k]
                u = np.zeros((m.mesh.n_nodes, 3))
                u[lift.nodes] = lift(state, dynamic=False)[0]
                out[k] = m.path_length(k, u)
        return out

    def section_points(self, state):
        """{muscle: current centroid of its globe-wrapping part} (where its tension acts)."""
        u, _ = self._distal(state, dynamic=False)
        x = self.model.mesh.nodes[self._distal.nodes] + u
        out = {k: p.mean(axis=0) for k, p in zip(self._meshed, np.split(x, self._distal_split))}
        bs = state.bodies[0]
        out.update({k: c.line_of_action(bs.c, bs.R)[0] for k, c in self.model.cables.items()})
        return {k: out[k] for k in self.model.muscles}

    # ------------------------------------------------------------------ envelope
    def envelope_warnings(self, state, activations):
        """What about this state lies outside what training saw (by more than ENVELOPE_MARGIN of
        each trained range): reduced coordinates and activations. Empty inside."""
        out = []
        if self.envelope:
            lo, hi = self.envelope["q_min"], self.envelope["q_max"]
            pad = ENVELOPE_MARGIN * np.maximum(hi - lo, 1e-12)
            bad = np.flatnonzero((state.q < lo - pad) | (state.q > hi + pad))
            if len(bad):
                k = bad[np.argmax(np.maximum(lo[bad] - state.q[bad], state.q[bad] - hi[bad]) / pad[bad])]
                out.append(f"{len(bad)} of {len(lo)} reduced coordinates outside the trained range "
                           f"(mode {k}: {state.q[k]:.3g}, trained [{lo[k]:.3g}, {hi[k]:.3g}])")
        if self.activation_range:
            amin, amax = self.activation_range["activation_min"], self.activation_range["activation_max"]
            for k, a in activations.items():
                if k in amin and not amin[k] - ENVELOPE_MARGIN * (amax[k] - amin[k]) - 1e-9 <= a <= \
                        amax[k] + ENVELOPE_MARGIN * (amax[k] - amin[k]) + 1e-9:
                    out.append(f"activation of {k} {a:.3f} outside the trained [{amin[k]:.3f}, {amax[k]:.3f}]")
        return out

    def tension_warnings(self, state, activations):
        """The tensions above TENSION_LIMIT, where the last muscle_forces were of this state at
        these held activations (the published ones: the node's outputs); else empty. Inside the
        envelope too a reduced state can be far from the FE's across a muscle's section."""
        key, held, tensions = self._tensions
        if not tensions or activations != held or key != _state_key(state):
            return []
        return [f"{k} tension {T:.3g} N above {TENSION_LIMIT:g}x its maximal active force "
                f"({self.tension_limit[k] / TENSION_LIMIT:.3g} N): no FE tension, the reduced state's strain "
                "across the section is not the FE's"
                for k, T in tensions.items() if k in self.tension_limit and not T <= self.tension_limit[k]]


def _state_key(state):
    """What a reduced state's outputs depend on, as bytes: time, coordinates, body poses, velocities."""
    return b"".join([np.float64(state.t).tobytes(), state.q.tobytes(), state.v.tobytes()]
                    + [b.R.tobytes() + b.c.tobytes() for b in state.bodies])
