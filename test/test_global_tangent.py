"""The assembled tangent equals the finite-difference derivative of the assembled residual.

This covers what the material tests cannot: the averaged-nodal-volume patch terms, the
reduction to rigid-body DOFs (with its geometric stiffness), consistent mass, mass damping and
Kelvin-Voigt viscosity, all in one problem with two materials.
"""
import numpy as np
import pytest

from eye_orbit_core.materials import muscle, neo_hooke_from_E_nu
from eye_orbit_core.mesh import box, perturb
from eye_orbit_core.problem import Problem
from eye_orbit_core.rigid import RigidBody


def two_material_problem(volumetric, dynamic, seed=1):
    rng = np.random.default_rng(seed)
    mesh = perturb(box(0.02, 0.01, 0.01, 4, 2, 2), 0.2, seed=seed)
    mesh.region_names = {"fat": 0, "muscle": 1}
    mesh.regions[:] = 0
    mesh.regions[mesh.nodes[mesh.tets].mean(axis=1)[:, 2] > 0.005] = 1
    f = rng.standard_normal((mesh.n_elements, 3))
    mesh.fibres[:] = f / np.linalg.norm(f, axis=1)[:, None]
    materials = {
        "fat": neo_hooke_from_E_nu(1000.0, 0.45, volumetric=volumetric, viscosity=2.0 if dynamic else 0.0),
        "muscle": muscle(1000.0, 15.0, 1.0, 0.7866, kappa=20.0, volumetric=volumetric),
    }
    pb = Problem(mesh, materials, gravity=[0.0, 0.0, -9.81], mass_damping=3.0 if dynamic else 0.0)
    pb.fix(mesh.node_sets["xmin"])
    inertia = np.diag([1e-8, 2e-8, 3e-8])
    pb.add_rigid_body(RigidBody("body", mesh.node_sets["xmax"], 1e-3, inertia, np.array([0.02, 0.005, 0.005])))
    pb.add_body_force("body", [1e-3, 2e-3, 0.0], point=[0.02, 0.01, 0.01])
    pb.add_body_spring("body", [50.0, 20.0, 0.0])  # a suspension of the body's centre
    pb.set_activation("muscle", 0.2)
    state = pb.initial_state()
    dd = 3e-4 * rng.standard_normal(pb.n_dofs)
    dd[pb.n_free + 3:] = 0.2 * rng.standard_normal(3)  # a finite rotation of the body
    pb.displace(state, dd)
    if dynamic:
        state.v = 0.01 * rng.standard_normal(pb.n_dofs)
        state.vdot = rng.standard_normal(pb.n_dofs)
    return pb, state


@pytest.mark.parametrize("volumetric", ["element", "nodal"])
@pytest.mark.parametrize("dynamic", [False, True])
def test_tangent_matches_finite_differences(volumetric, dynamic):
    pb, s = two_material_problem(volumetric, dynamic)
    cM, cV = 1e5, 3e2
    r, data, _ = pb.evaluate(s, cM, cV, dynamic=dynamic)
    K = pb.matrix(data).toarray()
    assert np.allclose(K, K.T, rtol=0, atol=1e-12 * np.abs(K).max()), "tangent must be symmetric"
    h = 1e-7
    Kfd = np.zeros_like(K)
    for j in range(pb.n_dofs):
        e = np.zeros(pb.n_dofs)
        e[j] = h
        cols = []
        for sign in (1.0, -1.0):
            t = s.copy()
            pb.displace(t, sign * e)
            t.v = s.v + sign * cV * e
            t.vdot = s.vdot + sign * cM * e
            cols.append(pb.evaluate(t, cM, cV, dynamic=dynamic, want_K=False)[0])
        Kfd[:, j] = (cols[0] - cols[1]) / (2 * h)
    nf = pb.n_free
    rot = slice(nf + 3, nf + 6)
    # Away from equilibrium the exact rotational block has a skew part equal to half the
    # out-of-balance torque; the solver uses its symmetric part (exact at convergence).
    Kfd[rot, rot] = 0.5 * (Kfd[rot, rot] + Kfd[rot, rot].T)
    scale = np.abs(Kfd).max()
    # viscosity's tangent is symmetrised too (its skew part is O(velocity)), hence the looser bound
    tol = 2e-5 if dynamic else 2e-6
    err = np.abs(K - Kfd).max() / scale
    assert err < tol, f"tangent vs finite differences: relative error {err:.2e}"
    # and the rigid-body rows specifically (reduction + geometric stiffness)
    err_body = np.abs(K[nf:] - Kfd[nf:]).max() / np.abs(Kfd[nf:]).max()
    assert err_body < tol, f"rigid-body rows: relative error {err_body:.2e}"
