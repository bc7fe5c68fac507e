"""Patch test: on an irregular mesh, a homogeneous deformation prescribed on the boundary is
reproduced exactly at the interior nodes (linear tets, both volumetric integrations)."""
import numpy as np
import pytest
from scipy.linalg import expm

from eye_orbit_core.integrators import NewtonSettings, StaticSolver
from eye_orbit_core.materials import muscle, neo_hooke
from eye_orbit_core.mesh import box, perturb
from eye_orbit_core.problem import Problem

L = 0.01


def _gradient(kind, isochoric):
    """Velocity-gradient-like generator G: F(t) = expm(t G). Small (1e-3) or finite (~0.25) strains;
    traceless when the material's penalty would not survive a finite volume change."""
    rng = np.random.default_rng(7)
    G = rng.uniform(-1.0, 1.0, (3, 3))
    if isochoric:
        G -= np.trace(G) / 3.0 * np.eye(3)
    return (1e-3 if kind == "small" else 0.25) * G


MATERIALS = {
    "neo-hooke": lambda vol: neo_hooke(1.0e3, 2.0e4, volumetric=vol),
    "muscle": lambda vol: muscle(17.92e3, 15.0, 1.0, 0.7866, kappa=1000.0, volumetric=vol),
}


@pytest.mark.parametrize("kind", ["small", "finite"])
@pytest.mark.parametrize("volumetric", ["element", "nodal"])
@pytest.mark.parametrize("law", sorted(MATERIALS))
def test_patch(law, volumetric, kind):
    mesh = perturb(box(L, L, L, 4, 4, 4), 0.25, seed=3)
    fibre = np.array([1.0, 2.0, 0.5]) / np.linalg.norm([1.0, 2.0, 0.5])
    mesh.fibres[:] = fibre
    pb = Problem(mesh, {"all": MATERIALS[law](volumetric)})
    boundary = np.unique(mesh.boundary_faces())
    interior = np.setdiff1d(np.arange(mesh.n_nodes), boundary)
    assert len(interior) == 27
    # interior nodes really are irregular
    q = mesh.quality()
    assert q.min() < 0.6 * q.max(), "perturb() left the mesh regular"
    G = _gradient(kind, isochoric=(law == "muscle" and kind == "finite"))
    X = mesh.nodes
    pb.fix(boundary, (0, 1, 2), value=lambda t: X[boundary] @ (expm(t * G) - np.eye(3)).T)
    if law == "muscle":
        pb.set_activation("all", lambda t: 0.1129 * t)
    steps = 1 if kind == "small" else 5
    s = StaticSolver(pb, NewtonSettings(rtol=1e-12, atol=1e-16)).solve(pb.initial_state(), 1.0, steps=steps)
    exact = X @ (expm(G) - np.eye(3)).T
    err = np.abs(s.u[interior] - exact[interior]).max() / np.abs(exact).max()
    assert err < 1e-9, f"{law}/{volumetric}/{kind}: interior displacement error {err:.2e} (relative to max |u|)"
    # equilibrium is then exact at every interior node: no spurious internal forces
    _, _, info = pb.evaluate(s, dynamic=False, want_K=False)
    f = info["node_forces"]
    assert np.abs(f[interior]).max() < 1e-9 * np.abs(f[boundary]).max()
