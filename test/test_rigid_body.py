"""A rigid sphere bonded in an elastic spherical shell under a torque (exact solution), and the
SO(3) helpers of the rigid-body module."""
import numpy as np
import pytest

from conftest import random_rotation, random_unit
from eye_orbit_core.integrators import StaticSolver
from eye_orbit_core.materials import neo_hooke
from eye_orbit_core.meshing import spherical_shell
from eye_orbit_core.problem import Problem
from eye_orbit_core.rigid import RigidBody, exp_so3, hat, log_so3, quaternion, right_jacobian_inv

A_IN, B_OUT, G = 0.01, 0.02, 1000.0
AXIS = np.array([0.0, 0.6, 0.8])
_results = {}


def exact_rotation(T):
    """Linear elasticity, rigid inclusion radius a in a shell clamped at b: pure shear
    u_phi = theta a^3 (b^3 - r^3) / (r^2 (b^3 - a^3)) sin(polar), any Poisson ratio."""
    return T * (B_OUT ** 3 - A_IN ** 3) / (8.0 * np.pi * G * A_IN ** 3 * B_OUT ** 3)


def shell_rotation(size):
    if size not in _results:
        mesh = spherical_shell(A_IN, B_OUT, size)
        pb = Problem(mesh, {"all": neo_hooke(G, 5.0 / 3.0 * G, volumetric="nodal")})  # nu = 0.25
        pb.fix(mesh.node_sets["outer"])
        pb.add_rigid_body(RigidBody.sphere("globe", mesh.node_sets["inner"], A_IN, 1000.0))
        T = 1e-3 * 8.0 * np.pi * G * A_IN ** 3 * B_OUT ** 3 / (B_OUT ** 3 - A_IN ** 3)  # ~1 mrad
        pb.add_body_torque("globe", T * AXIS)
        s = StaticSolver(pb).solve(pb.initial_state(), 1.0, steps=1)
        _results[size] = (log_so3(s.bodies[0].R), s.bodies[0].c.copy(), exact_rotation(T), mesh)
    return _results[size]


def test_shell_mesh_is_deterministic_and_tagged():
    m1, m2 = spherical_shell(A_IN, B_OUT, 0.005), spherical_shell(A_IN, B_OUT, 0.005)
    assert np.array_equal(m1.nodes, m2.nodes) and np.array_equal(m1.tets, m2.tets)
    r = np.linalg.norm(m1.nodes, axis=1)
    assert np.allclose(r[m1.node_sets["inner"]], A_IN, rtol=1e-6)
    assert np.allclose(r[m1.node_sets["outer"]], B_OUT, rtol=1e-6)
    assert r.min() > A_IN * (1 - 1e-6) and r.max() < B_OUT * (1 + 1e-6)
    assert np.all(m1.volumes() > 0)
    exact = 4.0 / 3.0 * np.pi * (B_OUT ** 3 - A_IN ** 3)
    assert abs(m1.volumes().sum() / exact - 1) < 0.05  # polyhedral surfaces
    # every boundary triangle is on one of the two spheres
    assert len(m1.surface_sets["inner"]) + len(m1.surface_sets["outer"]) == len(m1.boundary_faces())
    with pytest.raises(ValueError, match="0 < a < b"):
        spherical_shell(0.02, 0.01, 0.005)


@pytest.mark.parametrize("size,tolerance", [(0.0025, 0.05), (0.002, 0.04)])
def test_sphere_in_shell_rotation(size, tolerance):
    phi, c, exact, mesh = shell_rotation(size)
    theta = phi @ AXIS
    err = theta / exact - 1
    assert abs(err) < tolerance, f"size {size} ({mesh.n_elements} tets): theta {theta:.6e} vs {exact:.6e} ({err:+.2%})"
    # rotation about the torque's axis, in its sense
    assert theta > 0
    assert np.linalg.norm(phi - theta * AXIS) < 0.02 * theta, f"rotation off-axis: {phi}"
    # the centre stays put (symmetric shell): compare with the inner-surface displacement theta a
    assert np.linalg.norm(c) < 1e-2 * theta * A_IN, f"centre moved {c}"


def test_sphere_in_shell_error_decreases_with_refinement():
    e = [abs(shell_rotation(size)[0] @ AXIS / shell_rotation(size)[2] - 1) for size in (0.0025, 0.002)]
    assert e[1] < e[0], f"errors {e}"


# ----------------------------------------------------------------- SO(3)
def test_exp_log_round_trip(rng):
    for _ in range(50):
        phi = random_unit(rng) * rng.uniform(0.0, 3.1)
        R = exp_so3(phi)
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-14) and abs(np.linalg.det(R) - 1) < 1e-14
        assert np.allclose(log_so3(R), phi, atol=1e-10), f"{phi} -> {log_so3(R)}"
        v = rng.standard_normal(3)
        # Rodrigues: R v = rotation of v about phi by |phi|
        n, th = phi / np.linalg.norm(phi), np.linalg.norm(phi)
        rv = v * np.cos(th) + np.cross(n, v) * np.sin(th) + n * (n @ v) * (1 - np.cos(th))
        assert np.allclose(R @ v, rv, atol=1e-13)
    for small in (0.0, 1e-10, 1e-7):
        phi = small * np.array([0.3, -0.4, 0.5])
        assert np.allclose(log_so3(exp_so3(phi)), phi, atol=1e-16 + 1e-10 * small)
    for _ in range(10):
        R = random_rotation(rng)
        assert np.allclose(exp_so3(log_so3(R)), R, atol=1e-9)


def test_right_jacobian_inverse_is_the_derivative_of_log(rng):
    """log(exp(phi) exp(d)) = phi + J_r^-1(phi) d + O(d^2): columns against central differences,
    on both sides of the series branch (|phi| < 1e-3) and up to 3 rad."""
    eps = 1e-6
    for th in (0.0, 1e-6, 5e-4, 2e-3, 0.1, 1.0, 3.0):
        phi = random_unit(rng) * th
        J = right_jacobian_inv(phi)
        R = exp_so3(phi)
        fd = np.column_stack([(log_so3(R @ exp_so3(eps * e)) - log_so3(R @ exp_so3(-eps * e))) / (2 * eps)
                              for e in np.eye(3)])
        assert np.allclose(J, fd, atol=1e-8), f"|phi| = {th}: {np.abs(J - fd).max():.2e}"


def test_hat_is_cross_product(rng):
    w, v = rng.standard_normal(3), rng.standard_normal(3)
    assert np.allclose(hat(w) @ v, np.cross(w, v), atol=1e-15)
    assert np.allclose(hat(w).T, -hat(w))


def rotation_of_quaternion(q):
    """Rotation matrix of a unit quaternion (x, y, z, w): polynomial in q, no trigonometry, so
    it is exact to rounding at every angle (the reference for quaternion())."""
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def test_quaternion(rng):
    for _ in range(20):
        n = random_unit(rng)
        th = rng.uniform(0.0, 3.1)
        q = quaternion(exp_so3(th * n))
        assert abs(np.linalg.norm(q) - 1) < 1e-14 and q[3] >= 0
        assert np.allclose(q, np.concatenate([np.sin(th / 2) * n, [np.cos(th / 2)]]), atol=1e-10)
    assert np.array_equal(quaternion(np.eye(3)), [0, 0, 0, 1])


@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-8, 1e-6, 1e-3, 1.0, np.pi - 1e-3, np.pi - 1e-6,
                                   np.pi - 1e-8, np.pi])
def test_quaternion_is_accurate_to_rounding_near_0_and_pi(angle, rng):
    """Every component to a few ulps of the quaternion the matrix was built from. The former
    method (through the arccos of the trace) was accurate near 0 but erred by 3.6e-10 at
    pi - 1e-3 and 7e-5 at pi - 1e-6, and at pi it had no axis."""
    for axis in [np.array([1.0, 0, 0]), np.array([0, 0, 1.0])] + [random_unit(rng) for _ in range(20)]:
        ref = np.concatenate([np.sin(angle / 2) * axis, [np.cos(angle / 2)]])
        ref /= np.linalg.norm(ref)
        q = quaternion(rotation_of_quaternion(ref))
        assert q[3] >= 0 and abs(np.linalg.norm(q) - 1) < 4e-16
        err = min(np.abs(q - ref).max(), np.abs(q + ref).max())  # q and -q are one rotation (at pi)
        assert err < 2e-15, f"angle {angle}, axis {axis}: {q} vs {ref} (error {err:.1e})"


def test_quaternion_sign_is_canonical():
    """w >= 0; at w = 0 (a half turn) the first nonzero component is positive, so a half turn
    has one quaternion whatever rounding put into the matrix."""
    for axis in ([0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [-0.6, 0.0, 0.8]):
        q = quaternion(rotation_of_quaternion(np.array(axis + [0.0])))
        assert q[3] == 0.0 and q[np.flatnonzero(q)[0]] > 0
        assert np.allclose(np.abs(q[:3]), np.abs(axis), atol=1e-15)
    assert quaternion(exp_so3([0.0, 0.0, -0.3]))[3] > 0


def test_rigid_body_validation():
    with pytest.raises(ValueError, match="positive definite"):
        RigidBody("b", [0], 1.0, -1.0, np.zeros(3))
    with pytest.raises(ValueError, match="mass > 0"):
        RigidBody("b", [0], 0.0, 1.0, np.zeros(3))
    with pytest.raises(ValueError, match="symmetric"):
        RigidBody("b", [0], 1.0, np.array([[1.0, 0.5, 0], [0, 1, 0], [0, 0, 1]]), np.zeros(3))
    s = RigidBody.sphere("g", [0, 1], 0.012, 1036.0)
    assert abs(s.mass - 1036.0 * 4 / 3 * np.pi * 0.012 ** 3) < 1e-15
    assert np.allclose(s.inertia, 0.4 * s.mass * 0.012 ** 2 * np.eye(3))
