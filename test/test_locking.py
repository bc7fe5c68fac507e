"""Volumetric locking: Cook's membrane, nearly incompressible (nu = 0.4999), plane strain.

Geometry (mm, consistent units): trapezoid (0,0), (48,44), (48,60), (0,44), clamped at x = 0,
uniform vertical shear on x = 48; E = 250, nu = 0.4999. In the linear problem the tip (48, 60)
vertical displacement per 100 units of total load (unit thickness) is ~7.7, the value commonly
quoted for this nearly incompressible variant in the mixed/enhanced-element literature (the source
paper was not re-checked here; it is not a closed form). The test therefore also extrapolates its own
meshes (Richardson, 8/16/32 per side) and checks that the extrapolation lands on it: 7.84 measured,
and 7.74 from 16/32/64.
The load is tiny (1e-3) so that the neo-Hookean response is linear: with K/mu = 5000 even the
second-order volume change of rotations matters at strains ~1e-3.
"""
import numpy as np
import pytest

from eye_orbit_core.integrators import NewtonSettings, StaticSolver
from eye_orbit_core.materials import neo_hooke_from_E_nu
from eye_orbit_core.mesh import Mesh, box
from eye_orbit_core.problem import Problem

REFERENCE = 7.7
LOAD = 1e-3
THICKNESS = 1.0
_cache = {}


def cook_membrane(n):
    b = box(1.0, 1.0, THICKNESS, n, n, 1)
    xi, eta = b.nodes[:, 0], b.nodes[:, 1]
    nodes = np.column_stack([48.0 * xi, 44.0 * xi + eta * (44.0 - 28.0 * xi), b.nodes[:, 2]])
    return Mesh(nodes, b.tets, node_sets=dict(b.node_sets), surface_sets=dict(b.surface_sets)).check()


def tip_displacement(n, volumetric):
    """Tip vertical displacement scaled to the classical load of 100 per unit thickness."""
    key = (n, volumetric)
    if key not in _cache:
        mesh = cook_membrane(n)
        pb = Problem(mesh, {"all": neo_hooke_from_E_nu(250.0, 0.4999, volumetric=volumetric)})
        pb.fix(np.arange(mesh.n_nodes), [2])  # plane strain
        pb.fix(mesh.node_sets["xmin"], [0, 1])
        right = mesh.surface_sets["xmax"]
        p = mesh.nodes[right]
        area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum()
        assert abs(area - 16.0 * THICKNESS) < 1e-9
        pb.add_traction(right, [0.0, LOAD / area, 0.0])
        # the residual's round-off floor (bulk modulus x eps x element area ~ 2e-9) is above the default
        # relative tolerance at this tiny load: stop at 1e-5 of the load instead
        s = StaticSolver(pb, NewtonSettings(atol=1e-5 * LOAD)).solve(pb.initial_state(), 1.0, steps=1)
        tip = mesh.nodes_where(lambda x: (np.abs(x[:, 0] - 48.0) < 1e-9) & (np.abs(x[:, 1] - 60.0) < 1e-9))
        assert len(tip) == 2
        _cache[key] = float(s.u[tip, 1].mean() * THICKNESS * 100.0 / LOAD)
    return _cache[key]


def test_nodal_volumetric_converges():
    u = {n: tip_displacement(n, "nodal") for n in (4, 8, 16, 32)}
    d = [u[8] - u[4], u[16] - u[8], u[32] - u[16]]
    assert all(x > 0 for x in d), f"not monotone from below: {u}"
    assert d[0] > d[1] > d[2], f"successive differences do not shrink: {d}"
    # Richardson extrapolation from the three finest meshes
    ratio = d[1] / d[2]
    p = np.log2(ratio)
    extrapolated = u[32] + d[2] / (ratio - 1.0)
    assert 1.0 < p < 3.0, f"observed order {p:.2f}"
    assert abs(extrapolated / REFERENCE - 1) < 0.03, f"extrapolated {extrapolated:.3f} vs {REFERENCE}: {u}"
    assert abs(u[32] / REFERENCE - 1) < 0.05, f"32-mesh {u[32]:.3f} vs {REFERENCE}"


@pytest.mark.parametrize("n", [4, 8, 16])
def test_element_volumetric_locks(n):
    ue, un = tip_displacement(n, "element"), tip_displacement(n, "nodal")
    assert ue < 0.35 * REFERENCE, f"element-volume tip displacement {ue:.3f} at n={n} is not locked"
    if n >= 8:
        assert ue < 0.5 * un, f"n={n}: element {ue:.3f} vs nodal {un:.3f}"
    else:
        assert ue < un, f"n={n}: element {ue:.3f} vs nodal {un:.3f}"


def test_element_volumetric_barely_moves_under_refinement():
    """Locking: refinement from 4 to 16 per side changes the locked answer by < 10%."""
    u4, u16 = tip_displacement(4, "element"), tip_displacement(16, "element")
    assert abs(u16 / u4 - 1) < 0.1, f"{u4:.3f} -> {u16:.3f}"
