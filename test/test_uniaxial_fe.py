"""Uniaxial muscle law through the FE machinery (one tetrahedron) and the material-curve CLI."""
import json
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest

from conftest import PHYSICS_MD_VALUES, SEED, single_tet, uniaxial_closed_form
from eye_orbit_core.integrators import NewtonSettings, StaticSolver
from eye_orbit_core.materials import muscle
from eye_orbit_core.problem import Problem

L = 1e-2  # m


def solve_single_tet(lam, wa, kappa=1e7, steps=200):
    """Corner tet with symmetry BCs (node 0 pinned, node 1 on the x axis, node 2 on y, node 3 on z),
    node 1 pulled to x = lam L while the activation ramps to wa. The lateral faces are free, so the
    element is in (nearly incompressible) uniaxial stress along the fibre."""
    mesh = single_tet(L)
    pb = Problem(mesh, {"all": muscle(**SEED, kappa=kappa)})
    pb.fix([0], [0, 1, 2])
    pb.fix([1], [1, 2])
    pb.fix([2], [0, 2])
    pb.fix([3], [0, 1])
    pb.fix([1], [0], value=lambda t: (lam - 1.0) * L * t)
    pb.set_activation("all", lambda t: wa * t)
    # The residual cannot go below the round-off of the kappa = 1e7 penalty, ~mu kappa eps L^2 ~ 1e-12 N,
    # while the default relative tolerance of the first (tiny) load steps is ~1e-14 N: floor it at
    # 1e-11 N, i.e. 1e-7 of the end force at lam = 1.1, w_a = 0.
    sol = StaticSolver(pb, NewtonSettings(atol=1e-11))
    s = sol.solve(pb.initial_state(), 1.0, steps=steps)
    _, _, info = pb.evaluate(s, dynamic=False, want_K=False)
    # node 1 carries V0 P : grad N1 = (L^3/6) P11 / L, so P11 = 6 f_x / L^2
    P11 = 6.0 * info["node_forces"][1, 0] / L ** 2
    return P11, 1.0 + s.u[2, 1] / L, 1.0 + s.u[3, 2] / L, 1.0 + s.u[1, 0] / L


@pytest.mark.parametrize("point,printed", PHYSICS_MD_VALUES, ids=[f"lam{p[0]}-wa{p[1]}" for p, _ in PHYSICS_MD_VALUES])
def test_single_tet_reproduces_uniaxial_law(point, printed):
    lam, wa = point
    P11, ly, lz, lx = solve_single_tet(lam, wa)
    closed = uniaxial_closed_form(lam, wa)
    assert abs(lx - lam) < 1e-12
    assert abs(P11 / closed - 1) < 1e-5, f"FE P11 = {P11:.8g} vs closed form {closed:.8g} (rel {P11 / closed - 1:.2e})"
    assert abs(P11 / printed - 1) < 1e-3, f"FE P11 = {P11:.6g}, physics.md prints {printed}"
    for name, l in (("y", ly), ("z", lz)):
        assert abs(l / lam ** -0.5 - 1) < 1e-5, f"lateral stretch {name} = {l!r}, incompressible {lam ** -0.5!r}"


def test_single_tet_compressibility_error_scales_with_one_over_kappa():
    """The FE-vs-incompressible difference is the penalty's compliance: ~10x smaller per decade of kappa."""
    e5 = solve_single_tet(1.1, 0.0, kappa=1e5, steps=50)[0] / uniaxial_closed_form(1.1, 0.0) - 1
    e6 = solve_single_tet(1.1, 0.0, kappa=1e6, steps=50)[0] / uniaxial_closed_form(1.1, 0.0) - 1
    assert 8.0 < e5 / e6 < 12.0, f"errors {e5:.3e} (kappa 1e5), {e6:.3e} (kappa 1e6)"


# ------------------------------------------------------------------ CLI
def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "eye_orbit_core.cli", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=120)


@pytest.mark.parametrize("activation", [0.0, 0.1129, 0.5])
def test_material_curve_cli_json(tmp_path, activation):
    out = tmp_path / "curve.json"
    p = run_cli("material-curve", "--parameter-set", "seed", "--activation", str(activation),
                "--stretch", "0.9:1.3:0.05", "--json", str(out))
    assert p.returncode == 0, p.stderr
    data = json.loads(out.read_text())
    assert data["parameter_set"] == "seed" and data["activation"] == activation
    lam = np.array(data["stretch"])
    assert np.allclose(lam, np.linspace(0.9, 1.3, 9), rtol=0, atol=1e-12), f"stretch grid {lam}"
    P = np.array(data["nominal_stress_Pa"])
    closed = uniaxial_closed_form(lam, activation)
    nz = np.abs(closed) > 1e-12
    assert np.all(np.abs(P[nz] / closed[nz] - 1) < 1e-9), f"max rel error {np.max(np.abs(P[nz] / closed[nz] - 1)):.2e}"
    assert np.all(np.abs(P[~nz]) < 1e-12)
    # the printed table carries the same numbers
    rows = [line.split() for line in p.stdout.splitlines() if line.strip() and not line.startswith("#")]
    assert len(rows) == 9
    assert np.allclose([float(r[1]) for r in rows], P, rtol=1e-7, atol=1e-12)


def test_material_curve_cli_entry_point(tmp_path):
    exe = Path(sys.executable).with_name("eye-orbit")
    if not exe.exists():
        pytest.fail(f"console script {exe} is not installed")
    out = tmp_path / "c.json"
    p = subprocess.run([str(exe), "material-curve", "--activation", "0.1129", "--stretch", "1:1.2:0.1",
                        "--json", str(out)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    P = json.loads(out.read_text())["nominal_stress_Pa"]
    assert np.allclose(P, uniaxial_closed_form(np.array([1.0, 1.1, 1.2]), 0.1129), rtol=1e-9, atol=0)


@pytest.mark.parametrize("args,message", [
    (["--stretch", "1:0.9:0.1"], "STOP >= START"),
    (["--stretch", "0.9:1.1:0"], "STEP > 0"),
    (["--stretch", "abc"], "START:STOP:STEP"),
    (["--parameter-set", "nonexistent"], "unknown parameter set 'nonexistent'"),
    (["--activation", "-0.1"], "--activation must be in [0, 1]"),
    (["--activation", "1.5"], "--activation must be in [0, 1]"),
])
def test_material_curve_cli_bad_arguments(tmp_path, args, message):
    p = run_cli("material-curve", *args, "--json", str(tmp_path / "x.json"))
    assert p.returncode != 0, f"exit 0 for {args}"
    assert message in p.stderr, f"stderr does not name the problem ({message!r}): {p.stderr!r}"
    assert not (tmp_path / "x.json").exists(), "a JSON file was written despite the error"
