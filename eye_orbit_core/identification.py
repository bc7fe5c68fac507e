"""Rectus pretension from a recorded eye trajectory: nonlinear least squares over FE simulations.

The seed paper proposes, and never does, the inverse problem: which pretensions of the recti
explain an observed eye movement? Here the unknowns are the pretensions p of some recti (SR and
IR by default, any subset of LR, MR, SR, IR), in mN; the data are a trajectory in the CSV format
`eye-orbit experiment saccade` writes (t_s, yaw_rad, pitch_rad, roll_rad, activation_<m>; the
tension_<m>_N columns are not used). Measured numbers and limits: docs/identification.md.

Formulation
-----------
* What the recorded activations mean. A pretension is set in the model by the resting
  activations (equilibrium.py: the activations that give each rectus its pretension with
  the line of sight primary). If the recorded activations were taken as absolute, the first
  sample alone would fix the pretensions (the rest relation a_rest(p) inverted at t0: no
  trajectory needed), and any other p would start the eye out of equilibrium, so the fit
  would see a drift from t = 0, an artefact of the formulation, not the movement. The tool
  therefore takes the recording's first sample as a rest at primary gaze and the recorded
  activations as innervation changes relative to it:
      a(t; p) = a_rest(p) + [a_rec(t) - a_rec(t0)]    (clipped to [0, 1], clipped samples counted)
  except where the recording is saturated: a recorded 0 (a silenced antagonist, as in the
  planner's pulse) or 1 is kept as it is, since a silenced motoneuron pool is silent whatever
  the tonic level it left.
  The candidate starts from its own resting equilibrium and receives the same increments,
  the way the pretension sweep (experiments/pretension_sweep.py) holds each case's own
  resting vertical activations. The information about p is then mechanical only: how the
  tonic level and the resting state (lengths, active and passive stiffness, globe position)
  shape the response to the same command. This is also what an experiment could measure:
  the change of innervation (EMG) during a movement, not its absolute level.
* Replay. Row k+1 of the CSV holds the activation that was held (zero-order) over the step
  t_k -> t_k+1 (experiments/saccade.simulate records the activation after each step), so the
  forward model steps from t_k to t_k+1 with a(t_k+1; p). With p equal to the recording's
  pretensions, this repeats the recorded run (to the CSV's 10 significant digits).
* Resting equilibria. Each candidate p needs its own rest: the same weighted least-squares
  problem as equilibrium.solve (RestSolver.residual, with p as its targets), solved by
  Gauss-Newton with forward-difference Jacobians re-differenced after every step above 1e-5,
  from the nearest rest already solved moved by one Gauss-Newton step of the new targets with
  that rest's Jacobian (activations -> tensions, gaze). About 8-18 static solves instead of
  equilibrium.solve's 40-60 from the uniaxial guess, and the same minimiser: its
  Levenberg-Marquardt started from it moves it by 5e-11 in
  activation, and two different warm-start paths to SR/IR = 100 mN agree to 5e-11 (trajectories
  to 2e-10 deg). The Jacobian must be fresh at the end: kept from 1e-3 away it shifted the
  fixed point by 8e-5 (0.08 mN of pretension, seen as a bias of the recovery). One FE model and
  one Simulation serve every candidate: the pretension enters the model only through the rest.
* Residual. Simulated minus recorded Fick angles (yaw, pitch, roll, rad) at every sample of the
  window [t0, t_end], equally weighted. The rest's torsion is not controlled by the rest solve
  (the recti cannot set it independently), so the first sample already carries information
  about p; it stays in the residual (it is data). With `relative=True` each angle is taken
  relative to its first sample (simulated and recorded), for recordings whose zero is a
  tracker calibration rather than the orbit frame: only the movement then informs the fit.
* Solver. Gauss-Newton with Levenberg damping on p in mN: a forward-difference Jacobian at the
  start (one simulation per unknown, step `fd_step` = 5 % of p, at least 1 mN), then Broyden
  rank-one updates along the accepted steps, so an iteration costs one simulation. When the
  Gauss-Newton step falls below `step_tol_mN`, the Jacobian is differenced afresh at the
  estimate (a Broyden Jacobian is exact only along the steps taken, and in a flat valley it
  stops the iteration at a wrong point); the fit has converged when the step is still below
  the tolerance with that Jacobian, which also serves the statistics. The estimate is the last
  evaluated point (its residual is known). At most `max_iterations` steps.
* Statistics. sigma^2 = RSS / (samples x 3 - unknowns); standard errors sqrt(diag(sigma^2 (J^T J)^-1)).
  For noise-free synthetic data sigma is round-off and the standard errors mean nothing, so the
  result also gives the standard errors a measurement noise of 0.01 deg per angle and sample
  would give (`std_error_per_0.01deg_mN`), the sensitivity of each angle to each pretension
  (RMS over the samples, deg per mN) and the condition number of J with unit-norm columns
  (1: independent effects; large: only a combination of the pretensions is identifiable).
"""
import copy
import csv
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from . import config as config_mod
from .equilibrium import GAZE_WEIGHT_DEG, TENSION_WEIGHT, RestSolver
from .gaze import fick_angles
from .simulation import Simulation

__all__ = ["RECTI", "DEFAULT_MUSCLES", "Trajectory", "read_trajectory", "write_trajectory", "PretensionModel",
           "IdentificationResult", "identify", "parse_muscles", "parse_initial"]

RECTI = ("LR", "MR", "SR", "IR")
DEFAULT_MUSCLES = ("SR", "IR")
ANGLES = ("yaw", "pitch", "roll")
ANGLE_COLUMNS = ("yaw_rad", "pitch_rad", "roll_rad")
NOISE_REFERENCE_DEG = 0.01   # angle noise the noise-normalised standard errors are quoted for
MIN_PRETENSION_MN = 1.0
MAX_PRETENSION_MN = 2000.0   # the parameter sets' range (config.py: 0-2 N)
SATURATION = 1e-9            # a recorded activation this close to 0 or 1 is saturated


# ---------------------------------------------------------------------------- trajectory I/O
@dataclass
class Trajectory:
    """A recorded movement: times (s), Fick angles (N, 3) rad, absolute activations {m: (N,)}."""
    t: np.ndarray
    fick: np.ndarray
    activation: dict
    source: str = "<arrays>"

    def __len__(self):
        return len(self.t)

    def increments(self):
        """The activations relative to the first sample (the formulation's command)."""
        return {m: a - a[0] for m, a in self.activation.items()}

    def saturated(self):
        """{m: values where the recording is saturated (0 or 1), NaN elsewhere}: kept absolute."""
        return {m: np.where((a <= SATURATION) | (a >= 1.0 - SATURATION), a, np.nan)
                for m, a in self.activation.items()}

    def window(self, t_end):
        """The samples with t <= t_end (the start is always kept)."""
        n = int(np.searchsorted(self.t, t_end + 1e-12, side="right"))
        if n < 2:
            raise ValueError(f"{self.source}: window end {t_end * 1e3:g} ms keeps fewer than 2 samples "
                             f"(the trajectory starts at {self.t[0] * 1e3:g} ms)")
        return Trajectory(self.t[:n].copy(), self.fick[:n].copy(),
                          {m: a[:n].copy() for m, a in self.activation.items()}, self.source)


def read_trajectory(path, muscles=RECTI):
    """Read a trajectory CSV (header t_s, yaw_rad, pitch_rad, roll_rad, activation_<m> for every
    rectus in `muscles`; other columns ignored). ValueError names the file and the problem."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such file")
    with open(path, newline="") as f:
        reader = csv.reader(f)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise ValueError(f"{path}: empty file (expected a header line)") from None
        rows = [r for r in reader if r and any(c.strip() for c in r)]
    needed = ["t_s", *ANGLE_COLUMNS] + [f"activation_{m}" for m in muscles]
    missing = [c for c in needed if c not in header]
    if missing:
        raise ValueError(f"{path}: missing column(s) {', '.join(missing)}; header is {', '.join(header)}")
    if len(rows) < 3:
        raise ValueError(f"{path}: {len(rows)} data row(s); need at least 3 samples")
    idx = {c: header.index(c) for c in needed}
    data = np.empty((len(rows), len(needed)))
    for i, r in enumerate(rows):
        if len(r) != len(header):
            raise ValueError(f"{path}: data row {i + 1} has {len(r)} fields, the header {len(header)}")
        for j, c in enumerate(needed):
            try:
                data[i, j] = float(r[idx[c]])
            except ValueError:
                raise ValueError(f"{path}: data row {i + 1}, column {c}: not a number ({r[idx[c]]!r})") from None
    if not np.all(np.isfinite(data)):
        i, j = np.argwhere(~np.isfinite(data))[0]
        raise ValueError(f"{path}: data row {i + 1}, column {needed[j]}: not finite")
    t = data[:, 0]
    dt = np.diff(t)
    if np.any(dt <= 0):
        i = int(np.argmax(dt <= 0))
        raise ValueError(f"{path}: time is not strictly increasing: t_s = {t[i]:.10g} at data row {i + 1}, "
                         f"then {t[i + 1]:.10g} at row {i + 2}")
    if dt.min() < 1e-5 or dt.max() > 1e-2:
        raise ValueError(f"{path}: time steps from {dt.min():.3g} to {dt.max():.3g} s; the simulation steps "
                         "must lie in [1e-5, 1e-2] s")
    acts = {m: data[:, 4 + k].copy() for k, m in enumerate(muscles)}
    for m, a in acts.items():
        if a.min() < 0.0 or a.max() > 1.0:
            raise ValueError(f"{path}: column activation_{m} leaves [0, 1] (min {a.min():.4g}, max {a.max():.4g})")
    return Trajectory(t.copy(), data[:, 1:4].copy(), acts, str(path))


def write_trajectory(path, t, fick, activation, tension=None, muscles=RECTI):
    """Write the CSV `eye-orbit experiment saccade` writes (tension columns only if given)."""
    cols = ["t_s", *ANGLE_COLUMNS]
    data = [np.asarray(t), np.asarray(fick)]
    if tension is not None:
        cols += [f"tension_{m}_N" for m in muscles]
        data += [np.asarray(tension[m]) for m in muscles]
    cols += [f"activation_{m}" for m in muscles]
    data += [np.asarray(activation[m]) for m in muscles]
    np.savetxt(path, np.column_stack(data), delimiter=",", header=",".join(cols), comments="", fmt="%.10g")


# ---------------------------------------------------------------------------- argument parsing
def parse_muscles(text):
    """'SR,IR' -> ('SR', 'IR'); ValueError for an unknown or repeated name."""
    names = tuple(x.strip().upper() for x in str(text).split(",") if x.strip())
    if not names:
        raise ValueError("no muscle given; choose from " + ", ".join(RECTI))
    unknown = [n for n in names if n not in RECTI]
    if unknown:
        raise ValueError(f"unknown muscle(s) {', '.join(unknown)}; the recti are {', '.join(RECTI)}")
    if len(set(names)) != len(names):
        raise ValueError(f"muscle listed twice in {text!r}")
    return names


def parse_initial(text, muscles):
    """'90,110' (in `muscles` order) or 'SR=90,IR=110', in mN -> {m: N}."""
    items = [x.strip() for x in str(text).split(",") if x.strip()]
    out = {}
    try:
        if all("=" in x for x in items):
            for x in items:
                k, v = x.split("=")
                k = k.strip().upper()
                if k not in muscles:
                    raise ValueError(f"--initial names {k}, which is not among the identified muscles "
                                     f"{', '.join(muscles)}")
                out[k] = float(v)
        else:
            if len(items) != len(muscles):
                raise ValueError(f"--initial has {len(items)} value(s) for {len(muscles)} muscle(s) "
                                 f"{', '.join(muscles)}")
            out = {m: float(v) for m, v in zip(muscles, items)}
    except ValueError as e:
        if "could not convert" in str(e) or "not enough values" in str(e) or "too many values" in str(e):
            raise ValueError(f"--initial takes mN values such as 90,110 or SR=90,IR=110, got {text!r}") from None
        raise
    for k, v in out.items():
        if not MIN_PRETENSION_MN <= v <= MAX_PRETENSION_MN:
            raise ValueError(f"--initial {k} = {v:g} mN is outside [{MIN_PRETENSION_MN:g}, {MAX_PRETENSION_MN:g}] mN")
    return {k: v * 1e-3 for k, v in out.items()}


# ---------------------------------------------------------------------------- forward model
@dataclass
class _Rest:
    pretension: np.ndarray   # N, in model.muscles order
    activations: dict
    state: object
    jacobian: np.ndarray     # d [tensions (N); yaw, pitch (deg)] / d activations, 6 x 4, unweighted
    tension: np.ndarray      # N
    gaze_deg: np.ndarray     # yaw, pitch, roll
    last_step: float         # the rest solve's last Gauss-Newton step (activation): its convergence


class PretensionModel:
    """The forward model: pretensions -> resting equilibrium -> the response to recorded
    activation increments. Counts simulations, rest solves and static solves.
    progress(x): x simulations done, fractional within one (after each of its steps); also
    called after each static solve of a candidate's rest (the total is not known)."""

    def __init__(self, model="coarse", parameter_set="calibrated", eye="left", dt=None, progress=None,
                 rest_progress=None):
        cfg = parameter_set if isinstance(parameter_set, dict) else config_mod.load(parameter_set)
        cfg = copy.deepcopy(cfg)
        self.nominal = dict(cfg["muscle"]["pretension"])
        # the parameter set's own rest (equilibrium.solve or its disk cache): the first warm start
        # one FE model serves every candidate: the pretension enters only through the rest, which
        # simulate() swaps in with Simulation.use_rest
        self.sim = Simulation(model, cfg, eye=eye, dt=dt, progress=rest_progress)
        self.model = self.sim.model
        self.muscles = list(self.model.muscles)
        self.progress = progress
        self._rests = {}
        self._anchor = (np.array([self.nominal[m] for m in self.muscles]), dict(self.sim.rest_activations),
                        self.sim.rest_state)
        self.simulations = 0
        self.clipped = 0         # activation values clipped to [0, 1] in the last simulation
        self.rest_solves = 0
        self.static_solves = 0
        self.rest_wall_time = 0.0
        self.simulation_wall_time = 0.0

    # -------------------------------------------------------------- resting equilibria
    def _key(self, p):
        return tuple(int(round(p[m] * 1e9)) for m in self.muscles)   # nN resolution

    def full(self, pretension):
        """The given pretensions (N) completed by the parameter set's for the other recti."""
        out = dict(self.nominal)
        for k, v in pretension.items():
            if k not in out:
                raise KeyError(f"unknown muscle {k!r}; muscles are {self.muscles}")
            out[k] = float(v)
        return out

    def _weights(self, p):
        return np.concatenate([1.0 / (TENSION_WEIGHT * p), np.full(2, 1.0 / GAZE_WEIGHT_DEG)])

    def rest(self, pretension):
        """The resting equilibrium for these pretensions (N; others from the parameter set)."""
        p = self.full(pretension)
        key = self._key(p)
        if key in self._rests:
            return self._rests[key]
        t0 = time.perf_counter()
        pv = np.array([p[m] for m in self.muscles])
        if self._rests:
            near = min(self._rests.values(), key=lambda r: float(np.sum(((r.pretension - pv) / pv) ** 2)))
            # one Gauss-Newton step of the new targets with the nearest rest's Jacobian
            w = self._weights(pv)
            r0 = np.concatenate([near.tension - pv, near.gaze_deg[:2]])
            da = np.linalg.lstsq(w[:, None] * near.jacobian, -w * r0, rcond=None)[0]
            x0 = np.array([near.activations[m] for m in self.muscles]) + da
            start_acts, start_state = near.activations, near.state
        else:
            _, start_acts, start_state = self._anchor
            x0 = np.array([start_acts[m] for m in self.muscles])
        x0 = np.clip(x0, 1e-6, 1.0)
        m = self.model
        rs = RestSolver(m, pretension=p, steps=1, start=(start_acts, start_state),
                        progress=None if self.progress is None else lambda k, n=None: self.progress(self.simulations))
        x, jac, last_step = self._gauss_newton_rest(rs, x0)
        state = rs.state   # the equilibrium at x (the last one solved)
        acts = {k: float(v) for k, v in zip(self.muscles, x)}
        unweight = 1.0 / self._weights(pv)
        rest = _Rest(pv, acts, state, unweight[:, None] * jac,
                     np.array([rs.tensions(state)[k] for k in self.muscles]), np.asarray(m.gaze_deg(state)),
                     last_step)
        self._rests[key] = rest
        self.rest_solves += 1
        self.static_solves += rs.evaluations
        self.rest_wall_time += time.perf_counter() - t0
        return rest

    @staticmethod
    def _gauss_newton_rest(rs, x0, tol=1e-8, refresh=1e-5, max_iterations=20):
        """Minimise |RestSolver.residual|^2 (equilibrium.solve's objective) from x0: Gauss-Newton with a
        forward-difference Jacobian (equilibrium.solve's relative step 1e-3), re-differenced after every
        step larger than `refresh` (in activation), steps halved if the residual would grow.
        Each evaluation is a static solve warm-started from the previous one, as in equilibrium.solve.
        The Jacobian in use at the end was differenced within `refresh` of the solution, so the
        fixed point is that of equilibrium.solve (which differences at the solution) to ~1e-7; a
        Jacobian kept from 1e-3 away shifts it by ~1e-5 (~0.01-0.1 mN of pretension: measured).
        Returns (x, Jacobian of the weighted residual, last step); rs.state is left at the
        equilibrium of x."""
        last = [None]

        def f(x):
            last[0] = x.copy()
            return rs.residual(x)

        def fd(x, r):
            J = np.empty((r.size, x.size))
            for i in range(x.size):
                xi = x.copy()
                xi[i] += 1e-3 * max(abs(x[i]), 1e-3)
                J[:, i] = (f(xi) - r) / (xi[i] - x[i])
            return J

        x = np.asarray(x0, dtype=float).copy()
        r = f(x)
        J = fd(x, r)
        step = np.inf
        for _ in range(max_iterations):
            dx = np.linalg.lstsq(J, -r, rcond=None)[0]
            for _ in range(6):   # backtracking: the residual must not grow
                x_try = np.clip(x + dx, 0.0, 1.0)
                r_try = f(x_try)
                if r_try @ r_try <= (r @ r) * (1 + 1e-12) or np.max(np.abs(dx)) < tol:
                    break
                dx = 0.5 * dx
            step = float(np.max(np.abs(x_try - x)))
            x, r = x_try, r_try
            if step < tol:
                break
            if step > refresh:
                J = fd(x, r)
        if not np.array_equal(last[0], x):
            f(x)
        return x, J, step

    # -------------------------------------------------------------- simulation
    def simulate(self, pretension, t, increments, record=False, absolute=None):
        """Run the increments (activations relative to rest, {m: (N,)}, zero at t[0]) from the rest
        of these pretensions; absolute {m: (N,)}: values used as they are where not NaN (saturated
        samples). Returns the Fick angles (N, 3) rad, or with record=True a dict with t, fick,
        tension {m: (N,)}, activation {m: (N,)} (absolute, as the CSV holds them), clipped."""
        rest = self.rest(pretension)
        t0 = time.perf_counter()
        sim = self.sim
        sim.use_rest(rest.activations, rest.state)
        t = np.asarray(t, dtype=float)
        h = np.diff(t)
        uniform = bool(np.all(np.abs(h - sim.dt) <= 1e-9 * sim.dt + 1e-12))
        n = len(t)
        fick = np.empty((n, 3))
        rec = {"tension": {k: np.empty(n) for k in self.muscles}, "activation": {k: np.empty(n) for k in self.muscles}}
        clipped = 0
        a = dict(rest.activations)

        def sample(k):
            fick[k] = fick_angles(sim.state.bodies[0].R)
            if record:
                T = sim.model.muscle_tensions(sim.state)
                for m in self.muscles:
                    rec["tension"][m][k] = T[m]
                    rec["activation"][m][k] = a[m]

        sample(0)
        for k in range(n - 1):
            a = {}
            for m in self.muscles:
                v = rest.activations[m] + (increments[m][k + 1] if m in increments else 0.0)
                if absolute is not None and m in absolute and not np.isnan(absolute[m][k + 1]):
                    v = float(absolute[m][k + 1])
                if not 0.0 <= v <= 1.0:
                    clipped += 1
                    v = min(max(v, 0.0), 1.0)
                a[m] = v
            sim.set_activations(a)
            sim.step(None if uniform else float(h[k]))
            sample(k + 1)
            if self.progress:
                self.progress(self.simulations + (k + 1) / (n - 1))
        self.simulations += 1
        self.clipped = clipped
        self.simulation_wall_time += time.perf_counter() - t0
        if record:
            return {"t": t.copy(), "fick": fick, "clipped": clipped, **rec}
        return fick


# ---------------------------------------------------------------------------- identification
@dataclass
class IdentificationResult:
    muscles: list
    initial_mN: dict
    estimate_mN: dict
    std_error_mN: dict
    std_error_per_noise_mN: dict          # for NOISE_REFERENCE_DEG of noise per angle and sample
    sensitivity_deg_per_mN: dict          # {m: {yaw, pitch, roll}}: RMS over samples of d angle / d p
    jacobian_condition: float             # of J with unit-norm columns
    jacobian_condition_raw: float
    correlation: list
    residual_rms_deg: float
    residual_rms_per_angle_deg: dict
    initial_residual_rms_deg: float
    converged: bool
    message: str
    iterations: int
    simulations: int
    rest_solves: int
    static_solves: int
    samples: int
    window_s: list
    clipped_activation_samples: int
    saturated_activation_samples: int     # recorded 0 or 1, kept absolute
    rest_at_estimate: dict
    jacobian_source: str
    jacobian_refreshes: int               # forward-difference Jacobians after the first
    relative: bool
    start_gaze_deg: list                  # the recording's first sample (the formulation takes it as rest)
    wall_time_s: float
    rest_wall_time_s: float
    simulation_wall_time_s: float
    history: list = field(default_factory=list)

    def to_dict(self):
        d = asdict(self)
        d["std_error_per_0.01deg_mN"] = d.pop("std_error_per_noise_mN")
        return d


def identify(trajectory, muscles=DEFAULT_MUSCLES, model="coarse", parameter_set="calibrated", eye="left",
             initial=None, t_end=None, relative=False, fd_step=0.05, step_tol_mN=0.05, max_iterations=8,
             forward=None, progress=None, rest_progress=None):
    """Estimate the pretensions of `muscles` from `trajectory` (a Trajectory or a CSV path).

    initial: {m: N} starting values (default: the parameter set's pretensions); t_end: fit window
    end, s (default: the whole trajectory); relative: fit the angles relative to their first
    sample (the movement only); fd_step: forward-difference step as a fraction of p
    (at least 1 mN); forward: a PretensionModel to reuse (its model, parameter set and eye win);
    progress(x) reports the simulations done (PretensionModel), rest_progress(k) the static
    solves of the parameter set's own rest solve (only when it is not cached).
    Returns an IdentificationResult."""
    t_wall = time.perf_counter()
    muscles = tuple(muscles)
    if not muscles or any(m not in RECTI for m in muscles) or len(set(muscles)) != len(muscles):
        raise ValueError(f"muscles must be distinct recti among {', '.join(RECTI)}, got {muscles}")
    traj = trajectory if isinstance(trajectory, Trajectory) else read_trajectory(trajectory)
    if t_end is not None:
        traj = traj.window(float(t_end))
    h = np.diff(traj.t)
    fw = forward or PretensionModel(model, parameter_set, eye, dt=float(np.median(h)), progress=progress,
                                    rest_progress=rest_progress)
    missing = [m for m in fw.muscles if m not in traj.activation]
    if missing:
        raise ValueError(f"{traj.source}: no activation for {', '.join(missing)}")
    for m in muscles:
        if m not in fw.muscles:
            raise ValueError(f"the model has no muscle {m} (its muscles: {', '.join(fw.muscles)})")
    inc = traj.increments()
    held = traj.saturated()
    if not any(np.any(~np.isnan(v[1:])) for v in held.values()):
        held = None
    x0 = np.array([(initial or {}).get(m, fw.nominal[m]) * 1e3 for m in muscles])   # mN
    sims0 = fw.simulations
    data = traj.fick - traj.fick[0] if relative else traj.fick

    clipped = {}

    def residual(x):
        fick = fw.simulate({m: v * 1e-3 for m, v in zip(muscles, x)}, traj.t, inc, absolute=held)
        clipped[tuple(x)] = fw.clipped
        if relative:
            fick = fick - fick[0]
        return (fick - data).ravel()

    def jacobian_fd(x, r):
        J = np.empty((r.size, len(x)))
        for i in range(len(x)):
            step = max(fd_step * x[i], 1.0)
            xi = x.copy()
            xi[i] += step
            J[:, i] = (residual(xi) - r) / step
        return J

    def rms_deg(r):
        return float(np.degrees(np.sqrt(np.mean(r ** 2))))

    x = x0.copy()
    r = residual(x)
    cost = float(r @ r)
    r_initial = r.copy()
    history = [{"pretension_mN": x.tolist(), "residual_rms_deg": rms_deg(r), "accepted": True}]
    J = jacobian_fd(x, r)
    fresh, refreshes = True, 0   # fresh: J was differenced at x (not Broyden-updated since)
    lam = 0.0
    converged, message, iterations = False, f"stopped after {max_iterations} iterations", 0

    def bounded(step):   # within half of each value per iteration, and in the admissible range
        step = np.clip(step, -0.5 * x, 0.5 * x)
        return np.clip(x + step, MIN_PRETENSION_MN, MAX_PRETENSION_MN) - x

    while True:
        A = J.T @ J
        g = J.T @ r
        gn = bounded(-np.linalg.lstsq(J, r, rcond=None)[0])   # the undamped Gauss-Newton step
        if np.max(np.abs(gn)) < step_tol_mN:
            if fresh:
                converged, message = True, (f"Gauss-Newton step below {step_tol_mN:g} mN with a "
                                            "forward-difference Jacobian at the estimate")
                break
            # a Broyden Jacobian is exact only along the steps taken: confirm with a fresh one
            J = jacobian_fd(x, r)
            fresh, refreshes = True, refreshes + 1
            continue
        if iterations >= max_iterations:
            break
        iterations += 1
        step = gn if lam == 0.0 else bounded(-np.linalg.solve(A + lam * np.diag(np.diag(A)), g))
        x_new = x + step
        try:
            r_new = residual(x_new)
        except Exception as e:  # a solver failure at a far candidate: damp and retry
            from .integrators import ConvergenceError
            if not isinstance(e, ConvergenceError):
                raise
            history.append({"pretension_mN": x_new.tolist(), "residual_rms_deg": None, "accepted": False,
                            "error": str(e)})
            lam = max(4.0 * lam, 1e-2)
            continue
        # Broyden rank-one update along the step (the secant condition J s = dr)
        J = J + np.outer(r_new - r - J @ step, step) / float(step @ step)
        fresh = False
        cost_new = float(r_new @ r_new)
        accepted = cost_new < cost
        history.append({"pretension_mN": x_new.tolist(), "residual_rms_deg": rms_deg(r_new), "accepted": accepted})
        if accepted:
            x, r, cost = x_new, r_new, cost_new
            lam = lam / 4.0 if lam > 1e-6 else 0.0
            if cost == 0.0:
                converged, message = True, "zero residual"
                break
        else:
            lam = max(4.0 * lam, 1e-2)
    jac_source = ("forward differences at the estimate" if fresh else
                  "forward differences, then Broyden updates along the steps (not confirmed at the estimate)")

    # ---- statistics
    m_res, n_par = r.size, len(x)
    dof = max(m_res - n_par, 1)
    sigma2 = float(r @ r) / dof
    A = J.T @ J
    try:
        Ainv = np.linalg.inv(A)
    except np.linalg.LinAlgError:
        Ainv = np.full((n_par, n_par), np.inf)
    se = np.sqrt(np.maximum(np.diag(Ainv), 0.0) * sigma2)
    se_noise = np.sqrt(np.maximum(np.diag(Ainv), 0.0)) * np.radians(NOISE_REFERENCE_DEG)
    d = np.sqrt(np.maximum(np.diag(Ainv), 1e-300))
    corr = Ainv / np.outer(d, d)
    norms = np.linalg.norm(J, axis=0)
    Js = J / np.where(norms > 0, norms, 1.0)
    sv = np.linalg.svd(Js, compute_uv=False)
    sv_raw = np.linalg.svd(J, compute_uv=False)
    J3 = J.reshape(len(traj.t), 3, n_par)
    sens = {m: {a: float(np.degrees(np.sqrt(np.mean(J3[:, k, i] ** 2)))) for k, a in enumerate(ANGLES)}
            for i, m in enumerate(muscles)}
    r3 = r.reshape(-1, 3)
    rest = fw.rest({m: v * 1e-3 for m, v in zip(muscles, x)})
    return IdentificationResult(
        muscles=list(muscles),
        initial_mN={m: float(v) for m, v in zip(muscles, x0)},
        estimate_mN={m: float(v) for m, v in zip(muscles, x)},
        std_error_mN={m: float(v) for m, v in zip(muscles, se)},
        std_error_per_noise_mN={m: float(v) for m, v in zip(muscles, se_noise)},
        sensitivity_deg_per_mN=sens,
        jacobian_condition=float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf"),
        jacobian_condition_raw=float(sv_raw[0] / sv_raw[-1]) if sv_raw[-1] > 0 else float("inf"),
        correlation=corr.tolist(),
        residual_rms_deg=rms_deg(r),
        residual_rms_per_angle_deg={a: float(np.degrees(np.sqrt(np.mean(r3[:, k] ** 2))))
                                    for k, a in enumerate(ANGLES)},
        initial_residual_rms_deg=rms_deg(r_initial),
        converged=converged, message=message, iterations=iterations,
        simulations=fw.simulations - sims0, rest_solves=fw.rest_solves, static_solves=fw.static_solves,
        samples=len(traj.t), window_s=[float(traj.t[0]), float(traj.t[-1])],
        clipped_activation_samples=int(clipped.get(tuple(x), 0)),
        saturated_activation_samples=0 if held is None else int(sum(np.sum(~np.isnan(v[1:])) for v in held.values())),
        rest_at_estimate={"activations": rest.activations, "last_gauss_newton_step": rest.last_step,
                          "tension_N": {k: float(v) for k, v in zip(fw.muscles, rest.tension)},
                          "gaze_deg": [float(v) for v in rest.gaze_deg]},
        jacobian_source=jac_source, jacobian_refreshes=refreshes, relative=bool(relative),
        start_gaze_deg=[float(v) for v in np.degrees(traj.fick[0])],
        wall_time_s=time.perf_counter() - t_wall,
        rest_wall_time_s=fw.rest_wall_time, simulation_wall_time_s=fw.simulation_wall_time,
        history=history)
