"""Tension-only muscle cables (eye_orbit_core.cable) and the obliques built from them
(eye_orbit_core.obliques): the 1-D law against the recti's material, gradient and tangents against finite differences (straight and wrapped paths, with velocity),
slack cables, the Problem hook, closed forms (weights on strings over pulleys, a drum with two
ropes), energy conservation in undamped dynamics, and the obliques' anatomy in both eyes."""
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.optimize import brentq

from eye_orbit_core.anatomy import to_orbit
from eye_orbit_core.cable import CableLaw, MuscleCable
from eye_orbit_core.integrators import GeneralizedAlpha, NewtonSettings, StaticSolver
from eye_orbit_core.materials import muscle_from_set
from eye_orbit_core.mesh import Mesh
from eye_orbit_core.obliques import OBLIQUES, add_oblique_cables, oblique_cables
from eye_orbit_core.problem import Problem
from eye_orbit_core.rigid import RigidBody, exp_so3

SO, IO = OBLIQUES["SO"], OBLIQUES["IO"]  # reference_values.yaml path points, right eye frame
F_MAX_SO, F_MAX_IO = SO["max_force_N"], IO["max_force_N"]
LAW = CableLaw.from_set("calibrated", F_MAX_SO)


def oblique(data, law=LAW, **kwargs):
    o, p, i = (to_orbit(data[k], "left") for k in ("origin", "pulley", "insertion"))
    return MuscleCable("oblique", o, [p], i, np.zeros(3), law, **kwargs)


def step(c, R, dq):
    """The Problem's update: c += dc, R <- R exp(dtheta)."""
    return c + dq[:3], R @ exp_so3(dq[3:])


def central(fn, x0, h):
    """Columns d fn / d x_j by central differences, fn(x) for x = x0 +- h e_j."""
    cols = []
    for j in range(len(x0)):
        e = np.zeros(len(x0))
        e[j] = h
        cols.append((np.asarray(fn(x0 + e)) - np.asarray(fn(x0 - e))) / (2 * h))
    return np.array(cols).T


# --------------------------------------------------------------- the law
def test_law_is_the_recti_material_in_uniaxial_tension():
    mat = muscle_from_set("calibrated")
    assert LAW.max_force == pytest.approx(F_MAX_SO, rel=1e-12)
    for lam in (1.02, 1.1, 1.25):
        for a in (0.0, 0.4, 1.0):
            T = LAW.tension(lam * LAW.fibre_length, 0.0, a)[0]
            ref = LAW.area * mat.uniaxial_nominal_stress(lam, a)
            assert T == pytest.approx(ref, rel=1e-9), f"lambda {lam}, a {a}: cable {T:.6g} N, material {ref:.6g} N"


def test_law_derivatives_and_energy_match_finite_differences():
    law = LAW.with_lengths(0.05, tendon_length=0.02)
    for ell in (0.0505, 0.053, 0.056):
        for rate in (-0.2, 0.0, 0.15):
            T, dl, dr, _ = law.tension(ell, rate, 0.6)
            h = 1e-8
            assert dl == pytest.approx((law.tension(ell + h, rate, 0.6)[0] - law.tension(ell - h, rate, 0.6)[0])
                                       / (2 * h), rel=1e-6)
            # small step: f_V's curvature jumps at rate 0 (its slope is continuous)
            assert dr == pytest.approx((law.tension(ell, rate + 1e-9, 0.6)[0] - law.tension(ell, rate - 1e-9, 0.6)[0])
                                       / 2e-9, rel=1e-6)
        # the energy's l-derivative is the tension at rest (f_V = 1)
        dE = (law.tension(ell + h, 0.0, 0.6)[3] - law.tension(ell - h, 0.0, 0.6)[3]) / (2 * h)
        assert dE == pytest.approx(law.tension(ell, 0.0, 0.6)[0], rel=1e-6)
    # shortening lowers and lengthening raises the active tension (Hill's force-velocity)
    assert law.tension(0.053, -0.2, 0.6)[0] < law.tension(0.053, 0.0, 0.6)[0] < law.tension(0.053, 0.2, 0.6)[0]


def test_bad_law_input_is_named():
    with pytest.raises(ValueError, match="area"):
        CableLaw(1.0, 1.0, 1.0, 0.5, 1e5, 0.15, 1.05, 20.0, 0.0)
    with pytest.raises(ValueError, match="max_force"):
        CableLaw.from_set("calibrated", -1.0)
    with pytest.raises(ValueError, match="tendon length"):
        LAW.with_lengths(0.01, tendon_length=0.02)
    with pytest.raises(ValueError, match="inside the wrapping sphere"):
        MuscleCable("x", [0.1, 0, 0], [[0.005, 0, 0]], [0.01, 0, 0], np.zeros(3), LAW)


# -------------------------------------------------------------- tangents
def straight_cable(**kwargs):
    """Pulley at 30 mm, insertion 40 deg off the pulley direction on a 12 mm sphere (tangent
    angle acos(0.4) = 66 deg): the last segment is straight."""
    ins = 0.012 * np.array([np.cos(0.7), np.sin(0.7), 0.0])
    return MuscleCable("straight", [0.03, -0.03, 0.01], [[0.03, 0.0, 0.0]], ins, np.zeros(3), LAW, **kwargs)


CASES = {"SO wrapped": lambda **kw: oblique(SO, **kw), "IO wrapped": lambda **kw: oblique(IO, **kw),
         "straight": straight_cable}


@pytest.mark.parametrize("case", list(CASES))
def test_force_and_tangents_match_finite_differences(case, rng):
    make = CASES[case]
    cable = make(activation=0.3, rest_length=0.9 * make().reference_length)
    for _ in range(3):
        c = rng.normal(size=3) * 3e-4
        R = exp_so3(rng.normal(size=3) * 0.1)
        v = rng.normal(size=6) * np.r_[1e-2, 1e-2, 1e-2, 3.0, 3.0, 3.0]
        assert cable.wraps(c, R) == (case != "straight")
        ell, g, K = cable.length_derivatives(c, R)
        assert ell > cable.law.fibre_length, "the check is meant for a taut cable"
        load = cable.load(0.0, c, R, v)
        q0 = np.zeros(6)
        g_fd = central(lambda q: cable.length(*step(c, R, q)), q0, 1e-6)
        K_fd = central(lambda q: cable.length_derivatives(*step(c, R, q))[1], q0, 1e-6)
        S_fd = central(lambda q: cable.load(0.0, *step(c, R, q), v).force, q0, 1e-6)
        D_fd = central(lambda w: cable.load(0.0, c, R, w).force, v, 1e-6)
        E_fd = central(lambda q: cable.load(0.0, *step(c, R, q)).energy, q0, 1e-6)
        for what, got, fd in (("dl/dq", g, g_fd), ("d2l/dq2", K, K_fd), ("stiffness", load.stiffness, S_fd),
                              ("damping", load.damping, D_fd), ("force at rest", cable.load(0.0, c, R).force, E_fd)):
            err = np.abs(got - fd).max() / np.abs(fd).max()
            assert err < 1e-6, f"{case}: {what} differs from central differences by {err:.2e}"
        # the skew part is the Lie-group term (1/2) hat(dl/dtheta): the Hessian H is symmetric
        H = K.copy()
        H[3:, 3:] -= 0.5 * np.array([[0, -g[5], g[4]], [g[5], 0, -g[3]], [-g[4], g[3], 0]])
        assert np.allclose(H, H.T, rtol=0, atol=1e-12 * np.abs(H).max())
        # geometric stiffness present: the tangent is not just the axial dT/dl g g^T
        axial = np.outer(g, g) * cable.law.tension(ell, 0.0, 0.3)[1]
        assert np.abs(cable.load(0.0, c, R).stiffness - axial).max() > 1e-3 * np.abs(axial).max()


def test_slack_cable_is_free_and_activation_still_pulls():
    cable = oblique(SO, rest_length=1.05 * oblique(SO).reference_length)
    load = cable.load(0.0, np.zeros(3), np.eye(3), np.r_[0.0, 0.0, 0.0, 1.0, 2.0, 3.0])
    assert load.tension == 0.0 and load.energy == 0.0
    assert not np.any(load.force) and not np.any(load.stiffness) and not np.any(load.damping)
    # a shorter-than-rest muscle can still contract: activation alone gives tension (f_L > 0)
    active = oblique(SO, rest_length=1.05 * oblique(SO).reference_length, activation=0.5)
    T = active.tension(0.0, np.zeros(3), np.eye(3))
    assert 0.1 * F_MAX_SO < T < 0.5 * F_MAX_SO, f"active tension {T:.4f} N of a slightly short muscle"
    # pushing is impossible: the passive part of a compressed cable is zero, not negative
    assert LAW.passive_stress(0.9) == (0.0, 0.0, 0.0)


def test_rotation_sense_of_the_obliques():
    """Shortening direction -dl/dtheta (orbit frame, left eye: x forward, y left, z up): SO
    intorts, depresses, abducts; IO extorts, elevates, abducts (textbook actions)."""
    act = {n: -oblique(d).length_derivatives(np.zeros(3), np.eye(3))[1][3:] for n, d in (("SO", SO), ("IO", IO))}
    assert act["SO"][0] > 0 and act["SO"][1] > 0 and act["SO"][2] > 0, act["SO"]
    assert act["IO"][0] < 0 and act["IO"][1] < 0 and act["IO"][2] > 0, act["IO"]


# ----------------------------------------------------------- Problem hook
def one_body_problem(mass, radius=0.005, gravity=None, spring=None):
    mesh = Mesh(np.array([[0, 0, 0], [1e-3, 0, 0], [0, 1e-3, 0], [0, 0, 1e-3]]), np.array([[0, 1, 2, 3]]))
    pb = Problem(mesh, {}, gravity=gravity)
    pb.add_rigid_body(RigidBody("b", [0, 1, 2, 3], mass, 0.4 * mass * radius ** 2, np.zeros(3)))
    if spring is not None:
        pb.add_body_spring("b", spring)
    return pb


def hanging_weight(mass=0.02, a=0.01, height=0.05, top=0.005):
    """A body hanging on two vertical strings at (+-a, 0, top), each from a horizontal origin
    over a pulley at (+-a, 0, height); rest length 0.9 x the reference path (pre-tensioned)."""
    pb = one_body_problem(mass, gravity=[0.0, 0.0, -9.81])
    cables = []
    for s in (1.0, -1.0):
        ins = np.array([s * a, 0.0, top])
        pul = np.array([s * a, 0.0, height])
        ref = MuscleCable(f"string{s:+.0f}", pul + [s * 0.03, 0.0, 0.0], [pul], ins, np.zeros(3), LAW)
        cab = MuscleCable(ref.name, pul + [s * 0.03, 0.0, 0.0], [pul], ins, np.zeros(3), LAW,
                          rest_length=0.9 * ref.reference_length)
        cables.append(pb.add_body_element("b", cab))
    return pb, cables


def test_problem_adds_force_symmetric_tangent_and_energy():
    pb, cables = hanging_weight()
    s = pb.initial_state()
    s.bodies[0].c = np.array([1e-4, -2e-4, -3e-4])
    s.bodies[0].R = exp_so3([0.05, -0.02, 0.03])
    s.v[:] = [1e-3, 0.0, -2e-3, 0.5, -0.3, 0.2]
    cM, cV = 0.0, 2e3  # no inertia term: the body block is the cables' alone
    r, data, info = pb.evaluate(s, cM, cV)
    loads = [cab.load(s.t, s.bodies[0].c, s.bodies[0].R, s.v) for cab in cables]
    base = one_body_problem(0.02, gravity=[0.0, 0.0, -9.81])
    r0, data0, info0 = base.evaluate(s, cM, cV)
    assert np.allclose(r - r0, sum(ld.force for ld in loads), rtol=0, atol=1e-15)
    K = sum(ld.stiffness + cV * ld.damping for ld in loads)
    assert np.allclose((pb.matrix(data) - base.matrix(data0)).toarray(), 0.5 * (K + K.T), rtol=0, atol=1e-12)
    assert info["energy"] - info0["energy"] == pytest.approx(sum(ld.energy for ld in loads), rel=1e-12)
    with pytest.raises(ValueError, match="centred at"):
        pb2 = one_body_problem(0.02)
        pb2.add_body_element("b", MuscleCable("x", [0.2, 0, 0], [], [0.1, 0.01, 0.005], [0.1, 0.0, 0.0], LAW))


# ------------------------------------------------------------ closed forms
def test_weight_on_strings_over_pulleys():
    """Static equilibrium: each string carries m g / 2, and the weight sinks by the elongation the
    law gives for that tension (law inverted independently of the solver)."""
    m = 0.02
    pb, cables = hanging_weight(m)
    sol = StaticSolver(pb, NewtonSettings(rtol=1e-12))
    s = sol.solve(pb.initial_state(), 1.0, steps=1)
    # the consistent tangent: quadratic convergence once in the asymptotic range
    rho = np.array(sol.history[0][1].residuals) / sol.history[0][1].residuals[0]
    tail = [(a, b) for a, b in zip(rho[:-1], rho[1:]) if a < 1e-1 and b > 1e-13]
    assert tail and all(b <= 10 * a * a for a, b in tail), f"residuals / r0: {rho}"
    for cab in cables:
        T = cab.tension(s.t, s.bodies[0].c, s.bodies[0].R)
        assert T == pytest.approx(m * 9.81 / 2, rel=1e-9), f"{cab.name}: tension {T:.9f} N vs m g / 2"
    law = cables[0].law
    ell = brentq(lambda x: law.tension(x)[0] - m * 9.81 / 2, law.fibre_length, 2 * law.fibre_length, xtol=1e-15)
    drop = ell - cables[0].length(np.zeros(3), np.eye(3))
    c = s.bodies[0].c
    assert drop > 0
    assert -c[2] == pytest.approx(drop, rel=1e-8), f"sank {-c[2]:.6e} m, closed form {drop:.6e} m"
    assert np.abs(c[:2]).max() < 1e-12 and np.abs(s.bodies[0].R - np.eye(3)).max() < 1e-10


def test_drum_with_two_wrapped_ropes():
    """A sphere (centre held by a stiff spring) with two active ropes wrapped in opposite senses
    in the x-y plane, turned by a torque about z: each rope's length changes by r theta, so the
    torque balance r (T1(l1 + r theta) - T2(l2 - r theta)) = tau fixes theta; moment arm r exactly.
    (Insertions 75 deg from their pulley's direction: wrapped, and below 90 deg, where a rope
    would slide off the sphere sideways.)"""
    r, tau, a = 0.012, 5e-4, 0.2
    pb = one_body_problem(0.0075, radius=r, spring=1e9)
    ropes = []
    for name, pulley, ang in (("a", [0.02, 0.0, 0.0], 75.0), ("b", [0.0, 0.02, 0.0], 15.0)):
        ins = r * np.array([np.cos(np.radians(ang)), np.sin(np.radians(ang)), 0.0])
        ropes.append(pb.add_body_element("b", MuscleCable(name, pulley, [], ins, np.zeros(3), LAW, activation=a)))
    pb.add_body_torque("b", [0.0, 0.0, tau])
    s = StaticSolver(pb, NewtonSettings(rtol=1e-12)).solve(pb.initial_state(), 1.0, steps=1)
    l0 = [rope.reference_length for rope in ropes]
    assert all(rope.wraps(s.bodies[0].c, s.bodies[0].R) for rope in ropes)
    theta = brentq(lambda th: r * (ropes[0].law.tension(l0[0] + r * th, 0.0, a)[0]
                                   - ropes[1].law.tension(l0[1] - r * th, 0.0, a)[0]) - tau, -0.5, 0.5, xtol=1e-15)
    R = s.bodies[0].R
    got = np.arctan2(R[1, 0], R[0, 0])
    assert abs(np.degrees(theta)) > 1, f"closed form turn {np.degrees(theta):.3f} deg: too small to test"
    assert got == pytest.approx(theta, rel=1e-7), f"turned {got:.6e} rad, closed form {theta:.6e} rad"
    assert abs(R[2, 2] - 1) < 1e-12, "the drum left its plane"
    T = [rope.tension(1.0, s.bodies[0].c, R) for rope in ropes]
    assert r * (T[0] - T[1]) == pytest.approx(tau, rel=1e-9), f"moment arm {(tau / (T[0] - T[1])):.9f} m vs r"


# -------------------------------------------------------------- dynamics
# the recti as cables too (anatomy.MUSCLES, same yaml source), so the globe has a rest near primary
RECTI_F_MAX = {"LR": 1.4710, "MR": 1.5740, "SR": 1.1768, "IR": 1.4269}


def six_cable_globe():
    """The globe (7.5 g, r 12 mm) on a Tenon-like spring (200 N/m), held by six active cables
    (80 mN each at primary gaze: a = 0.08 N / (F_max f_L(1))). No force-velocity factor
    (v_max = 0): at constant activation the cables are then conservative."""
    from eye_orbit_core.anatomy import MUSCLES
    r = 0.012
    pb = one_body_problem(1036.0 * 4 / 3 * np.pi * r ** 3, radius=r, spring=200.0)
    paths = {"SO": (SO, F_MAX_SO), "IO": (IO, F_MAX_IO)}
    paths.update({n: (MUSCLES[n], f) for n, f in RECTI_F_MAX.items()})
    for name, (data, f_max) in paths.items():
        law = replace(CableLaw.from_set("calibrated", f_max), v_max=0.0)
        a = 0.08 / (f_max * np.exp(-(1 / law.lambda_opt - 1) ** 2 / law.gamma))
        o, p, i = (to_orbit(data[k], "left") for k in ("origin", "pulley", "insertion"))
        i = 0.012 * i / np.linalg.norm(i)  # on the globe, as anatomy.MusclePath
        pb.add_body_element("b", MuscleCable(name, o, [p], i, np.zeros(3), law, activation=a))
    return pb


def swinging_globe(n, duration=0.02):
    """six_cable_globe from its static rest, set turning at ~50 rad/s; undamped
    generalized-alpha with rho_inf = 1."""
    pb = six_cable_globe()
    s0 = StaticSolver(pb).solve(pb.initial_state(), 1.0, steps=1)
    s = s0.copy()
    d = pb.body_dof0[0]
    s.v[d + 3:d + 6] = [40.0, -20.0, 25.0]
    ga = GeneralizedAlpha(pb, rho_inf=1.0)

    def energy(st):
        info = pb.evaluate(st, dynamic=False, want_K=False)[2]
        return pb.kinetic_energy(st) + pb.potential_energy(st, info)

    E_rest = energy(s0)
    E, angle = [energy(s) - E_rest], 0.0
    for _ in range(n):
        s = ga.advance(s, duration / n)
        E.append(energy(s) - E_rest)
        angle = max(angle, np.arccos(np.clip((np.trace(s.bodies[0].R @ s0.bodies[0].R.T) - 1) / 2, -1, 1)))
    return np.array(E), angle, pb, s


def test_energy_conserved_in_undamped_dynamics():
    """Same criteria as the FE's own check (test_newton_dynamics): drift < 1 % with the coarse
    step, and second order (ratio ~4 when the step is halved). Energies are counted from the
    static rest, so the drift is relative to the energy of the motion, not to the stored one."""
    E1, angle, pb, s = swinging_globe(50)
    E2, _, _, _ = swinging_globe(100)
    assert np.degrees(angle) > 5, f"the globe only turned {np.degrees(angle):.2f} deg: not a nonlinear test"
    T = [el.tension(s.t, s.bodies[0].c, s.bodies[0].R) for _, el in pb._body_elements]
    assert min(T) > 0, f"a cable went slack ({T})"
    d1, d2 = np.abs(E1 - E1[0]).max() / E1[0], np.abs(E2 - E2[0]).max() / E2[0]
    assert d1 < 1e-2, f"energy drift {d1:.2e} with 50 steps"
    assert 3.5 < d1 / d2 < 4.5, f"drifts {d1:.3e} (h), {d2:.3e} (h/2): ratio {d1 / d2:.2f}"


# ------------------------------------------------------------- obliques
def test_yaml_path_points_and_forces():
    ref = Path("/work/shared/spec/reference_values.yaml")
    if not ref.exists():
        pytest.skip("reference_values.yaml not available")
    geo = yaml.safe_load(ref.read_text())["geometry"]
    pts, par = geo["muscle_path_points_eye_frame"], geo["millard_muscle_params"]
    for n, d in OBLIQUES.items():
        yd = pts[n]
        assert d["origin"] == yd["origin"] and d["insertion"] == yd["insertion"]
        assert d["pulley"] == yd.get("trochlea", yd.get("pulley"))
        assert [d["max_force_N"], d["tendon_slack_m"]] == [par[n][0], par[n][2]]


@pytest.mark.parametrize("eye", ["left", "right"])
def test_oblique_anatomy_in_the_orbit_frame(eye):
    """Orbit frame: x forward, y to the subject's left, z up; temporal is +y for a left eye and
    -y for a right one. SO: trochlea anterior-superior-nasal, insertion behind the equator,
    superior-temporal. IO: origin anterior-inferior-nasal, insertion behind the equator,
    temporal, not above the horizontal meridian (the source puts it on it)."""
    temporal = 1.0 if eye == "left" else -1.0
    cab = oblique_cables(eye)
    so, io = OBLIQUES["SO"], OBLIQUES["IO"]
    tro = to_orbit(so["pulley"], eye)
    assert tro[0] > 0 and tro[2] > 0 and temporal * tro[1] < 0
    i_so = cab["SO"].centre + cab["SO"].offset
    assert i_so[0] < 0 and i_so[2] > 0 and temporal * i_so[1] > 0
    o_io = to_orbit(io["origin"], eye)
    assert o_io[0] > 0 and o_io[2] < 0 and temporal * o_io[1] < 0
    i_io = cab["IO"].centre + cab["IO"].offset
    assert i_io[0] < 0 and i_io[2] <= 0 and temporal * i_io[1] > 0
    for c in cab.values():
        assert c.radius == pytest.approx(0.012, rel=1e-12) and c.wraps(np.zeros(3), np.eye(3))
    # fibre = path - tendon: close to the source's optimal fibre lengths (39.6 / 41.1 mm)
    assert 0.030 < cab["SO"].law.fibre_length < 0.045 and 0.030 < cab["IO"].law.fibre_length < 0.045


def test_right_eye_obliques_mirror_the_left():
    """Mirror y -> -y: moment arms (axial vectors) map to (-x, +y, -z), i.e. the same action
    (SO intorts, depresses, abducts) in each eye's own sense."""
    arms = {eye: {n: c.length_derivatives(np.zeros(3), np.eye(3))[1] for n, c in oblique_cables(eye).items()}
            for eye in ("left", "right")}
    for n in ("SO", "IO"):
        L, R = arms["left"][n], arms["right"][n]
        assert np.allclose(R[:3], L[:3] * [1, -1, 1], rtol=0, atol=1e-15)
        assert np.allclose(R[3:], L[3:] * [-1, 1, -1], rtol=0, atol=1e-15)


def test_add_oblique_cables_to_a_globe():
    pb = one_body_problem(0.0075, radius=0.012, spring=200.0)
    pb.bodies[0].name = "globe"
    cables = add_oblique_cables(pb, "globe", activation={"SO": 0.2})
    assert [el.name for _, el in pb._body_elements] == ["SO", "IO"]
    T = cables["SO"].tension(0.0, np.zeros(3), np.eye(3))
    assert T == pytest.approx(0.2 * F_MAX_SO * np.exp(-(1 / 1.05 - 1) ** 2 / 0.15), rel=1e-12)
    assert cables["IO"].tension(0.0, np.zeros(3), np.eye(3)) == 0.0
    with pytest.raises(ValueError, match="unknown oblique"):
        oblique_cables(names=("SR",))
