"""A running eye: model + resting equilibrium + implicit time stepping + the outputs a
controller or eye head reads. What the ROS node, replay and the saccade experiments share,
so that they step the same physics the same way (bit-for-bit, for replay).

Two backends step the same model: "fe", the finite-element model itself (the reference), and
"rom", a reduced model trained from it (reduced/plant.py: projection + hyper-reduction, the
real-time one). Both offer the same methods and outputs.

The resting equilibrium (equilibrium.solve: a Levenberg-Marquardt search over activations, ~30 s on
the coarse mesh, minutes on the paper mesh) is cached on disk, keyed by a hash of the mesh,
the parameter set and the eye; a cached rest is re-checked by one static solve. A reduced
model carries the resting activations it was trained at and finds its own rest from them.

Activation dynamics (activation.py) are an option of the running eye, not of the FE model: with
them on, set_activations sets each muscle's neural drive (excitation) and the activation that
drives the muscle law follows it by first-order dynamics within each step; without them (the
default) the command is the activation itself. Neither the model hash nor the rest depends on it.
"""
import hashlib
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from . import config as config_mod
from . import equilibrium, mesh_io, units
from .activation import ActivationDynamics
from .gaze import fick_angles, line_of_sight
from .integrators import ConvergenceError, GeneralizedAlpha, NewtonSettings, StaticSolver
from .model import EyeModel
from .rigid import log_so3, quaternion

__all__ = ["Simulation", "StepReport", "ConvergenceError", "model_spec", "cache_dir", "model_hash", "load_mesh",
           "PRESETS", "build_model"]

# Model presets: a shipped mesh, with or without the oblique cables (docs/obliques.md). The
# four-recti presets are the meshes themselves (their model hash is that of the mesh alone).
PRESETS = {"coarse": {"mesh": "coarse", "obliques": False}, "paper": {"mesh": "paper", "obliques": False},
           "coarse6": {"mesh": "coarse", "obliques": True}, "paper6": {"mesh": "paper", "obliques": True}}


def cache_dir():
    """Where resting equilibria are kept: $EYE_ORBIT_CACHE, else ~/.cache/eye_orbit."""
    return Path(os.environ.get("EYE_ORBIT_CACHE", Path.home() / ".cache" / "eye_orbit"))


def model_spec(model):
    """A model name (a preset: 'coarse', 'paper', 'coarse6', 'paper6') or a model YAML path ->
    dict(name, mesh, obliques, dt or None).

    A model YAML holds `mesh:` (a mesh preset or an .npz path, relative to the YAML) and optionally
    `obliques:` (true: add the SO and IO cables) and `dt:` (a quantity such as '0.5 ms')
    overriding the parameter set's time step."""
    if model in PRESETS:
        return {"name": model, **PRESETS[model], "dt": None}
    path = Path(model)
    if not path.is_file():
        raise ValueError(f"model {model!r} is neither a preset ({', '.join(PRESETS)}) nor a model YAML file")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise ValueError(f"model file {path}: not valid YAML ({e})") from None
    if not isinstance(data, dict) or "mesh" not in data:
        raise ValueError(f"model file {path}: needs a `mesh:` entry (a preset or an .npz path)")
    unknown = set(data) - {"mesh", "dt", "obliques"}
    if unknown:
        raise ValueError(f"model file {path}: unknown key(s) {', '.join(sorted(unknown))}; allowed: mesh, obliques, dt")
    obliques = data.get("obliques", False)
    if not isinstance(obliques, bool):
        raise ValueError(f"model file {path}: obliques must be true or false, got {obliques!r}")
    mesh = str(data["mesh"])
    if mesh not in mesh_io.SHIPPED:
        mesh = str((path.parent / mesh).resolve())
        if not Path(mesh).is_file():
            raise ValueError(f"model file {path}: mesh file {mesh} does not exist")
    dt = None
    if "dt" in data:
        try:
            dt = units.parse(data["dt"], "time")
        except ValueError as e:
            raise ValueError(f"model file {path}: dt: {e}") from None
        if not 1e-5 <= dt <= 1e-2:
            raise ValueError(f"model file {path}: dt {dt} s is outside [1e-5, 1e-2] s")
    return {"name": str(model), "mesh": mesh, "obliques": obliques, "dt": dt}


def load_mesh(mesh, eye):
    """The mesh of a model spec's `mesh` entry (a preset or an .npz path) for one eye."""
    if mesh in mesh_io.SHIPPED:
        return mesh_io.load(mesh, eye=eye)
    m = mesh_io.load_npz(mesh)
    return mesh_io.mirror(m) if eye == "right" else m


def build_model(model, parameter_set, eye="left"):
    """(spec, mesh, EyeModel) of a model name or YAML (model_spec) and a parameter set (a name,
    a path or a validated config dict), for one eye."""
    spec = model_spec(model)
    mesh = load_mesh(spec["mesh"], eye)
    return spec, mesh, EyeModel(mesh, parameter_set, obliques=spec["obliques"])


def model_hash(mesh, cfg, eye, cables=None):
    """What a cached rest or a reduced model is valid for: the mesh, the parameters, the eye and
    the cables (EyeModel.cable_spec()). A model without cables does not read the parameter set's
    `obliques` section, so it is left out of its hash (the four-recti hashes predate it). The
    activation dynamics' time constants are always left out: they filter the input, the FE model
    (and so its rest and a reduced model trained from it) is the same with or without them."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.nodes).tobytes())
    h.update(np.ascontiguousarray(mesh.tets).tobytes())
    drop = {"activation_dynamics"} | (set() if cables else {"obliques"})
    used = {k: v for k, v in cfg.items() if k not in drop}
    h.update(json.dumps(used, sort_keys=True, default=str).encode())
    h.update(eye.encode())
    if cables:
        h.update(json.dumps(cables, sort_keys=True).encode())
    return h.hexdigest()[:16]


@dataclass
class StepReport:
    """What one call of Simulation.step did."""
    iterations: int      # Newton iterations, all sub-steps
    substeps: int        # 1 unless the step had to be cut
    residual: float      # final residual norm of the last sub-step (N)
    wall_time: float     # s


class FEEye:
    """The FE backend: what Simulation reads of a state, from the EyeModel itself."""

    def __init__(self, model):
        self.model, self.problem = model, model.problem

    def integrator(self, rho_inf, newton, max_cuts):
        return GeneralizedAlpha(self.problem, rho_inf, newton, max_cuts=max_cuts)

    def static_solver(self, settings=None, max_cuts=6, exact_tangent=True):
        return StaticSolver(self.problem, settings, max_cuts)  # the FE tangent is always exact

    def full_state(self, state):
        return state

    def muscle_forces(self, state, activations=None):
        return self.model.muscle_forces(state, activations)

    def muscle_lengths(self, state):
        return self.model.muscle_lengths(state)

    def section_points(self, state):
        return self.model.section_points(state)

    def envelope_warnings(self, state, activations):
        return []


BACKENDS = ("fe", "rom")


class Simulation:
    """One eye, stepped in time with generalized-alpha from its resting equilibrium, on the FE
    model (backend "fe") or on a reduced model trained from it (backend "rom"; rom: a
    ReducedModel file, default the one shipped for the model, or a ReducedModel).

    activation_dynamics: None or False (default): the command is the activation (direct input,
    as the paper's w_a); True: the command is the neural drive, filtered with the parameter
    set's `activation_dynamics` time constants; a mapping {tau_activation, tau_deactivation}
    (s) or an ActivationDynamics: with those time constants."""

    MAX_TURN_PER_STEP = 0.2  # rad: 11 deg in one step, 11,000 deg/s at dt = 1 ms

    def __init__(self, model="coarse", parameter_set="calibrated", eye="left", dt=None, rho_inf=None,
                 use_cache=True, progress=None, newton=None, max_cuts=4, backend="fe", rom=None,
                 activation_dynamics=None):
        if eye not in ("left", "right"):
            raise ValueError(f"eye must be 'left' or 'right', got {eye!r}")
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
        spec = model_spec(model)
        self.model_name = spec["name"]
        if isinstance(parameter_set, dict):  # a validated config (experiments' variations)
            self.cfg = parameter_set
            self.parameter_set = str(parameter_set.get("parameter_set", "custom"))
        else:
            self.parameter_set = parameter_set
            self.cfg = config_mod.load(parameter_set)
        self.eye = eye
        mesh = load_mesh(spec["mesh"], eye)
        self.model = EyeModel(mesh, self.cfg, obliques=spec["obliques"])
        self.muscles = list(self.model.muscles)
        self.dt = float(dt if dt is not None else spec["dt"] if spec["dt"] is not None
                        else self.cfg["dynamics"]["dt"])
        if not 1e-5 <= self.dt <= 1e-2:
            raise ValueError(f"dt {self.dt} s is outside [1e-5, 1e-2] s")
        self.rho_inf = float(self.cfg["dynamics"]["rho_inf"] if rho_inf is None else rho_inf)
        self.model_hash = model_hash(mesh, self.cfg, eye, self.model.cable_spec())
        self.activation_dynamics = self._activation_dynamics(activation_dynamics)
        self.backend = backend
        if backend == "rom":
            from .reduced.plant import ReducedEye, shipped_path
            self._eye = ReducedEye(self.model, shipped_path(self.model_name) if rom is None else rom,
                                   self.model_hash)
            self.rom = self._eye.rom
            acts = self._eye.rest_activations()
            if acts is None:  # a model file without them: the FE's (cached) rest
                acts = self._resting(use_cache, progress)[0]
            self.rest_activations = acts
            self.model.set_activations(acts)
            # q = 0 is the FE's rest: made the reduced model's exact equilibrium at these activations
            self._eye.problem.set_rest_equilibrium(self._eye.rest_state())
            self._rest_state = self._eye.rest_state()
        else:
            self._eye, self.rom = FEEye(self.model), None
            self.rest_activations, self._rest_state = self._resting(use_cache, progress)
        # modified Newton; refactor only when an iteration reduces the residual by less than
        # half: the tangents of bursting muscles are indefinite and factored shifted, whose
        # fresh factorizations converge linearly anyway (a 14 deg pulse and slide on the coarse
        # mesh: 242 factorizations in 120 steps instead of 557 at 0.25, 27 % less wall time)
        # a step whose Newton solve fails is halved, at most max_cuts times in a row (4: 1/16 of
        # dt, what a real-time node can afford; offline experiments allow more, experiments.MAX_CUTS)
        self.max_cuts = int(max_cuts)
        # (the reduced model's own default, REALTIME_NEWTON, when newton is None and backend is rom)
        self._newton = newton or (None if backend == "rom" else NewtonSettings(
            reuse_tangent=True, reuse_ratio=0.5, rtol=1e-7, shift_indefinite=True, max_iterations=40))
        self.reset()

    # ------------------------------------------------------------------ set-up
    def _activation_dynamics(self, option):
        """The Simulation's activation_dynamics argument -> an ActivationDynamics or None (off)."""
        if option is None or option is False:
            return None
        if option is True:
            entry = self.cfg.get("activation_dynamics")
            if entry is None:
                raise ValueError(f"activation_dynamics is on but parameter set {self.parameter_set!r} has no "
                                 "activation_dynamics time constants (it drives the activation directly)")
            return ActivationDynamics.from_mapping(entry)
        if isinstance(option, ActivationDynamics):
            return option
        if isinstance(option, dict):
            return ActivationDynamics.from_mapping(option)
        raise ValueError(f"activation_dynamics must be None, False, True, a mapping of tau_activation and "
                         f"tau_deactivation (s) or an ActivationDynamics; got {option!r}")

    def _resting(self, use_cache, progress):
        path = cache_dir() / f"rest-{self.model_hash}.npz"
        m = self.model
        if use_cache and path.is_file():
            try:
                d = np.load(path)
                acts = {k: float(v) for k, v in zip(self.muscles, d["activations"])}
                s = m.problem.initial_state(0.0)
                s.u[:] = d["u"]
                s.bodies[0].c, s.bodies[0].R = d["c"].copy(), d["R"].copy()
                with m.driven_by(lambda t: acts):  # re-check: one Newton solve
                    s = StaticSolver(m.problem).solve(s, 0.0, steps=1)
                m.set_activations(acts)
                return acts, s
            except (OSError, KeyError, ValueError, ConvergenceError):
                pass  # a stale or broken cache entry: recompute
        rest = equilibrium.solve(m, progress=progress)
        acts, s = rest.activations, rest.state
        m.set_activations(acts)
        if use_cache:
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                tmp = path.with_suffix(".tmp.npz")
                np.savez(tmp, activations=[acts[k] for k in self.muscles], u=s.u, c=s.bodies[0].c,
                         R=s.bodies[0].R)
                os.replace(tmp, path)
            except OSError:
                pass  # no writable cache: only the next start is slower
        return acts, s

    # ------------------------------------------------------------------ running
    def reset(self):
        """Back to the resting equilibrium, holding the resting activations, at t = 0, with a
        fresh integrator (no factorization kept), so a reset run repeats a fresh one exactly."""
        self.integrator = self._eye.integrator(self.rho_inf, self._newton, self.max_cuts)
        self.state = self._rest_state.copy()
        self.state.t = 0.0
        self.state.v[:] = 0.0
        self.state.vdot[:] = 0.0
        self.state.a[:] = 0.0
        self.model.set_activations(self.rest_activations)
        # with activation dynamics: the neural drive held, at rest equal to the activation
        self._excitation = dict(self.rest_activations) if self.activation_dynamics else None
        self._lengths = self._eye.muscle_lengths(self.state)
        self._length_rates = {k: 0.0 for k in self.muscles}

    def use_rest(self, activations, state):
        """Replace the resting equilibrium (one solved outside, e.g. for other pretensions) and
        reset to it. model_hash and cfg stay those the simulation was built with."""
        missing = set(self.muscles) - set(activations)
        if missing:
            raise KeyError(f"resting activations missing for {sorted(missing)}")
        self.rest_activations = {m: float(activations[m]) for m in self.muscles}
        self._rest_state = state.copy()
        self.reset()

    @property
    def t(self):
        return self.state.t

    def _coordinates(self, state):
        return state.q if self.backend == "rom" else state.u

    @property
    def coordinates(self):
        """The stepped coordinates of the current state: the FE's displacements (n, 3), or the
        reduced model's q."""
        return self._coordinates(self.state)

    @property
    def problem(self):
        """What is stepped: the FE Problem, or the ReducedProblem of backend "rom"."""
        return self._eye.problem

    def static_solver(self, settings=None, max_cuts=6, exact_tangent=True):
        """A static solver (StaticSolver's interface) on the stepped problem. exact_tangent=False:
        on the reduced model, the tangent without the groups' volume Hessians first (a quarter of
        the cost), the exact one only where that does not converge; the FE ignores it."""
        return self._eye.static_solver(settings, max_cuts, exact_tangent)

    def full_state(self, state=None):
        """The FE State of `state` (default: the current one), lifted from a reduced one."""
        return self._eye.full_state(self.state if state is None else state)

    def envelope_warnings(self):
        """Why the current state lies outside what the reduced model was trained on (empty
        inside the envelope, and always for the FE backend): its error bound no longer holds."""
        return self._eye.envelope_warnings(self.state, self.model.activation)

    def tension_warnings(self):
        """The tensions of the last outputs() that no FE gives (above twice the muscle's maximal
        active force: the reduced backend, docs/rom.md); empty otherwise and for the FE backend."""
        check = getattr(self._eye, "tension_warnings", None)
        return check(self.state, self.model.activation) if check is not None else []

    @property
    def rest_state(self):
        """A copy of the resting equilibrium (static: no velocities)."""
        return self._rest_state.copy()

    def snapshot(self):
        """What restore() needs to continue from here: the state, the muscle lengths the next
        length rates are taken from and, with activation dynamics, the activations and the
        excitations (None without: the commands are then not part of the snapshot)."""
        acts = (dict(self.model.activation), dict(self._excitation)) if self.activation_dynamics else None
        return self.state.copy(), dict(self._lengths), acts

    def restore(self, snap):
        """Continue from a snapshot, with a fresh integrator (as after reset). Without activation
        dynamics the held activations are the resting ones, as after reset; with them the
        snapshot's activations and excitations are restored (they are part of the state)."""
        self.reset()
        self.state = snap[0].copy()
        self._lengths = dict(snap[1])
        acts = snap[2] if len(snap) > 2 else None
        if self.activation_dynamics and acts is not None:
            self.model.set_activations(acts[0])
            self._excitation = dict(acts[1])

    @property
    def activations(self):
        """The activation of each muscle (what drives the muscle law now)."""
        return dict(self.model.activation)

    @property
    def excitations(self):
        """The command held: the neural drive with activation dynamics, else the activation."""
        return dict(self._excitation if self.activation_dynamics else self.model.activation)

    def set_activations(self, values):
        """values: {muscle: a} (any subset) or a sequence in `muscles` order; a in [0, 1]. With
        activation dynamics these are the excitations (neural drive): the activations follow
        them from the next step on."""
        if not isinstance(values, dict):
            values = list(values)
            if len(values) != len(self.muscles):
                raise ValueError(f"{len(values)} activations for {len(self.muscles)} muscles {self.muscles}")
            values = dict(zip(self.muscles, values))
        for k, a in values.items():
            if k not in self.muscles:
                raise KeyError(f"unknown muscle {k!r}; muscles are {self.muscles}")
            if not np.isfinite(a) or not 0.0 <= a <= 1.0:
                raise ValueError(f"activation of {k} must be finite and in [0, 1], got {a}")
        if self.activation_dynamics:
            self._excitation.update({k: float(a) for k, a in values.items()})
        else:
            self.model.set_activations(values)

    def step(self, h=None):
        """Advance by h (default dt) holding the current commands. With activation dynamics the
        muscle law sees the exact activation a(t) of the held excitation at every time the
        integrator evaluates it (activation.py), and the activations at the step's end are
        kept. On ConvergenceError the state (activations included) is left as it was (the
        integrator already tried halving the step)."""
        h = self.dt if h is None else float(h)
        t0 = time.perf_counter()
        if self.activation_dynamics:
            steps = {k: self.activation_dynamics.step(self.state.t, self.model.activation[k], self._excitation[k])
                     for k in self.muscles}
            with self.model.driven_by(lambda t: {k: s.at(t) for k, s in steps.items()}):
                new = self.integrator.advance(self.state, h)
        else:
            new = self.integrator.advance(self.state, h)
        stats = self.integrator.last_stats
        # Newton can converge to a non-physical root after a violent command (the globe spun
        # through several radians in one step): refuse it instead of carrying it on
        turn = float(np.linalg.norm(log_so3(self.state.bodies[0].R.T @ new.bodies[0].R)))
        if not np.isfinite(turn) or turn > self.MAX_TURN_PER_STEP or not np.all(np.isfinite(self._coordinates(new))):
            raise ConvergenceError(f"non-physical step: the globe turned {turn:.3g} rad in {h:g} s "
                                   f"(more than {self.MAX_TURN_PER_STEP} rad); the state was not accepted")
        lengths = self._eye.muscle_lengths(new)
        self._length_rates = {k: (lengths[k] - self._lengths[k]) / h for k in self.muscles}
        self._lengths = lengths
        self.state = new
        if self.activation_dynamics:
            self.model.set_activations({k: s.at(new.t) for k, s in steps.items()})
        return StepReport(sum(s.iterations for _, s in stats), len(stats),
                          float(stats[-1][1].residuals[-1]) if stats else 0.0, time.perf_counter() - t0)

    # ------------------------------------------------------------------ outputs
    def outputs(self):
        """Everything published about the current state (SI units, orbit frame):
        fick (yaw, pitch, roll) rad, fick_rate rad/s, joint_effort N*m (net muscle torque as the
        generalized force of each Fick angle), quaternion_xyzw, line_of_sight, angular_velocity
        rad/s, muscle_length m, muscle_length_rate m/s (backward difference over the last step),
        muscle_tension N, activation (what drives each muscle law now) and excitation (the command
        held: the neural drive with activation dynamics, else equal to activation) (dicts in
        `muscles` order)."""
        s, m = self.state, self.model
        R = s.bodies[0].R
        d = self.problem.body_dof0[0]
        omega = R @ s.v[d + 3:d + 6]  # body-frame angular velocity to the orbit frame
        yaw, pitch, roll = fick_angles(R)
        # Fick joint axes in the orbit frame: omega = sum_i axis_i * qdot_i
        cz, sz, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
        axes = np.array([[0.0, 0.0, 1.0], [-sz, cz, 0.0], [cz * cp, sz * cp, -sp]])
        try:
            rates = np.linalg.solve(axes.T, omega)
        except np.linalg.LinAlgError:  # gimbal lock at pitch = +-90 deg, far outside the orbit's range
            rates = np.full(3, np.nan)
        forces = self._eye.muscle_forces(s)
        torque = self.muscle_torque(forces)
        return {
            "t": s.t,
            "fick": np.array([yaw, pitch, roll]),
            "fick_rate": rates,
            "joint_effort": axes @ torque,
            "quaternion_xyzw": quaternion(R),
            "line_of_sight": line_of_sight(R),
            "angular_velocity": omega,
            "muscle_length": dict(self._lengths),
            "muscle_length_rate": dict(self._length_rates),
            "muscle_tension": {k: float(np.linalg.norm(v)) for k, v in forces.items()},
            "muscle_force": forces,
            "activation": self.activations,
            "excitation": self.excitations,
        }

    def muscle_torque(self, forces=None):
        """Net torque (N*m, orbit frame) of the muscles on the globe about its centre: each muscle's
        section force acts at the centroid of its globe-wrapping part."""
        s = self.state
        forces = self._eye.muscle_forces(s) if forces is None else forces
        points = self._eye.section_points(s)
        centre = self.model.globe.centre + s.bodies[0].c
        arms = np.array([points[k] for k in forces]) - centre
        return np.cross(arms, np.array(list(forces.values()))).sum(axis=0)

    def describe(self):
        """Metadata a log needs to reproduce the run."""
        out = {"model": self.model_name, "parameter_set": self.parameter_set, "eye": self.eye,
               "model_hash": self.model_hash, "dt": self.dt, "rho_inf": self.rho_inf,
               "muscles": self.muscles, "rest_activations": [self.rest_activations[k] for k in self.muscles],
               "backend": self.backend,
               "activation_dynamics": self.activation_dynamics.as_dict() if self.activation_dynamics else None}
        if self.backend == "rom":
            out.update(rom_file=self._eye.file, rom_sha256=self._eye.sha256, rom_modes=int(self.rom.r),
                       rom_trained_eye=self.rom.metadata.get("trained_eye", "left"))
        return out
