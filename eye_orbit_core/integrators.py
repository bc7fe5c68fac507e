"""Static and implicit dynamic solution: Newton with line search, load stepping,
generalized-alpha with automatic step cutting.

Generalized-alpha is the Lie-group form of Arnold & Bruls (2007, Multibody
Syst Dyn 18:185): equilibrium is enforced at t_{n+1} and the alphas act on a
pseudo-acceleration a, so vector DOFs and rigid-body rotations (R_{n+1} =
R_n exp(h Dq)) use the same update. Parameters follow Chung & Hulbert (1993)
from the spectral radius at infinite frequency rho_inf: 1 gives the energy
conserving trapezoidal rule, smaller values damp only the high frequencies.
"""
from dataclasses import dataclass, field, replace

import numpy as np
from threadpoolctl import ThreadpoolController

from .linear import SymmetricSolver


_controller = None


def one_blas_thread():
    """Context pinning the BLAS pools to one thread inside time loops: the project rule for
    loops that run beside the ROS executor (on an idle machine a second thread would make the
    factorization 16-27 % faster, docs/benchmarks.md). Only BLAS is limited, so the numba
    kernels (OpenMP layer) keep their threads. The controller is built once:
    threadpool_limits() rescans the loaded libraries on every entry (about 1 ms).
    """
    global _controller
    if _controller is None:
        _controller = ThreadpoolController()
    return _controller.limit(limits=1, user_api="blas")


class ConvergenceError(RuntimeError):
    """Newton did not converge (after every allowed step cut)."""


class NonFiniteStart(ConvergenceError):
    """The state Newton was to start from already has a non-finite residual (an element
    inverted there): a better start may still converge."""


@dataclass
class NewtonSettings:
    rtol: float = 1e-8          # residual tolerance, relative to the force scale of the step
    atol: float = 1e-14         # absolute residual floor (N)
    increment_tol: float = 1e-8  # last correction relative to the step's largest DOF change
    max_iterations: int = 25
    line_search: bool = True
    min_step: float = 1.0 / 64
    # Reuse the last factorization (across iterations and steps) while it converges fast
    # enough: a modified Newton that saves most factorizations in time loops; refactor when
    # an iteration reduces the residual by less than reuse_ratio. Converged states meet the
    # same tolerances; only the path (and the iteration count) differs.
    reuse_tangent: bool = False
    reuse_ratio: float = 0.25
    # Indefinite tangents (strongly activated muscles lose static stability): factor a shifted
    # tangent K + s diag(K) with the fast supernodal Cholesky instead of an exact LDL'.
    shift_indefinite: bool = False


@dataclass
class NewtonStats:
    iterations: int = 0
    residuals: list = field(default_factory=list)
    increments: list = field(default_factory=list)
    line_search_cuts: int = 0
    factorizations: int = 0
    stagnated: bool = False


def newton(problem, state, evaluate, build, solver, settings, tag=None, merit=None):
    """Solve r(state) = 0. evaluate(state, want_K) -> (r, tangent data, info);
    build(state, dd) -> trial state for the correction dd. tag identifies the tangent's
    kind (e.g. the time step): a kept factorization is reused only for the same tag.
    merit(state, info) -> potential energy whose gradient is r (statics with conservative
    loads), or None: the line search then asks for sufficient decrease of that energy, which
    a Newton direction with a positive definite tangent always allows; otherwise it asks for a
    decrease of the residual norm, which stiffening materials often refuse to full steps.

    Returns (state, stats); raises ConvergenceError.
    """
    reuse = settings.reuse_tangent and solver.has_factor(tag)
    observe = getattr(solver, "observe", None)
    # with tangent reuse on, the start's residual comes alone even when there is no factor to
    # reuse yet: a step that starts converged (a hold) needs no tangent, and one that does not
    # evaluates it below (data is None); evaluating it here every such step made a reduced eye
    # holding rest cost twice a moving one's steps (docs/rom.md, "Online cost", 2026-12-25)
    r, data, info = evaluate(state, not settings.reuse_tangent)
    stats = NewtonStats()
    rn = np.linalg.norm(r)
    force = _force_scale(info)
    scale = max(rn, force, 1e-300)
    stats.residuals.append(rn)
    total = np.zeros_like(r)
    floor = 1e-6 * problem.length_scale
    pot = None  # potential energy of `state`, carried over from the accepted trial
    if rn <= settings.atol + settings.rtol * max(force, 1e-300):
        return state, stats
    if not np.isfinite(rn):
        raise NonFiniteStart("residual is not finite at Newton's start (an element inverted?)")
    for it in range(1, settings.max_iterations + 1):  # rn stays finite: the line search accepts only finite trials
        if reuse:
            dd = -solver.resolve(r)
        else:
            if data is None:
                r, data, info = evaluate(state, True)
            dd = -solver.solve(problem.matrix(data), r, tag)
            stats.factorizations += 1
        if not np.all(np.isfinite(dd)):
            raise ConvergenceError("linear solve gave a non-finite correction")
        alpha = 1.0
        want_K = not settings.reuse_tangent
        if merit is not None and pot is None:
            pot = merit(state, info)
        slope = float(r @ dd)  # directional derivative of the potential along dd
        use_energy = pot is not None and np.isfinite(pot) and slope < 0
        while True:
            trial = build(state, alpha * dd)
            r_t, data_t, info_t = evaluate(trial, want_K)
            rn_t = np.linalg.norm(r_t)
            if use_energy:
                pot_t = merit(trial, info_t)
                ok = np.isfinite(pot_t) and pot_t <= pot + 1e-4 * alpha * slope
            else:
                ok = rn_t <= (1 - 1e-4 * alpha) * rn
            if np.isfinite(rn_t) and (not settings.line_search or ok or alpha <= settings.min_step):
                break
            if alpha <= settings.min_step:
                raise ConvergenceError("line search found no finite residual (an element inverted?)")
            alpha *= 0.5
            stats.line_search_cuts += 1
        # a solver that learns from each step (secant updates of a kept inverse) is told it
        if observe is not None and np.isfinite(rn_t):
            observe(alpha * dd, r_t - r)
        # with a kept factorization, refactor when it stops converging fast
        if settings.reuse_tangent:
            reuse = rn_t <= settings.reuse_ratio * rn
        rn_prev = rn
        state, r, data, rn, info = trial, r_t, data_t, rn_t, info_t
        pot = pot_t if use_energy else None
        total += alpha * dd
        inc = np.max(np.abs(alpha * dd)) if len(dd) else 0.0
        stats.iterations = it
        stats.residuals.append(rn)
        stats.increments.append(inc)
        inc_tol = settings.increment_tol * max(np.max(np.abs(total)), floor)
        if rn <= settings.atol + settings.rtol * scale:
            # the correction this residual still asks for, from the kept factorization (a cheap
            # back-substitution instead of one more assembly just to see a tiny increment)
            if inc <= inc_tol or np.max(np.abs(solver.resolve(r))) <= inc_tol:
                return state, stats
        elif alpha == 1.0 and inc <= inc_tol and rn > 0.5 * rn_prev:
            # stagnation at the round-off floor of the residual (stiff penalties at small loads):
            # the corrections are negligible and cannot reduce the residual further
            stats.stagnated = True
            return state, stats
    raise ConvergenceError(f"Newton did not converge in {settings.max_iterations} iterations "
                           f"(residual {rn:.3e}, tolerance {settings.atol + settings.rtol * scale:.3e})")


def _force_scale(info):
    """The force level the residual tolerance is relative to: the problem's own (info's
    "force_scale", e.g. a reduced model's, whose projected forces balance and carry no
    reactions), else the norm of the node forces (reactions at fixed nodes included)."""
    if "force_scale" in info:
        return float(info["force_scale"])
    return float(np.linalg.norm(info["node_forces"]))


class StaticSolver:
    """Quasi-static equilibrium along a pseudo-time path, with load stepping and step cuts.

    Loads, prescribed displacements and activations are functions of time; the
    solver walks from state.t to t_end in `steps` increments, halving an
    increment whose Newton solve fails (at most `max_cuts` times in a row).
    """

    def __init__(self, problem, settings=None, max_cuts=6):
        self.problem = problem.finalize()
        self.settings = settings or NewtonSettings()
        self.solver = SymmetricSolver()
        self.max_cuts = max_cuts
        self.history = []
        self.cuts_total = 0

    def solve(self, state, t_end=None, steps=1):
        t_end = state.t if t_end is None else t_end
        state = state.copy()
        t0 = state.t
        dt = dt_nominal = (t_end - t0) / steps
        t, cuts = t0, 0
        # overflowing trial states (an inverted element) are rejected by the line search: no warnings
        with one_blas_thread(), np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            while True:
                t_next = t_end if (dt == 0 or t + dt >= t_end - 1e-12 * abs(dt)) else t + dt
                trial = state.copy()
                trial.t = t_next
                self._predict(trial, t_next)
                try:
                    state, stats = newton(self.problem, trial, self._evaluate, self._build, self.solver,
                                          self.settings, tag="static", merit=self.problem.potential_energy)
                except ConvergenceError:
                    cuts += 1
                    if cuts > self.max_cuts or dt == 0:
                        raise
                    dt *= 0.5
                    continue
                self.history.append((t_next, stats))
                self.cuts_total += cuts
                t, cuts = t_next, 0
                dt = min(2.0 * dt, dt_nominal) if dt_nominal > 0 else dt
                if t_next >= t_end or dt == 0:
                    return state

    def _evaluate(self, state, want_K=True):
        return self.problem.evaluate(state, dynamic=False, want_K=want_K)

    def _predict(self, trial, t):
        """Move the prescribed components to their values at t, and the free DOFs by the
        linear response to that move (K_ff dd = -K_fc du_c). Without it, a jump of the
        prescribed values alone can land a stiff near-incompressible material far on the
        flat side of its volumetric penalty."""
        du = self.problem.dirichlet_increment(trial, t)
        if np.any(du):
            rhs = self.problem.tangent_times(trial, du)
            dd = -self.solver.solve(self.problem.matrix(self.problem.evaluate(trial, dynamic=False)[1]), rhs,
                                    "static")
            self.problem.apply_dirichlet(trial, t)
            for _ in range(20):  # keep the prediction where the residual is finite
                test = trial.copy()
                self.problem.displace(test, dd)
                if np.all(np.isfinite(self.problem.evaluate(test, dynamic=False, want_K=False)[0])):
                    trial.u[:], trial.bodies[:] = test.u, test.bodies
                    break
                dd = 0.5 * dd
        self.problem.apply_dirichlet(trial, t)

    def _build(self, state, dd):
        s = state.copy()
        self.problem.displace(s, dd)
        return s


class GeneralizedAlpha:
    """Implicit dynamics M v' + C v + f_int(q) = f_ext(t), second order, tunable dissipation."""

    # Newton's first guess of a step's mean velocity dq = log(q_n^-1 q_n+1) / h: "velocity"
    # (dq = v_n) or "acceleration" (constant pseudo-acceleration, the textbook predictor). On
    # the FE eye the pseudo-acceleration of the stiff tissue modes rings from step to step
    # (rho_inf < 1 damps it only slowly), so extrapolating with it starts Newton farther off: a
    # burst or a planned saccade needs 1.7-1.8x the residual evaluations, 2.5-3x the CPU
    # (docs/core.md, "Dynamics"; benchmarks/bench_predictor.py). The reduced model's
    # smooth modes do not ring: its integrator keeps the acceleration (reduced/integrator.py).
    PREDICTORS = ("velocity", "acceleration")

    def __init__(self, problem, rho_inf=0.8, settings=None, max_cuts=4, predictor="velocity"):
        if not 0.0 <= rho_inf <= 1.0:
            raise ValueError(f"rho_inf must be in [0, 1], got {rho_inf}")
        if predictor not in self.PREDICTORS:
            raise ValueError(f"predictor must be one of {self.PREDICTORS}, got {predictor!r}")
        self.predictor = predictor
        self.problem = problem.finalize()
        self.settings = settings or NewtonSettings()
        self.solver = SymmetricSolver(self.settings.shift_indefinite)
        self.max_cuts = max_cuts
        r = rho_inf
        self.alpha_m = (2 * r - 1) / (r + 1)
        self.alpha_f = r / (r + 1)
        self.gamma = 0.5 + self.alpha_f - self.alpha_m
        self.beta = 0.25 * (self.gamma + 0.5) ** 2
        self.last_stats = []

    def advance(self, state, h):
        """One step of size h; when Newton fails from every start (_step), the step is done as
        two half steps (recursively, at most max_cuts levels). Returns the new state."""
        self.last_stats = []
        # overflowing trial states (an inverted element) are rejected by the line search: no warnings
        with one_blas_thread(), np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            return self._advance(state, h, 0)

    def _advance(self, state, h, depth):
        try:
            new, stats = self._step(state, h)
            self.last_stats.append((h, stats))
            return new
        except ConvergenceError:
            if depth >= self.max_cuts:
                raise
            mid = self._advance(state, 0.5 * h, depth + 1)
            return self._advance(mid, 0.5 * h, depth + 1)

    def _step(self, base, h):
        am, af, g, b = self.alpha_m, self.alpha_f, self.gamma, self.beta
        vn, an, vdn = base.v, base.a, base.vdot
        a_pred = (vdn - am * an) / (1 - am)
        by_acceleration = vn + h * (0.5 - b) * an + h * b * a_pred
        guesses = (vn.copy(), by_acceleration) if self.predictor == "velocity" else (by_acceleration, vn.copy())
        coeffs = ((1 - am) / ((1 - af) * b * h * h), g / (b * h))
        t1 = base.t + h

        def build(state, dd):
            dq = state._dq + dd / h if dd is not None else state._dq
            s = base.copy()
            s.t = t1
            self.problem.displace(s, h * dq)
            self.problem.apply_dirichlet(s, t1)
            a1 = (dq - vn - (0.5 - b) * h * an) / (b * h)
            s.a = a1
            s.v = vn + h * (1 - g) * an + h * g * a1
            s.vdot = ((1 - am) * a1 + am * an - af * vdn) / (1 - af)
            s._dq = dq
            return s

        def evaluate(state, want_K=True):
            return self.problem.evaluate(state, *coeffs, dynamic=True, want_K=want_K)

        seed = base.copy()

        def solve(dq, settings=self.settings):
            seed._dq = dq
            return newton(self.problem, build(seed, None), evaluate, build, self.solver, settings,
                          tag=("dynamic", h))
        # rescues before the step is cut. A predictor can carry a fast-moving eye into an inverted
        # or nearly inverted element (a non-finite or huge residual): start from the other
        # predictor, then from the last positions (dq = 0). A kept tangent can converge too slowly
        # for the iteration limit: then a fresh one every iteration, from each start.
        starts = []
        for dq in guesses + (np.zeros_like(vn),):
            if not any(np.array_equal(dq, other) for other in starts):  # at rest all three are 0
                starts.append(dq)
        attempts = [(dq, self.settings) for dq in starts]
        if self.settings.reuse_tangent:
            attempts += [(dq, replace(self.settings, reuse_tangent=False)) for dq in starts]
        for k, (dq, settings) in enumerate(attempts):
            try:
                new, stats = solve(dq, settings)
                break
            except ConvergenceError:
                if k == len(attempts) - 1:
                    raise
        del new._dq
        return new, stats
