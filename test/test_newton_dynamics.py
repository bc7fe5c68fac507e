"""Newton's quadratic convergence, generalized-alpha accuracy and energy behaviour, step cutting."""
from dataclasses import replace

import numpy as np
import pytest

from eye_orbit_core.integrators import ConvergenceError, GeneralizedAlpha, NewtonSettings, StaticSolver
from eye_orbit_core.materials import neo_hooke
from eye_orbit_core.mesh import Mesh, box, perturb
from eye_orbit_core.problem import Problem
from eye_orbit_core.rigid import RigidBody, log_so3


# ------------------------------------------------------------------ (a) Newton
def test_newton_converges_quadratically():
    mesh = perturb(box(0.01, 0.01, 0.01, 2, 2, 2), 0.2, seed=1)
    pb = Problem(mesh, {"all": neo_hooke(1.0e4, 5.0e4)})
    pb.fix(mesh.node_sets["xmin"], [0])
    pb.fix([0], [0, 1, 2])
    pb.fix(mesh.nodes_where(lambda x: (x[:, 0] == 0) & (x[:, 1] == 0) & (x[:, 2] > 0)), [1])
    pb.add_traction(mesh.surface_sets["xmax"], [4.0e3, 1.0e3, 0.0])  # ~30% stretch plus shear
    sol = StaticSolver(pb, NewtonSettings(rtol=1e-14, atol=0.0))
    s = sol.solve(pb.initial_state(), 1.0, steps=1)
    assert sol.cuts_total == 0 and len(sol.history) == 1
    r = np.array(sol.history[0][1].residuals)
    assert len(r) >= 4, f"too easy a problem to see the rate: {r}"
    assert np.abs(s.u).max() > 1e-3
    rho = r / r[0]
    tail = [(k, rho[k], rho[k + 1]) for k in range(len(rho) - 1) if rho[k] < 1e-2 and rho[k + 1] > 1e-12]
    assert tail, f"no iterations in the asymptotic range: {rho}"
    for k, a, b in tail:
        assert b <= 10.0 * a ** 2, f"iteration {k}: r_k+1/r_0 = {b:.2e} > 10 (r_k/r_0)^2 = {10 * a * a:.2e}; {rho}"
        assert b < 1e-3 * a, f"iteration {k}: ratio {b / a:.2e}; {rho}"


# -------------------------------------------------------------- (b) accuracy
def free_body_problem(I=2.0, tau0=0.5, w=3.0, axis=(0.0, 0.0, 1.0)):
    mesh = Mesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]), np.array([[0, 1, 2, 3]]))
    pb = Problem(mesh, {})
    pb.add_rigid_body(RigidBody("b", [0, 1, 2, 3], 1.0, I, np.zeros(3)))
    ax = np.asarray(axis) / np.linalg.norm(axis)
    pb.add_body_torque("b", lambda t: tau0 * np.sin(w * t) * ax)
    return pb, ax


def rotation_error(rho_inf, n, T=2.0, I=2.0, tau0=0.5, w=3.0, axis=(0.0, 0.0, 1.0)):
    pb, ax = free_body_problem(I, tau0, w, axis)
    s = pb.initial_state()
    ga = GeneralizedAlpha(pb, rho_inf=rho_inf)
    for _ in range(n):
        s = ga.advance(s, T / n)
    exact = tau0 / (I * w ** 2) * (w * T - np.sin(w * T))
    phi = log_so3(s.bodies[0].R)
    return float(np.linalg.norm(phi - exact * ax)), float(np.linalg.norm(s.bodies[0].c))


@pytest.mark.parametrize("rho_inf", [1.0, 0.8])
def test_generalized_alpha_is_second_order(rho_inf):
    e1, c1 = rotation_error(rho_inf, 20, axis=(1.0, 2.0, 2.0))
    e2, c2 = rotation_error(rho_inf, 40, axis=(1.0, 2.0, 2.0))
    assert 3.5 < e1 / e2 < 4.5, f"rho_inf={rho_inf}: errors {e1:.3e} (h), {e2:.3e} (h/2), ratio {e1 / e2:.3f}"
    exact = 0.5 / (2.0 * 9.0) * (6.0 - np.sin(6.0))
    assert e2 < 5e-3 * exact, f"error {e2:.2e} on an angle of {exact:.3f} rad with 40 steps"
    assert c1 == 0.0 and c2 == 0.0, "a pure torque moved the centre"


# ---------------------------------------------------------------- (c) energy
def vibrating_block(viscosity=0.0, amplitude=2.0):
    mesh = box(0.01, 0.002, 0.002, 4, 1, 1)
    pb = Problem(mesh, {"all": neo_hooke(1.0e4, 5.0e4, density=1000.0, viscosity=viscosity)})
    pb.fix(mesh.node_sets["xmin"])
    s = pb.initial_state()
    free = pb.red >= 0
    vel = np.zeros_like(s.u)
    vel[:, 1] = amplitude * (mesh.nodes[:, 0] / 0.01) ** 2  # at u = 0, f_int = 0: vdot = 0 is consistent
    s.v[pb.red[free]] = vel[free]
    return pb, s


def energy_history(rho_inf, n, T=0.02, viscosity=0.0, amplitude=2.0):
    pb, s = vibrating_block(viscosity, amplitude)
    ga = GeneralizedAlpha(pb, rho_inf=rho_inf)

    def energy(st):
        return pb.kinetic_energy(st) + pb.evaluate(st, dynamic=False, want_K=False)[2]["energy"]

    E = [energy(s)]
    umax = 0.0
    for _ in range(n):
        s = ga.advance(s, T / n)
        E.append(energy(s))
        umax = max(umax, np.abs(s.u).max())
    return np.array(E), umax


def test_energy_conserved_with_rho_inf_1_and_drift_is_h2():
    E1, umax = energy_history(1.0, 50)
    E2, _ = energy_history(1.0, 100)
    assert umax > 5e-3, f"the test is meant to be nonlinear (max |u| = {umax:.2e} m on a 10 mm beam)"
    d1, d2 = np.abs(E1 - E1[0]).max() / E1[0], np.abs(E2 - E2[0]).max() / E2[0]
    assert d1 < 1e-2, f"energy drift {d1:.2e} with 50 steps"
    assert 3.5 < d1 / d2 < 4.5, f"drifts {d1:.3e} (h), {d2:.3e} (h/2): ratio {d1 / d2:.2f}"


@pytest.mark.parametrize("rho_inf", [1.0, 0.8])
def test_energy_decreases_monotonically_with_viscosity(rho_inf):
    E, _ = energy_history(rho_inf, 50, viscosity=0.05, amplitude=0.2)
    dE = np.diff(E)
    assert np.all(dE < 0), f"energy rose in {np.sum(dE >= 0)} steps, max rise {dE.max() / E[0]:.2e} E0"
    assert E[-1] < 0.995 * E[0]


def test_energy_decreases_with_rho_inf_05():
    """Numerical dissipation: the physical energy is not the algorithm's Lyapunov function, so a
    step may raise it slightly (measured ~7e-6 E0); overall it must fall, and much more than it rises."""
    E, _ = energy_history(0.5, 50, amplitude=0.2)
    dE = np.diff(E)
    assert E[-1] < 0.99 * E[0], f"energy only fell to {E[-1] / E[0]:.4f} E0"
    assert dE.max() < 1e-4 * E[0], f"energy rose by {dE.max() / E[0]:.2e} E0 in one step"
    # the energy lost over every window of 10 steps is positive
    assert np.all(E[10::10] < E[:-10:10]), f"{E[::10] / E[0]}"


# ---------------------------------------------------------- (d) step cutting
def test_step_cutting_completes_and_matches_the_same_small_steps():
    H = 0.004
    pb, s0 = vibrating_block()
    ga = GeneralizedAlpha(pb, rho_inf=0.8, settings=NewtonSettings(max_iterations=4))
    s_cut = ga.advance(s0, H)
    hs = [h for h, _ in ga.last_stats]
    assert len(hs) > 1, "no step cut happened: the test does not exercise cutting"
    assert abs(sum(hs) - H) < 1e-15 and abs(s_cut.t - H) < 1e-15
    assert all(st.iterations <= 4 for _, st in ga.last_stats)
    # the same sub-step sequence done by hand with a generous Newton budget
    pb2, s = vibrating_block()
    ref = GeneralizedAlpha(pb2, rho_inf=0.8)
    for h in hs:
        s = ref.advance(s, h)
        assert len(ref.last_stats) == 1
    diff = np.abs(s.u - s_cut.u).max() / np.abs(s.u).max()
    assert diff < 1e-7, f"cut steps vs identical manual steps: rel diff {diff:.2e}"
    # and uniform small steps agree to discretization accuracy: the cut run (a mix of h_min and
    # 2 h_min) is closer to uniform h_min than uniform 2 h_min is. Compared on the end face's mean
    # displacement (the resolved low modes; this coarse beam's highest modes, omega h > 1, are not)
    hmin = min(hs)
    assert max(hs) <= 2 * hmin + 1e-15
    tip = pb.mesh.node_sets["xmax"]

    def uniform(h):
        pb3, st = vibrating_block()
        g = GeneralizedAlpha(pb3, rho_inf=0.8)
        for _ in range(int(round(H / h))):
            st = g.advance(st, h)
        return st.u[tip].mean(axis=0)

    u1, u2, uc = uniform(hmin), uniform(2 * hmin), s_cut.u[tip].mean(axis=0)
    d_cut = np.linalg.norm(uc - u1) / np.linalg.norm(u1)
    d_2h = np.linalg.norm(u2 - u1) / np.linalg.norm(u1)
    assert d_cut <= d_2h, f"cut steps vs uniform h_min: {d_cut:.2e}; uniform 2 h_min vs h_min: {d_2h:.2e}"


def test_hopeless_step_raises_convergence_error():
    pb, s0 = vibrating_block()
    ga = GeneralizedAlpha(pb, rho_inf=0.8, settings=NewtonSettings(max_iterations=1), max_cuts=2)
    with pytest.raises(ConvergenceError, match="did not converge"):
        ga.advance(s0, 0.004)


def test_static_solver_hopeless_raises():
    mesh = box(0.01, 0.002, 0.002, 4, 1, 1)
    pb = Problem(mesh, {"all": neo_hooke(1.0e4, 5.0e4)})
    pb.fix(mesh.node_sets["xmin"])
    pb.add_traction(mesh.surface_sets["xmax"], [0.0, 1.0e3, 0.0])
    with pytest.raises(ConvergenceError):
        StaticSolver(pb, NewtonSettings(max_iterations=1), max_cuts=2).solve(pb.initial_state(), 1.0, steps=1)


def test_a_kept_tangent_too_slow_for_the_iteration_limit_is_rescued_by_fresh_ones():
    """Modified Newton with a kept tangent converges linearly; when that is too slow for the
    iteration limit, the step is solved again with a fresh tangent every iteration before it is
    cut (the FE eye needed it under commands that jump every step: docs/validation.md)."""
    H, LIMIT = 0.004, 12
    # reuse_ratio near 1: the kept tangent is reused as long as the residual falls at all
    kept = NewtonSettings(max_iterations=LIMIT, reuse_tangent=True, reuse_ratio=0.999)
    pb, s0 = vibrating_block()
    unlimited = GeneralizedAlpha(pb, rho_inf=0.8, settings=replace(kept, max_iterations=100), max_cuts=0)
    unlimited.advance(s0, H)
    needed = unlimited.last_stats[0][1].iterations
    assert needed > LIMIT, f"the kept tangent needs only {needed} iterations: nothing to rescue"
    pb, s0 = vibrating_block()
    ga = GeneralizedAlpha(pb, rho_inf=0.8, settings=kept)
    s = ga.advance(s0, H)
    assert len(ga.last_stats) == 1, f"the step was cut: {[h for h, _ in ga.last_stats]}"
    st = ga.last_stats[0][1]
    assert 1 < st.iterations <= LIMIT and st.factorizations == st.iterations, st  # fresh every iteration
    pb2, s2 = vibrating_block()
    ref = GeneralizedAlpha(pb2, rho_inf=0.8).advance(s2, H)
    diff = np.abs(ref.u - s.u).max() / np.abs(ref.u).max()
    assert diff < 1e-7, f"rescued step vs a generous Newton: rel diff {diff:.2e}"
