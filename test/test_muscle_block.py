"""An activated muscle block held at fixed length, and the foundation demo."""
import numpy as np
import pytest

from conftest import uniaxial_closed_form
from eye_orbit_core.demo import muscle_block
from eye_orbit_core.integrators import StaticSolver
from eye_orbit_core.materials import muscle
from eye_orbit_core.mesh import box
from eye_orbit_core.problem import Problem

L, W = 0.02, 0.004
MU = 17.92e3


def isometric_block(wa, kappa, stretch=1.0):
    """Fibres along x; both end faces held in x only (x = 0, and x = L at `stretch`); lateral faces
    free; rigid motions removed by a pin at the origin (y, z) and one node (0, W, 0) in z."""
    mesh = box(L, W, W, 4, 1, 1)
    mesh.fibres[:] = (1.0, 0.0, 0.0)
    pb = Problem(mesh, {"all": muscle(MU, 15.0, 1.0, 0.7866, kappa=kappa)})
    pb.fix(mesh.node_sets["xmin"], [0])
    pb.fix(mesh.node_sets["xmax"], [0], value=lambda t: (stretch - 1.0) * L * t)
    pb.fix(mesh.nodes_where(lambda x: np.linalg.norm(x, axis=1) < 1e-12), [1, 2])
    pb.fix(mesh.nodes_where(lambda x: np.linalg.norm(x - [0.0, W, 0.0], axis=1) < 1e-12), [2])
    pb.set_activation("all", lambda t: wa * t)
    s = StaticSolver(pb).solve(pb.initial_state(), 1.0, steps=10)
    _, _, info = pb.evaluate(s, dynamic=False, want_K=False)
    f = info["node_forces"]
    return mesh, s, f[mesh.node_sets["xmax"], 0].sum(), f[mesh.node_sets["xmin"], 0].sum()


@pytest.mark.parametrize("wa", [0.1129, 0.3])
def test_isometric_end_force_is_uniaxial_stress_times_area(wa):
    mesh, s, f_end, f_start = isometric_block(wa, kappa=1.0e6)
    mat = muscle(MU, 15.0, 1.0, 0.7866, kappa=1.0e6)
    expected = mat.uniaxial_nominal_stress(1.0, wa) * W * W
    assert abs(expected / (uniaxial_closed_form(1.0, wa, mu=MU) * W * W) - 1) < 1e-9
    assert abs(f_end / expected - 1) < 1e-4, f"end force {f_end:.8g} N vs P(1, {wa}) A = {expected:.8g} N"
    assert abs(f_start + f_end) < 1e-9 * abs(f_end), "end reactions do not balance"
    # homogeneous state: the block stays a box (lateral strain only from the penalty, ~1/kappa)
    assert np.abs(s.u[:, 1:]).max() < 1e-3 * W


def test_isometric_force_penalty_convergence():
    """The end-force error is the penalty's compressibility: it falls ~10x per decade of kappa."""
    e = []
    for kappa in (1.0e2, 1.0e3):
        _, _, f_end, _ = isometric_block(0.1129, kappa=kappa)
        e.append(f_end / (uniaxial_closed_form(1.0, 0.1129, mu=MU) * W * W) - 1)
    assert abs(e[0]) > abs(e[1]) and 5.0 < e[0] / e[1] < 20.0, f"errors {e}"


def test_stretched_block_matches_uniaxial_law():
    mesh, s, f_end, _ = isometric_block(0.1129, kappa=1.0e4, stretch=1.1)
    lateral = 1.0 + s.u[mesh.node_sets["ymax"], 1].mean() / W
    assert abs(lateral / 1.1 ** -0.5 - 1) < 1e-4, f"lateral stretch {lateral}"
    expected = uniaxial_closed_form(1.1, 0.1129, mu=MU) * W * W
    assert abs(f_end / expected - 1) < 1e-3, f"{f_end:.8g} vs {expected:.8g}"


def test_demo_contracts_against_its_load():
    s = muscle_block(duration=0.01, dt=1e-3)
    for k in ("rest_stretch", "final_stretch", "shortening_mm", "final_elastic_end_force_N", "wall_time_s"):
        assert np.isfinite(s[k]), f"{k} = {s[k]}"
    assert 0.9 < s["rest_stretch"] < 1.3, f"rest stretch {s['rest_stretch']}"
    assert s["final_stretch"] < s["rest_stretch"], f"no contraction: {s['rest_stretch']} -> {s['final_stretch']}"
    assert s["shortening_mm"] > 0
    assert s["steps"] == 10 and len(s["plate_displacement_m"]) == 11
    assert np.all(np.isfinite(s["plate_displacement_m"]))
