"""Material laws: stress = dW/dF and tangent = dP/dF (finite differences), zero stress at
F = 1, objectivity, and the uniaxial muscle values of physics.md section 2."""
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import (PHYSICS_MD_VALUES, SEED, central_gradient, random_rotation, random_unit, rel_err,
                      uniaxial_closed_form)
from eye_orbit_core.materials import muscle, muscle_from_set, neo_hooke

REFERENCE_YAML = Path("/work/shared/spec/reference_values.yaml")

# (id, material, uses fibre/activation, max |J - 1| the law's volumetric term tolerates in FD)
MATERIALS = [
    ("muscle-kappa2", muscle(17.92, 15.0, 1.0, 0.7866, kappa=2.0), True, None),
    ("muscle-kappa50", muscle(17.92e3, 15.0, 1.0, 0.7866, kappa=50.0), True, None),
    # the penalty J^(-2 kappa) is violently nonlinear at kappa = 1000: keep J within 1e-3 of 1
    ("muscle-kappa1000", muscle(17.92e3, 15.0, 1.0, 0.7866, kappa=1000.0), True, 1e-3),
    # the calibrated set's law: Ehret passive part plus the Hill active term (activation up to 0.5 of 100 kPa)
    ("muscle-hill", muscle(3.256e3, 15.0, 1.0, 0.7866, kappa=50.0, hill=(1.0e5, 0.45, 1.05)), True, None),
    ("neo-hooke-element", neo_hooke(1.0e3, 5.0e4, volumetric="element"), False, None),
    ("neo-hooke-nodal", neo_hooke(1.0e3, 5.0e4, volumetric="nodal"), False, None),
]
IDS = [m[0] for m in MATERIALS]


def _random_F(rng, amp, max_dJ):
    F = np.eye(3) + amp * rng.uniform(-1.0, 1.0, (3, 3))
    while np.linalg.det(F) < 0.3:
        F = np.eye(3) + amp * rng.uniform(-1.0, 1.0, (3, 3))
    if max_dJ is not None:  # rescale to a prescribed volume change
        F *= ((1.0 + rng.uniform(-max_dJ, max_dJ)) / np.linalg.det(F)) ** (1.0 / 3.0)
    return F


def _cases(rng, uses_fibre, max_dJ, n=6):
    for amp in (0.05, 0.3):  # near identity, and large deformations
        for _ in range(n):
            F = _random_F(rng, amp, max_dJ)
            m = random_unit(rng) if uses_fibre else np.array([1.0, 0.0, 0.0])
            wa = rng.uniform(0.0, 0.5) if uses_fibre else 0.0
            yield amp, F, m, wa


@pytest.mark.parametrize("name,mat,uses_fibre,max_dJ", MATERIALS, ids=IDS)
def test_stress_is_energy_derivative_and_tangent_is_stress_derivative(rng, name, mat, uses_fibre, max_dJ):
    h = 1e-5 if max_dJ else 1e-4
    for amp, F, m, wa in _cases(rng, uses_fibre, max_dJ):
        W, P, A = mat.evaluate(F, m, wa)
        P_fd = central_gradient(lambda X: mat.evaluate(X, m, wa, tangent=False)[0], F, h).reshape(3, 3)
        A_fd = central_gradient(lambda X: mat.evaluate(X, m, wa, tangent=False)[1].ravel(), F, h)
        eP, eA = rel_err(P, P_fd), rel_err(A, A_fd)
        assert eP < 1e-6, f"{name}: P vs FD of W, rel error {eP:.2e} (|F-1|~{amp}, J={np.linalg.det(F):.4f})"
        assert eA < 1e-6, f"{name}: dP/dF vs FD of P, rel error {eA:.2e} (|F-1|~{amp})"
        assert np.allclose(A, A.T, rtol=0, atol=1e-10 * np.abs(A).max()), f"{name}: tangent not symmetric"


@pytest.mark.parametrize("name,mat,uses_fibre,max_dJ", MATERIALS, ids=IDS)
def test_zero_energy_and_stress_at_identity(rng, name, mat, uses_fibre, max_dJ):
    for _ in range(3):
        W, P, A = mat.evaluate(np.eye(3), random_unit(rng), 0.0)
        scale = mat.params[0]  # shear modulus
        assert abs(W) < 1e-13 * scale, f"{name}: W(1) = {W}"
        assert np.abs(P).max() < 1e-13 * scale, f"{name}: P(1) = {P}"
        # and the reference tangent is positive definite on symmetric perturbations (stable law)
        for _ in range(5):
            S = rng.standard_normal((3, 3))
            S = S + S.T
            assert S.ravel() @ A @ S.ravel() > 0, f"{name}: reference tangent not positive"


def test_hill_active_term_is_the_force_length_curve_in_uniaxial_tension():
    sigma, gamma, lam_opt = 1.0e5, 0.45, 1.05
    hill = muscle(3.256e3, 15.0, 1.0, 0.7866, kappa=50.0, hill=(sigma, gamma, lam_opt))
    passive = muscle(3.256e3, 15.0, 1.0, 0.7866, kappa=50.0)
    for lam in (0.8, 0.93, 1.0, 1.05, 1.2):
        for a in (0.0, 0.1, 0.7):
            active = hill.uniaxial_nominal_stress(lam, a) - passive.uniaxial_nominal_stress(lam, 0.0)
            f_L = np.exp(-(lam / lam_opt - 1.0) ** 2 / gamma)
            assert active == pytest.approx(a * sigma * f_L, rel=1e-12, abs=1e-9)
    # the force falls off slowly with shortening (the reason for the term, docs/model.md):
    # 10 % shorter than optimal still gives 98 % of the force
    assert np.exp(-0.1 ** 2 / gamma) > 0.97
    with pytest.raises(ValueError, match="Hill gamma must be > 0"):
        muscle(3.256e3, 15.0, 1.0, 0.7866, hill=(sigma, 0.0, 1.0))


def test_activation_stresses_the_reference_state():
    """w_a > 0 is fibre tension at F = 1 (the law's active part)."""
    mat = muscle(**SEED)
    _, P, _ = mat.evaluate(np.eye(3), (1.0, 0.0, 0.0), 0.1129, tangent=False)
    assert P[0, 0] > 0 and abs(P[0, 1]) < 1e-14 and abs(P[1, 0]) < 1e-14


@pytest.mark.parametrize("name,mat,uses_fibre,max_dJ", MATERIALS, ids=IDS)
def test_objectivity(rng, name, mat, uses_fibre, max_dJ):
    for amp, F, m, wa in _cases(rng, uses_fibre, max_dJ, n=4):
        Q = random_rotation(rng)
        W, P, A = mat.evaluate(F, m, wa)
        Wq, Pq, Aq = mat.evaluate(Q @ F, m, wa)  # fibre is a reference direction: unchanged
        assert abs(Wq - W) <= 1e-12 * max(abs(W), mat.params[0]), f"{name}: W(QF) {Wq} != W(F) {W}"
        eP = rel_err(Pq, Q @ P)
        assert eP < 1e-12, f"{name}: P(QF) != Q P(F), rel error {eP:.2e}"
        # A_iJkL(QF) = Q_ia Q_kb A_aJbL(F)
        T = np.kron(Q, np.eye(3))
        eA = rel_err(Aq, T @ A @ T.T)
        # the kappa = 1000 penalty tangent is ~2 kappa times its stress: round-off ~1e-12
        assert eA < 1e-10, f"{name}: tangent not objective, rel error {eA:.2e}"


def test_fibre_direction_matters_and_its_sign_does_not(rng):
    mat = muscle(**SEED, kappa=2.0)
    F = np.eye(3) + 0.1 * rng.uniform(-1, 1, (3, 3))
    F /= np.linalg.det(F) ** (1 / 3)  # isochoric: the fibre part dominates the energy
    m = random_unit(rng)
    W1, P1, _ = mat.evaluate(F, m, 0.3, tangent=False)
    W2, P2, _ = mat.evaluate(F, -m, 0.3, tangent=False)
    W3, _, _ = mat.evaluate(F, random_unit(rng), 0.3, tangent=False)
    assert rel_err(P2, P1) < 1e-14 and abs(W2 - W1) < 1e-14 * abs(W1)
    assert abs(W3 - W1) > 1e-3 * abs(W1), "energy independent of the fibre direction"


# ------------------------------------------------------------------ uniaxial
@pytest.mark.parametrize("point,printed", PHYSICS_MD_VALUES, ids=[f"lam{p[0]}-wa{p[1]}" for p, _ in PHYSICS_MD_VALUES])
def test_uniaxial_physics_md_values(point, printed):
    lam, wa = point
    mat = muscle(**SEED)
    P = mat.uniaxial_nominal_stress(lam, wa)
    assert abs(P / printed - 1) < 1e-3, f"P({lam}, {wa}) = {P:.6g}, physics.md prints {printed}"
    closed = uniaxial_closed_form(lam, wa)
    assert abs(P / closed - 1) < 1e-9, f"P({lam}, {wa}) = {P!r}, closed form {closed!r}"


def _yaml_table():
    data = yaml.safe_load(REFERENCE_YAML.read_text())
    t = data["material"]["muscle_ehret"]["uniaxial_nominal_stress_Pa_mu_17.92Pa"]
    out = []
    for key, values in t.items():
        if key.startswith("w_a_"):
            wa = float(key[4:])
            out += [(lam, wa, v) for lam, v in zip(t["lambda"], values)]
    return out


def test_reference_yaml_table_is_complete():
    rows = _yaml_table()
    assert len(rows) == 15 and {r[1] for r in rows} == {0.0, 0.1129, 0.5}


@pytest.mark.parametrize("lam,wa,printed", _yaml_table())
def test_uniaxial_reference_yaml_table(lam, wa, printed):
    mat = muscle_from_set("seed")
    P = mat.uniaxial_nominal_stress(lam, wa)
    closed = uniaxial_closed_form(lam, wa)
    if printed == 0.0:
        assert abs(P) < 1e-12 and abs(closed) < 1e-12, f"P({lam}, {wa}) = {P}"
    else:
        assert abs(P / printed - 1) < 1e-3, f"P({lam}, {wa}) = {P:.6g}, reference_values.yaml: {printed}"
        assert abs(P / closed - 1) < 1e-9, f"P({lam}, {wa}) = {P!r}, closed form {closed!r}"


def test_uniaxial_is_the_constrained_3d_state():
    """The uniaxial value is P11 of the 3-D law with the lateral stress removed by a pressure:
    check against a d W / d lambda of the incompressible energy (independent route)."""
    mat = muscle(**SEED)
    for wa in (0.0, 0.1129, 0.5):
        for lam in (0.9, 1.05, 1.25):
            def w(l):
                return mat.evaluate(np.diag([l, l ** -0.5, l ** -0.5]), (1, 0, 0), wa, tangent=False)[0]
            h = 1e-5
            dW = (-w(lam + 2 * h) + 8 * w(lam + h) - 8 * w(lam - h) + w(lam - 2 * h)) / (12 * h)
            P = mat.uniaxial_nominal_stress(lam, wa)
            assert abs(dW - P) < 1e-7 * max(abs(P), 1.0), f"dW/dlam {dW} vs P {P} at ({lam}, {wa})"


def test_material_validation_messages():
    with pytest.raises(ValueError, match="alpha"):
        muscle(17.92, -1.0, 1.0, 0.7866)
    with pytest.raises(ValueError, match="w0"):
        muscle(17.92, 15.0, 1.0, 1.5)
    with pytest.raises(ValueError, match="volumetric"):
        neo_hooke(1.0, 10.0, volumetric="mixed")
    with pytest.raises(ValueError, match="density"):
        neo_hooke(1.0, 10.0, density=0.0)
    with pytest.raises(KeyError, match="parameter set"):
        muscle_from_set("nonexistent")


def test_force_velocity_factor_follows_hills_hyperbola_and_its_tangent(rng):
    from eye_orbit_core import material_kernels as mk
    s, gamma, lam_opt, v_max = 5.0e4, 0.15, 1.05, 10.0
    m = np.array([1.0, 0.0, 0.0])
    # uniaxial: F = diag(l, l^-1/2, l^-1/2) stretching at rate r along the fibre
    lam = 0.95
    f_L = np.exp(-(lam / lam_opt - 1.0) ** 2 / gamma)
    for v in (0.0, -0.1, -0.25, -0.5, -0.9, -1.5, 0.05, 0.5, 5.0):  # in units of v_max
        r = v * v_max
        F = np.diag([lam, lam ** -0.5, lam ** -0.5])
        Fd = np.diag([r, -0.5 * r * lam ** -1.5, -0.5 * r * lam ** -1.5])
        P, _ = mk.force_velocity(s, gamma, lam_opt, v_max, F, Fd, m, 0.0, False)
        f_V = 1.0 + P[0, 0] / (s * f_L)
        if v <= 0:
            hill = max(0.0, (1 + v) / (1 - v / mk.HILL_K))
            assert f_V == pytest.approx(hill, rel=1e-12, abs=1e-12), (v, f_V, hill)
        else:
            assert 1.0 < f_V < mk.ECCENTRIC_MAX
    # continuous slope at zero rate
    e = 1e-7
    slopes = [(mk.force_velocity_factor(x + e, v_max)[0] - mk.force_velocity_factor(x - e, v_max)[0]) / (2 * e)
              for x in (-1e-3, 1e-3)]
    assert slopes[0] == pytest.approx(slopes[1], rel=1e-3)
    # zero rate: no stress
    F = np.eye(3) + 0.1 * rng.uniform(-1, 1, (3, 3))
    P0, _ = mk.force_velocity(s, gamma, lam_opt, v_max, F, np.zeros((3, 3)), m, 0.0, False)
    assert np.abs(P0).max() == 0.0
    # tangent: the rate part equals cv x dP/dFdot (finite differences; symmetric by itself)
    for _ in range(4):
        F = np.eye(3) + 0.1 * rng.uniform(-1, 1, (3, 3))
        Fd = rng.uniform(-2, 2, (3, 3))
        mm = random_unit(rng)
        cv = 1.7e3
        _, A1 = mk.force_velocity(s, gamma, lam_opt, v_max, F, Fd, mm, cv, True)
        _, A0 = mk.force_velocity(s, gamma, lam_opt, v_max, F, Fd, mm, 0.0, True)
        D = central_gradient(lambda X: mk.force_velocity(s, gamma, lam_opt, v_max, F, X, mm, 0.0, False)[0].ravel(),
                             Fd, 1e-6)
        assert rel_err((A1 - A0) / cv, D) < 1e-6
        assert rel_err(D, D.T) < 1e-8
