"""The eye model on the coarse mesh: activation mapping, resting pretension, forced duction, CLI."""
import json
import subprocess
import sys

import numpy as np
import pytest

from eye_orbit_core import config, mesh_io
from eye_orbit_core.experiments import forced_duction, rest
from eye_orbit_core.materials import muscle
from eye_orbit_core.model import EyeModel, activation_to_wa


@pytest.fixture(scope="module")
def coarse():
    return mesh_io.load("coarse")


@pytest.fixture(scope="module")
def rest_result(coarse):
    model = EyeModel(coarse, "calibrated")
    result, state = rest.run(model)
    return model, result, state


def test_activation_mapping_is_the_exact_inverse_at_rest_length():
    # the max_active_stress mapping (the calibrated set before its Hill term) on the calibrated constants
    m = dict(config.load("calibrated")["muscle"], activation_mapping="max_active_stress")
    law = muscle(m["mu"], m["alpha"], m["beta"], m["w0"])
    for a in (0.0, 0.05, 0.3, 1.0):
        w = activation_to_wa(a, m)
        active = law.uniaxial_nominal_stress(1.0, w) - law.uniaxial_nominal_stress(1.0, 0.0)
        assert active == pytest.approx(a * m["max_active_stress"], rel=1e-12, abs=1e-9)
    seed = config.load("seed")["muscle"]
    assert activation_to_wa(0.37, seed) == 0.37
    # hill: the activation itself drives the Hill term
    assert activation_to_wa(0.37, config.load("calibrated")["muscle"]) == 0.37


def test_model_regions_and_constraints(coarse):
    model = EyeModel(coarse, "calibrated")
    assert model.muscles == ["LR", "MR", "SR", "IR"] and model.eye == "left"
    pb = model.problem
    assert pb.bodies[0].name == "globe"
    assert pb.bodies[0].mass == pytest.approx(1036.0 * 4 / 3 * np.pi * 0.012 ** 3)
    # the rigid globe carries exactly the globe-surface nodes
    assert np.array_equal(pb.bodies[0].nodes, coarse.node_sets["globe_surface"])
    with pytest.raises(ValueError, match="pretension is given for"):
        cfg = config.load("calibrated")
        cfg["muscle"]["pretension"] = {"LR": 0.08}
        EyeModel(coarse, cfg)


def test_rest_reaches_pretension_at_primary_gaze(rest_result):
    model, r, state = rest_result
    for m, err in r["tension_error_percent"].items():
        assert abs(err) <= 5.0, f"{m} tension {r['muscle_tension_N'][m]:.4f} N ({err:+.2f} %)"
    assert r["line_of_sight_error_deg"] <= 0.1
    assert abs(r["gaze_deg"][0]) <= 0.1 and abs(r["gaze_deg"][1]) <= 0.1
    # torsion is not controllable by the four recti: reported, and small
    assert abs(r["gaze_deg"][2]) < 1.0
    # established physically: the equilibrium is a converged static state with those activations
    res, _, _ = model.problem.evaluate(state, dynamic=False, want_K=False)
    assert np.linalg.norm(res) < 1e-6 * 0.08
    assert all(0.0 < a < 0.5 for a in r["rest_activations"].values())


def test_a_failed_rest_solve_leaves_the_model_as_it_was(coarse, monkeypatch):
    """The rest's targets are an argument and each static solve's activations a schedule given to
    that solve: a solve that fails mid-way (inside the schedule) leaves the model's held
    activations, its parameter set and the activations its FE problem sees as they were."""
    import copy
    from eye_orbit_core import equilibrium
    from eye_orbit_core.integrators import ConvergenceError, StaticSolver
    model = EyeModel(coarse, "calibrated")
    model.set_activations({"LR": 0.05, "MR": 0.06, "SR": 0.07, "IR": 0.08})
    held, cfg = dict(model.activation), copy.deepcopy(model.cfg)
    seen_inside = []
    solve = StaticSolver.solve

    def failing(self, state, t_end=None, steps=1):
        if len(seen_inside) == 1:
            seen_inside.append(model.problem.activation_at(0.5).copy())  # the ramp is in force here
            raise ConvergenceError("Newton did not converge (forced)")
        seen_inside.append(None)
        return solve(self, state, t_end, steps)

    monkeypatch.setattr(StaticSolver, "solve", failing)
    with pytest.raises(ConvergenceError, match="forced"):
        equilibrium.solve(model, pretension={"LR": 0.09, "MR": 0.09, "SR": 0.1, "IR": 0.1})
    held_wa = model.problem.activation_at(0.5)
    assert model.activation == held and model.cfg == cfg
    assert not np.array_equal(seen_inside[1], held_wa)   # inside the solve the schedule drove the problem
    assert model.w_a("MR", 0.5) == activation_to_wa(0.06, cfg["muscle"])  # and after it no longer does
    with pytest.raises(ValueError, match="pretension targets are given for"):
        equilibrium.solve(model, pretension={"LR": 0.08})


def test_forced_duction_within_collins_1981(coarse):
    model = EyeModel(coarse, "calibrated")
    k = {}
    for side, (lo, hi) in {"nasal": (0.090, 0.192), "temporal": (0.087, 0.135)}.items():
        r = forced_duction.run(model, side, steps=4)
        k[side] = r["stiffness_Nmm_per_deg"]
        assert lo <= k[side] <= hi, f"{side} stiffness {k[side]:.4f} N*mm/deg outside Collins [{lo}, {hi}]"
        # the eye turns toward the pulled side: nasal is -yaw for a left eye
        assert np.sign(r["rotation_deg"]) == (-1 if side == "nasal" else 1)
        rot = [p["rotation_deg"] for p in r["force_rotation_curve"]]
        assert np.all(np.diff(np.abs(rot)) > 0), "rotation must grow with the force"
        # the antagonist lengthens and the agonist shortens, by about r * angle (12 mm lever)
        dl = r["muscle_length_change_mm"]
        stretched, slack = ("LR", "MR") if side == "nasal" else ("MR", "LR")
        arc = 12.0 * np.radians(abs(r["rotation_deg"]))
        assert 0.3 * arc < dl[stretched] < 1.5 * arc, (side, dl, arc)
        assert -1.5 * arc < dl[slack] < -0.3 * arc, (side, dl, arc)


def test_experiment_cli_writes_json(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # meshio's reader opens the .h5 relative to the working directory
    exe = [sys.executable, "-m", "eye_orbit_core.cli"]
    p = subprocess.run(exe + ["experiment", "forced-duction", "--model", "coarse", "--parameter-set",
                              "calibrated", "--out", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    d = json.loads((tmp_path / "forced-duction.json").read_text())
    assert d["stiffness_nasal_Nmm_per_deg"] > 0 and d["stiffness_temporal_Nmm_per_deg"] > 0
    assert (tmp_path / "forced-duction.png").stat().st_size > 1000
    import meshio
    with meshio.xdmf.TimeSeriesReader(str(tmp_path / "forced-duction-nasal.xdmf")) as r:
        assert r.num_steps == 10
    assert "load step" in p.stderr  # progress is shown
    bad = subprocess.run(exe + ["experiment", "rest", "--parameter-set", "nope", "--out", str(tmp_path)],
                         capture_output=True, text=True)
    assert bad.returncode != 0 and "unknown parameter set 'nope'" in bad.stderr


def test_gaze_conventions():
    """REP-103 orbit frame: positive yaw looks left (+y), positive pitch looks down (-z)."""
    from eye_orbit_core.gaze import fick_angles, fick_matrix, gaze
    y, p, r = 0.3, -0.2, 0.1
    assert np.allclose(fick_angles(fick_matrix(y, p, r)), [y, p, r])
    assert gaze(fick_matrix(0.2, 0, 0))["line_of_sight"][1] > 0
    assert gaze(fick_matrix(0, 0.2, 0))["line_of_sight"][2] < 0
    q = gaze(fick_matrix(0.4, 0, 0))["quaternion_xyzw"]
    assert np.allclose(q, [0, 0, np.sin(0.2), np.cos(0.2)])
