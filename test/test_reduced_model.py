"""The reduced model's machinery on a small FE problem: a block, half muscle (Hill term with
force-velocity factor, viscosity), half fat, both with averaged nodal volumes, clamped at one
end and carried by a rigid plate at the other, loaded by a force and a torque on the plate."""
import numba
import numpy as np
import pytest

from eye_orbit_core.integrators import GeneralizedAlpha, NewtonSettings
from eye_orbit_core.materials import muscle, neo_hooke_from_E_nu
from eye_orbit_core.mesh import Mesh, box
from eye_orbit_core.problem import Problem
from eye_orbit_core.reduced import (ModelMismatchError, ReducedGeneralizedAlpha, ReducedModel, ReducedProblem,
                                    Sampling, ecsw, pod, train)
from eye_orbit_core.rigid import RigidBody, exp_so3

L, WIDTH, DT, STEPS = 0.02, 0.004, 1e-3, 20
TIGHT = NewtonSettings(rtol=1e-12, atol=0.0)


@pytest.fixture(autouse=True, scope="module")
def serial_kernels():
    """One numba thread: on a shared machine the parallel FE kernels of a 100-DOF problem
    spend their time waiting for each other."""
    k = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(k)


def block(viscosity=1.0, damping=0.0, gravity=None, loads=True, activation=True, cells=(4, 1, 1)):
    mesh = box(L, WIDTH, WIDTH, *cells, origin=(0.0, -WIDTH / 2, -WIDTH / 2))
    c = mesh.nodes[mesh.tets].mean(axis=1)
    mesh = Mesh(mesh.nodes, mesh.tets, np.where(c[:, 0] < L / 2, 0, 1), {"muscle": 0, "fat": 1}, None,
                mesh.node_sets, mesh.surface_sets)
    mesh.fibres[:] = (1.0, 0.0, 0.0)
    mus = muscle(17.92e3, 15.0, 1.0, 0.7866, kappa=100.0, density=1060.0, viscosity=viscosity, volumetric="nodal",
                 hill=(2e5, 0.5, 1.0, 3.0))
    fat = neo_hooke_from_E_nu(2000.0, 0.49, density=1000.0, volumetric="nodal", viscosity=viscosity)
    pb = Problem(mesh, {"muscle": mus, "fat": fat}, gravity=gravity, mass_damping=damping)
    pb.fix(mesh.node_sets["xmin"])
    pb.add_rigid_body(RigidBody("plate", mesh.node_sets["xmax"], 7.5e-3, 7.5e-3 * WIDTH ** 2 / 6, [L, 0.0, 0.0]))
    if loads:
        pb.add_body_torque("plate", lambda t: [2e-5 * np.sin(200 * t), 1e-5, 0.0])
        pb.add_body_force("plate", lambda t: [0.02, 0.01 * np.sin(300 * t), 0.0])
        pb.add_traction(mesh.surface_sets["ymax"], lambda t: [0.0, 20.0 * min(t / 0.01, 1.0), 0.0])
    if activation:
        pb.set_activation("muscle", lambda t: 0.1 + 0.3 * min(t / 0.01, 1.0))
    return pb.finalize()


def fe_run(pb, state, steps=STEPS, h=DT, rho_inf=0.8, settings=TIGHT):
    ga = GeneralizedAlpha(pb, rho_inf, settings)
    out = [state]
    for _ in range(steps):
        out.append(ga.advance(out[-1], h))
    return out


def rom_run(rp, state, steps=STEPS, h=DT, rho_inf=0.8, settings=TIGHT):
    ga = ReducedGeneralizedAlpha(rp, rho_inf, settings)
    out = [state]
    for _ in range(steps):
        out.append(ga.advance(out[-1], h))
    assert len(ga.last_stats) == 1 and ga.last_stats[0][1].iterations >= 1
    return out


_cache = {}


def fe_trajectory(cells=(4, 1, 1)):
    if cells not in _cache:
        pb = block(cells=cells)
        _cache[cells] = (pb, fe_run(pb, pb.initial_state()))
    return _cache[cells]


def moved_state(pb, rng):
    s = pb.initial_state(0.004)
    free = pb._free_mask
    s.u[free] = 2e-4 * rng.standard_normal(free.sum())
    s.bodies[0].c = 2e-4 * rng.standard_normal(3)
    s.bodies[0].R = exp_so3([0.1, -0.2, 0.15])
    s.v[:] = 1e-2 * rng.standard_normal(pb.n_dofs)
    s.vdot[:] = rng.standard_normal(pb.n_dofs)
    return s


def test_full_basis_residual_tangent_and_energies_are_the_fe_ones(rng):
    """Every term (elements, nodal volumes, projected mass with a rotated, spinning body, mass
    damping, gravity, tractions, body loads, geometric stiffness) against Problem.evaluate."""
    pb = block(damping=3.0, gravity=[0.0, -9.81, 0.0])
    s = moved_state(pb, rng)
    rp = ReducedProblem(pb, np.eye(pb.n_free), np.zeros((pb.mesh.n_nodes, 3)))
    rs = rp.reduce(s)
    cM, cV = 3e5, 600.0
    r, data, info = pb.evaluate(s, cM, cV)
    K = pb.matrix(data).toarray()
    rr, KK, ii = rp.evaluate(rs, cM, cV)
    assert np.abs(r - rr).max() <= 1e-13 * np.abs(r).max()
    assert np.abs(K - KK).max() <= 1e-13 * np.abs(K).max()
    assert abs(ii["energy"] - info["energy"]) <= 1e-14 * info["energy"]
    assert abs(rp.kinetic_energy(rs) - pb.kinetic_energy(s)) <= 1e-14 * pb.kinetic_energy(s)
    # the state round-trips
    back = rp.lift(rs)
    assert np.array_equal(back.u[pb._free_mask], s.u[pb._free_mask]) and np.array_equal(back.v, s.v)


def test_full_basis_reproduces_the_fe_trajectory_to_round_off():
    pb, fe = fe_trajectory()
    rp = ReducedProblem(pb, np.eye(pb.n_free), np.zeros((pb.mesh.n_nodes, 3)))
    rom = rom_run(rp, rp.reduce(fe[0]))
    scale = max(np.abs(s.u).max() for s in fe)
    assert scale > 1e-4, "the test is meant to move"
    for a, b in zip(fe, rom):
        lifted = rp.lift(b)
        assert np.abs(lifted.u[pb._free_mask] - a.u[pb._free_mask]).max() <= 1e-11 * scale
        assert np.abs(lifted.bodies[0].R - a.bodies[0].R).max() <= 1e-12
        assert np.abs(lifted.v - a.v).max() <= 1e-10 * np.abs(a.v).max() + 1e-300


def test_truncated_basis_error_falls_as_modes_are_added():
    pb, fe = fe_trajectory()
    rest = fe[0]
    S = np.stack([s.u[pb._free_mask] for s in fe], axis=1)
    errors, modes = [], []
    for tol in (1e-2, 1e-4, 1e-6, 1e-8):
        V, _ = pod(S, tol)
        rp = ReducedProblem(pb, V, rest.u)
        rom = rom_run(rp, rp.reduce(rest))
        errors.append(max(np.abs(rp.lift(b).u - a.u)[pb._free_mask].max() for a, b in zip(fe, rom)) / np.abs(S).max())
        modes.append(V.shape[1])
    assert modes == sorted(set(modes)), modes
    assert all(a > b for a, b in zip(errors, errors[1:])), f"modes {modes}: errors {errors}"
    assert errors[-1] < 1e-3, f"modes {modes}: errors {errors}"


def test_ecsw_weights_meet_the_tolerance_and_the_error_falls_with_it():
    pb, fe = fe_trajectory((6, 2, 2))
    S = np.stack([s.u[pb._free_mask] for s in fe], axis=1)
    V, _ = pod(S, 1e-6)
    full = ReducedProblem(pb, V, fe[0].u)
    snaps = [full.reduce(s) for s in fe]
    gal = rom_run(full, full.reduce(fe[0]))
    m, ng = len(pb.assembler.elements), len(pb.assembler.gV)
    errors, counts = [], []
    for tol in (1e-2, 1e-3, 1e-4):
        sampling, report = ecsw.train(full, snaps, tol)
        assert report.element_residual <= tol and report.group_residual <= tol
        assert np.all(sampling.element_weights > 0) and np.all(sampling.group_weights > 0)
        assert 0 < len(sampling.elements) < m and 0 < len(sampling.groups) < ng
        counts.append(len(sampling.elements) + len(sampling.groups))
        hr = ReducedProblem(pb, V, fe[0].u, sampling)
        # the sampled, weighted sum is what the fit weighted (inertia, loads and body terms
        # are the same in both problems, so the residuals differ by the fit's error)
        Ce, Cg = ecsw.unit_contributions(full, snaps[-1])
        fit_error = (Ce[sampling.elements].T @ sampling.element_weights + Cg[sampling.groups].T @ sampling.group_weights
                     - Ce.sum(axis=0) - Cg.sum(axis=0))
        diff = hr.evaluate(snaps[-1], want_K=False)[0] - full.evaluate(snaps[-1], want_K=False)[0]
        assert np.allclose(diff, fit_error, rtol=1e-8, atol=1e-10 * np.abs(Ce.sum(axis=0)).max())
        hyp = rom_run(hr, hr.reduce(fe[0]))
        errors.append(max(np.abs(hr.lift(b).u - full.lift(a).u).max() for a, b in zip(gal, hyp)) / np.abs(S).max())
    assert all(a > b for a, b in zip(errors, errors[1:])), f"errors {errors} with {counts} units of {m + ng}"
    assert all(a < b for a, b in zip(counts, counts[1:])), counts
    assert errors[-1] < 1e-2, f"errors {errors} with {counts} units of {m + ng}"


def energy_drift(run, energy):
    E = np.array([energy(s) for s in run])
    return np.abs(E - E[0]).max() / E[0], E


def test_without_damping_the_reduced_energy_is_conserved_like_the_fe():
    """rho_inf = 1, no viscosity, no loads, constant activation: a free vibration. The reduced
    energy (ECSW-weighted strain energy + projected kinetic energy) drifts as little as the FE's,
    and, like it, by O(h^2)."""
    pb = block(viscosity=0.0, loads=False, activation=False)
    s0 = pb.initial_state()
    vel = np.zeros_like(s0.u)
    vel[:, 1] = 1.0 * (pb.mesh.nodes[:, 0] / L) ** 2
    s0.v[:pb.n_free] = vel[pb._free_mask]
    T, newton = 0.02, NewtonSettings(rtol=1e-10)  # about two periods of the lowest mode
    fe = {n: fe_run(pb, s0, n, T / n, 1.0, newton) for n in (10, 20)}
    fe_energy = lambda s: pb.kinetic_energy(s) + pb.evaluate(s, dynamic=False, want_K=False)[2]["energy"]  # noqa: E731
    d_fe = {n: energy_drift(run, fe_energy)[0] for n, run in fe.items()}
    S = np.stack([s.u[pb._free_mask] for s in fe[20]], axis=1)
    V, _ = pod(S, 1e-6)
    full = ReducedProblem(pb, V, s0.u)
    sampling, _ = ecsw.train(full, [full.reduce(s) for s in fe[20]], 1e-3)
    hr = ReducedProblem(pb, V, s0.u, sampling)
    assert len(sampling.elements) < len(pb.assembler.elements)
    rom_energy = lambda s: hr.kinetic_energy(s) + hr.strain_energy(s)  # noqa: E731
    d_rom = {}
    for n in (10, 20):
        run = rom_run(hr, hr.reduce(s0), n, T / n, 1.0, newton)
        d_rom[n], E = energy_drift(run, rom_energy)
    assert max(hr.strain_energy(s) for s in run) > 0.3 * E[0], "the vibration should exchange kinetic and strain energy"
    assert d_rom[20] < 1e-2 and d_rom[20] < 3 * d_fe[20], (d_rom, d_fe)
    assert 3.0 < d_rom[10] / d_rom[20] < 5.0, \
        f"drift ratio h / (h/2): {d_rom[10] / d_rom[20]:.2f} (FE {d_fe[10] / d_fe[20]:.2f})"


def test_reduced_model_file_round_trip_and_model_hash_check(tmp_path):
    pb, fe = fe_trajectory()
    model = train(pb, fe, fe[0], energy_tol=1e-6, ecsw_tol=1e-3, stretch_regions=("muscle",),
                  metadata={"model_hash": "abc123", "parameter_set": "test", "training": ["block, 20 steps"]})
    path = tmp_path / "rom.npz"
    model.save(path)
    back = ReducedModel.load(path, model_hash="abc123")
    assert back.metadata["parameter_set"] == "test" and back.metadata["modes"] == model.r
    assert back.metadata["ecsw"]["element_residual"] <= 1e-3
    a, b = model.problem_for(pb), back.problem_for(pb, "abc123")
    s = a.reduce(fe[-1])
    ra, Ka, _ = a.evaluate(s, 1e5, 300.0)
    rb, Kb, _ = b.evaluate(s, 1e5, 300.0)
    assert np.array_equal(ra, rb) and np.array_equal(Ka, Kb)
    assert np.array_equal(back.rest_state().bodies[0].R, fe[0].bodies[0].R)
    assert back.stretch_for(b, "muscle")(s) == model.stretch_for(a, "muscle")(s) != 1.0
    with pytest.raises(KeyError, match="no stretch weights for 'fat'"):
        back.stretch_for(b, "fat")
    with pytest.raises(ModelMismatchError, match="eye-orbit rom train"):
        ReducedModel.load(path, model_hash="fff000")
    with pytest.raises(ValueError, match="not readable"):
        ReducedModel.load(tmp_path / "missing.npz")


def test_bad_input_is_refused():
    pb = block()
    with pytest.raises(ValueError, match="basis must be"):
        ReducedProblem(pb, np.eye(3), np.zeros((pb.mesh.n_nodes, 3)))
    with pytest.raises(ValueError, match="orthonormal"):
        ReducedProblem(pb, 2.0 * np.eye(pb.n_free), np.zeros((pb.mesh.n_nodes, 3)))
    with pytest.raises(ValueError, match="non-negative"):
        Sampling([0, 1], [1.0, -0.5])


def test_muscle_outputs_from_the_reduced_state():
    """Section force from the straddling elements only equals the FE sum over the whole muscle
    (EyeModel.muscle_forces' definition); the ECSW stretch mean follows the exact one."""
    from eye_orbit_core.assembly import Assembler
    from eye_orbit_core.assembly import fibre_stretch
    from eye_orbit_core.reduced.outputs import SectionForce, StretchWeights, region_elements
    pb, fe = fe_trajectory((6, 2, 2))
    rp = ReducedProblem(pb, np.eye(pb.n_free), np.zeros((pb.mesh.n_nodes, 3)))
    distal = np.flatnonzero(pb.mesh.nodes[:, 0] > 0.3 * L)
    muscle_el = region_elements(pb, "muscle")
    section = SectionForce(rp, muscle_el, distal)
    assert len(section.cut) < len(muscle_el) / 2
    m_asm = Assembler(pb.mesh, {"muscle": pb.assembler.materials["muscle"]})
    for s in fe[1::5]:
        act = pb.activation_at(s.t)[muscle_el]
        m_asm.activation[:] = act
        u, v, _ = pb.node_fields(s, dynamic=True)
        f, _, _ = m_asm.assemble(u, v, np.zeros_like(u), want_K=False)
        exact = f[distal].sum(axis=0)
        got = section(rp.reduce(s), act[0])
        assert np.linalg.norm(got - exact) <= 1e-10 * np.linalg.norm(exact), (got, exact)
    # stretch: trained on half the states, checked on all
    S = np.stack([s.u[pb._free_mask] for s in fe], axis=1)
    V, _ = pod(S, 1e-8)
    red = ReducedProblem(pb, V, fe[0].u)
    weights = StretchWeights.train(red, muscle_el, [red.reduce(s) for s in fe[::2]], tol=1e-4)
    assert len(weights.elements) < len(muscle_el)
    asm = pb.assembler
    exact, got = [], []
    for s in fe:
        u, _, _ = pb.node_fields(s, dynamic=False)
        lam = fibre_stretch(u, asm.tets[muscle_el], asm.dN[muscle_el], asm.fibre[muscle_el])
        exact.append(np.sum(lam * asm.V0[muscle_el]) / asm.V0[muscle_el].sum())
        got.append(weights(red.reduce(s)))
    change = np.abs(np.array(exact) - 1.0).max()
    assert change > 1e-3, "the muscle should stretch"
    # the fit's tolerance is relative to the largest change; untrained states get 10x margin
    assert np.abs(np.array(got) - exact).max() <= 1e-3 * change, (got, exact)


def test_dense_solver_factors_definite_shifts_or_falls_back_on_indefinite(rng):
    from eye_orbit_core.reduced import DenseSymmetricSolver
    Q, _ = np.linalg.qr(rng.standard_normal((8, 8)))
    b = rng.standard_normal(8)
    spd = Q @ np.diag(np.linspace(1.0, 10.0, 8)) @ Q.T
    indefinite = Q @ np.diag(np.r_[-0.5, np.linspace(1.0, 10.0, 7)]) @ Q.T
    s = DenseSymmetricSolver()
    assert np.allclose(spd @ s.solve(spd, b, "t"), b) and s.has_factor("t") and not s.has_factor("other")
    assert np.allclose(s.resolve(b), s.solve(spd, b, "t"))
    exact = DenseSymmetricSolver(shift_indefinite=False)
    assert np.allclose(indefinite @ exact.solve(indefinite, b), b) and exact.fallbacks == 1
    shifted = DenseSymmetricSolver(shift_indefinite=True)
    x = shifted.solve(indefinite, b)
    assert shifted.shifted == 1 and not np.allclose(indefinite @ x, b)
    s_used = next(lv for lv in (1e-3, 1e-2, 1e-1, 1.0)
                  if np.all(np.linalg.eigvalsh(indefinite + lv * np.diag(np.abs(np.diag(indefinite)))) > 0))
    assert np.allclose((indefinite + s_used * np.diag(np.abs(np.diag(indefinite)))) @ x, b)


def test_tangent_without_volume_hessians_drops_only_the_pressure_term(rng):
    """volume_hessian=False leaves the residual as it is and drops sum_g U'(J_g) grad^2(V_g J_g)
    from the tangent. Checked along a random tissue direction d: d^T (K_exact - K_lean) d equals
    sum_g U'_g times the second derivative of V_g J_g along d, which a central difference gives
    exactly (an element's volume is cubic in its node displacements)."""
    from eye_orbit_core.material_kernels import volumetric
    pb = block()
    V = np.eye(pb.n_free)
    exact = ReducedProblem(pb, V, np.zeros((pb.mesh.n_nodes, 3)))
    lean = ReducedProblem(pb, V, np.zeros((pb.mesh.n_nodes, 3)), volume_hessian=False)
    s = exact.reduce(moved_state(pb, rng))
    r0, K0, _ = exact.evaluate(s, 3e5, 600.0)
    r1, K1, _ = lean.evaluate(s, 3e5, 600.0)
    assert np.array_equal(r0, r1)
    asm = pb.assembler

    def group_volumes(q):
        t = s.copy()
        t.q = q
        u = exact.lift(t).u
        F = np.eye(3)[None] + np.einsum("mai,maJ->miJ", u[asm.tets], asm.dN)
        vol = 0.25 * asm.V0 * np.linalg.det(F)
        return np.array([vol[exact.g_el[exact.g_ptr[g]:exact.g_ptr[g + 1]]].sum() for g in range(len(exact.gV))])

    d = rng.standard_normal(exact.r)
    vj = group_volumes(s.q)
    dU = np.array([volumetric(exact.gcode[g], exact.gparams[g], vj[g] / exact.gV[g])[1] for g in range(len(vj))])
    eps = 1e-4
    second = (group_volumes(s.q + eps * d) - 2 * vj + group_volumes(s.q - eps * d)) / eps ** 2
    expected = dU @ second
    got = d @ (K0 - K1)[:exact.r, :exact.r] @ d
    assert abs(expected) > 1e-6 * abs(d @ K0[:exact.r, :exact.r] @ d), "the dropped term should not be negligible here"
    assert abs(got - expected) <= 1e-6 * abs(expected), (got, expected)


def test_held_time_serves_activations_once_per_step_and_only_for_that_time():
    """Inside holding_time(t) the activations at t are evaluated once (what a step's Newton
    iterations share); another time, or the same time outside the block, is evaluated anew."""
    pb = block()
    calls = []
    pb.set_activation("muscle", lambda t: calls.append(t) or 0.1 + 10.0 * t)
    rp = ReducedProblem(pb, np.eye(pb.n_free), np.zeros((pb.mesh.n_nodes, 3)))
    s = rp.reduce(pb.initial_state(0.002))
    outside = rp.evaluate(s, want_K=False)[0]
    with rp.holding_time(0.002):
        n = len(calls)
        inside = [rp.evaluate(s, want_K=False)[0] for _ in range(3)]
        assert len(calls) == n + 1
        later = s.copy()
        later.t = 0.003
        moved_on = rp.evaluate(later, want_K=False)[0]
        assert len(calls) == n + 2 and not np.array_equal(moved_on, outside)
    assert all(np.array_equal(r, outside) for r in inside)
    rp.evaluate(s, want_K=False)
    assert len(calls) == n + 3


def test_trained_section_weights_give_the_tension_from_a_few_elements(tmp_path):
    """SectionForce.train: a weighted subset of the straddling elements, fitted on every other
    state of a trajectory, gives the exact section force on all of them (the fit's tolerance,
    relative to each state's force, with a 10x margin for the states it did not see); the
    model file keeps the weights."""
    from eye_orbit_core.reduced.outputs import SectionForce, region_elements
    pb, fe = fe_trajectory((6, 2, 2))
    S = np.stack([s.u[pb._free_mask] for s in fe], axis=1)
    V, _ = pod(S, 1e-8)
    red = ReducedProblem(pb, V, fe[0].u)
    distal = np.flatnonzero(pb.mesh.nodes[:, 0] > 0.3 * L)
    muscle_el = region_elements(pb, "muscle")
    states = [red.reduce(s) for s in fe]
    acts = [float(pb.activation_at(s.t)[muscle_el][0]) for s in fe]
    exact = SectionForce(red, muscle_el, distal)
    tol = 1e-3
    fitted = SectionForce.train(red, muscle_el, distal, states[::2], acts[::2], tol=tol)
    assert 0 < len(fitted.cut_elements) < len(exact.cut_elements)
    assert np.all(fitted.weights > 0)
    for s, a in zip(states, acts):
        f = exact(s, a)
        assert np.linalg.norm(fitted(s, a) - f) <= 10 * tol * np.linalg.norm(f) * np.sqrt(len(states)), (s.t, f)
    # the per-element parts sum to the exact force
    parts = np.zeros((len(exact.cut_elements), 3))
    f = exact(states[-1], acts[-1], parts)
    assert np.allclose(parts.sum(axis=0), f, rtol=1e-12, atol=0)
    with pytest.raises(ValueError, match="straddle"):
        SectionForce(red, muscle_el, distal, cut=muscle_el[:3], weights=np.ones(3))
    model = train(pb, fe, fe[0], energy_tol=1e-8, ecsw_tol=1e-2, ecsw_every=4,
                  sections={"muscle": (muscle_el, distal, acts)}, section_tol=tol)
    path = tmp_path / "rom.npz"
    model.save(path)
    back = ReducedModel.load(path)
    rp = back.problem_for(pb)
    s = rp.reduce(fe[-1])
    assert np.array_equal(back.section_for(rp, "muscle", muscle_el, distal)(s, acts[-1]),
                          model.section_for(model.problem_for(pb), "muscle", muscle_el, distal)(s, acts[-1]))
    assert len(back.sections["muscle"][0]) < len(exact.cut_elements)
    # a region without trained weights: the exact sum
    assert len(back.section_for(rp, "other", muscle_el, distal).cut_elements) == len(exact.cut_elements)


def test_secant_solver_learns_the_tangent_and_newton_needs_fewer_factorizations():
    """Broyden's update makes the kept inverse satisfy the secant equation H y = s, and on a
    nonlinear system with a stale tangent modified Newton with it reaches the same root with
    fewer refactorizations than without."""
    from eye_orbit_core.integrators import newton
    from eye_orbit_core.reduced import DenseSymmetricSolver, SecantSolver
    rng = np.random.default_rng(3)
    Q, _ = np.linalg.qr(rng.standard_normal((6, 6)))
    A = Q @ np.diag(np.linspace(1.0, 4.0, 6)) @ Q.T
    b = rng.standard_normal(6)

    def res(x):
        return A @ x + 0.5 * x ** 3 - b

    def jac(x):
        return A + np.diag(1.5 * x ** 2)

    s = SecantSolver()
    x0 = np.zeros(6)
    s.solve(jac(x0), res(x0), "t")
    step = 0.3 * rng.standard_normal(6)
    y = res(x0 + step) - res(x0)
    s.observe(step, y)
    assert np.allclose(s.resolve(y), step, rtol=1e-10, atol=1e-12) and s.updates == 1

    class Vec:
        length_scale = 1.0

        @staticmethod
        def matrix(data):
            return data

    class State:
        def __init__(self, x):
            self.x = x

    def evaluate(st, want_K=True):
        return res(st.x), (jac(st.x) if want_K else None), {"node_forces": b, "energy": 0.0}

    def build(st, dd):
        return State(st.x + dd)

    settings = NewtonSettings(rtol=1e-12, increment_tol=1e-12, reuse_tangent=True, reuse_ratio=0.5,
                              max_iterations=60, line_search=False)
    roots, facts = {}, {}
    for name, solver in (("dense", DenseSymmetricSolver()), ("secant", SecantSolver())):
        solver.solve(jac(x0), res(x0), "t")  # a stale tangent, kept from "an earlier step"
        solver.factorizations = 0
        st, stats = newton(Vec, State(x0 + 0.8), evaluate, build, solver, settings, tag="t")
        roots[name], facts[name] = st.x, solver.factorizations
    assert np.linalg.norm(res(roots["secant"])) <= 1e-10
    assert np.allclose(roots["secant"], roots["dense"], atol=1e-9)
    assert facts["secant"] < facts["dense"], facts


def test_newton_tolerance_is_relative_to_the_problems_force_scale():
    """info["force_scale"] replaces the node-force norm as the residual tolerance's scale (a
    reduced model's projected forces balance and carry no reactions): a larger scale stops
    Newton earlier on the same problem."""
    from eye_orbit_core.integrators import newton
    from eye_orbit_core.reduced import DenseSymmetricSolver

    class Vec:
        length_scale = 1.0

        @staticmethod
        def matrix(data):
            return data

    def run(scale):
        def evaluate(x, want_K=True):
            info = {"node_forces": np.zeros(1), "energy": 0.0}
            if scale is not None:
                info["force_scale"] = scale
            return np.array([x[0] + x[0] ** 3 - 1.0]), np.array([[1.0 + 3 * x[0] ** 2]]), info
        settings = NewtonSettings(rtol=1e-6, increment_tol=1.0, line_search=False)
        return newton(Vec, np.array([3.0]), evaluate, lambda x, dd: x + dd, DenseSymmetricSolver(), settings)[1]
    tight, loose = run(None), run(1e4)
    assert loose.iterations < tight.iterations
    assert loose.residuals[-1] <= 1e-6 * 1e4 < loose.residuals[-2]


def test_training_leaves_out_snapshots_whose_projection_crushes_an_element():
    """min_volume_ratio is det F (a uniform stretch: lambda^3); a projection that crushes an
    element far beyond the FE state (here: a basis that cannot hold the state's local
    compression) is left out of the weights' fit, a faithful one is kept."""
    from eye_orbit_core.reduced.train import _faithful, min_volume_ratio
    pb, fe = fe_trajectory()
    s = fe[0].copy()
    s.u = 0.1 * pb.mesh.nodes  # x -> 1.1 x on the free nodes, the plate's nodes carried at its pose
    s.u[~pb._free_mask.reshape(-1, 3).any(axis=1)] = 0.0
    full = ReducedProblem(pb, np.eye(pb.n_free), np.zeros((pb.mesh.n_nodes, 3)))
    assert min_volume_ratio(pb, fe[0]) == pytest.approx(1.0)
    keep, _, dropped = _faithful(full, fe, list(range(len(fe))))
    assert keep == list(range(len(fe))) and dropped == 0  # the full basis reproduces every state
    # a basis expanded about a crushed state (one node pushed 90 % across its element) with one
    # mode that cannot undo it: the crushed state projects onto itself (kept), the undeformed
    # one onto the crushed shape (left out)
    crushed = fe[0].copy()
    n = pb.mesh.n_nodes
    free_nodes = np.flatnonzero(pb._free_mask.reshape(n, 3).all(axis=1))
    node = free_nodes[0]
    e = np.flatnonzero((pb.assembler.tets == node).any(axis=1))[0]
    crushed.u = crushed.u.copy()
    crushed.u[node, 0] += 0.9 * np.ptp(pb.mesh.nodes[pb.assembler.tets[e], 0])
    assert min_volume_ratio(pb, crushed) < 0.5
    V = np.zeros((pb.n_free, 1))
    V[int(pb.red[free_nodes[-1], 0]), 0] = 1.0  # x of another node
    one = ReducedProblem(pb, V, crushed.u)
    keep, snaps, dropped = _faithful(one, [crushed, fe[0]], [0, 1])
    assert keep == [0] and dropped == 1
    assert np.array_equal(snaps[0].q, one.reduce(crushed).q)


def test_ecsw_rows_count_alike_whatever_a_few_violent_snapshots_do():
    """Each snapshot's rows are divided by its own force (floored at 1e-3 of the median): one
    snapshot a million times stronger than the others does not shrink theirs, a vanishing one
    is floored."""
    from eye_orbit_core.reduced.ecsw import snapshot_divisors
    d = snapshot_divisors([1.0, 2.0, 1.5, 1e6, 1e-9])
    assert np.allclose(d[:4], [1.0, 2.0, 1.5, 1e6])
    assert d[4] == pytest.approx(1e-3 * 1.5)
    assert np.all(snapshot_divisors([0.0, 0.0]) == 1.0)
