"""Simulation(backend="rom"): the reduced model behind the same interface as the FE model.

A small reduced model is trained from a few FE steps of the coarse eye (conftest.small_rom) (its accuracy is
not the point: the shipped models' accuracy is checked by `eye-orbit rom check` and
test_rom_training.py); these tests check the plumbing: outputs, mirroring for the other eye,
repeatability, the envelope, the planner's statics, and clear errors."""
import numpy as np
import pytest

from eye_orbit_core import reduced
from eye_orbit_core.gaze import fick_angles
from eye_orbit_core.simulation import Simulation

@pytest.fixture(scope="module")
def fe_run(small_rom):
    return small_rom["sim"], small_rom["states"], small_rom["activations"]


@pytest.fixture(scope="module")
def rom_file(small_rom):
    return small_rom["path"]


def _run(sim, acts):
    out = []
    for a in acts:
        sim.set_activations(a)
        sim.step()
        out.append(sim.outputs())
    return out


def test_rom_backend_has_the_fe_outputs_and_says_what_runs(fe_run, rom_file):
    fe, states, acts = fe_run
    sim = Simulation("coarse", backend="rom", rom=rom_file)
    d = sim.describe()
    assert d["backend"] == "rom" and d["rom_file"] == str(rom_file) and len(d["rom_sha256"]) == 64
    assert Simulation("coarse").describe()["backend"] == "fe"
    fe_out = Simulation("coarse").outputs()
    out = sim.outputs()
    assert set(out) == set(fe_out)
    # its own rest is near the FE's: the model was trained on that rest
    assert np.degrees(np.abs(out["fick"] - fe_out["fick"])).max() < 0.2
    for m in sim.muscles:
        assert out["muscle_length"][m] == pytest.approx(fe_out["muscle_length"][m], rel=1e-3)
    ro = _run(sim, acts)
    for k, o in enumerate(ro):
        for v in o.values():
            vals = list(v.values()) if isinstance(v, dict) else [v]
            assert all(np.all(np.isfinite(x)) for x in vals)
    # trained on exactly this run: it follows the FE's yaw (about 3 deg in 8 ms)
    fe_yaw = np.degrees([fick_angles(s.bodies[0].R)[0] for s in states[1:]])
    rom_yaw = np.degrees([o["fick"][0] for o in ro])
    assert abs(fe_yaw[-1]) > 1.0
    assert np.abs(rom_yaw - fe_yaw).max() < 0.1 * abs(fe_yaw[-1])
    assert sim.full_state().u.shape == fe.state.u.shape


def test_the_other_eye_runs_the_mirror_image(fe_run, rom_file):
    _, _, acts = fe_run
    left = _run(Simulation("coarse", backend="rom", rom=rom_file), acts)
    right_sim = Simulation("coarse", eye="right", backend="rom", rom=rom_file)
    assert right_sim.describe()["model_hash"] != Simulation("coarse", backend="rom", rom=rom_file).model_hash
    right = _run(right_sim, acts)
    for lo, ro in zip(left, right):
        # mirror y -> -y: yaw and roll change sign, pitch does not; tensions are the same
        assert ro["fick"] == pytest.approx(lo["fick"] * np.array([-1.0, 1.0, -1.0]), abs=1e-9)
        for m in lo["muscle_tension"]:
            assert ro["muscle_tension"][m] == pytest.approx(lo["muscle_tension"][m], rel=1e-7)


def test_reset_and_restore_repeat_a_run_exactly(fe_run, rom_file):
    _, _, acts = fe_run
    sim = Simulation("coarse", backend="rom", rom=rom_file)
    first = _run(sim, acts[:4])
    snap = sim.snapshot()
    later = _run(sim, acts[4:])
    sim.reset()
    again = _run(sim, acts[:4])
    sim.restore(snap)
    later_again = _run(sim, acts[4:])
    for a, b in zip(first, again):  # what replay relies on: a reset run repeats a fresh one bit for bit
        assert np.array_equal(a["quaternion_xyzw"], b["quaternion_xyzw"])
        assert a["muscle_tension"] == b["muscle_tension"]
    # a restored run starts with a fresh integrator (no kept tangent), as the FE's: the same to
    # the Newton tolerance, not bit for bit (REALTIME_NEWTON: 6e-5 deg from a 1e-10 solve on the
    # step bench's sequence; these few steps agree far closer)
    for a, b in zip(later, later_again):
        assert np.degrees(np.abs(a["fick"] - b["fick"])).max() < 1e-5


def test_envelope_warns_outside_what_training_saw(fe_run, rom_file):
    sim = Simulation("coarse", backend="rom", rom=rom_file)
    assert sim.envelope_warnings() == []
    sim.set_activations({"MR": 1.0, "LR": 0.0})
    warnings = sim.envelope_warnings()
    assert any("activation of MR" in w for w in warnings)
    for _ in range(10):
        sim.step()
    assert any("reduced coordinates outside" in w for w in sim.envelope_warnings())
    assert Simulation("coarse").envelope_warnings() == []


def test_a_published_tension_no_fe_gives_is_warned(fe_run, rom_file):
    from eye_orbit_core.reduced.plant import TENSION_LIMIT
    sim = Simulation("coarse", backend="rom", rom=rom_file)
    eye = sim._eye
    sim.step()
    tensions = sim.outputs()["muscle_tension"]
    limits = eye.tension_limit
    assert set(limits) == {"LR", "MR", "SR", "IR"}
    # the limit is TENSION_LIMIT x max_active_stress x the mean cross-section: 1.2-1.5 N of active force
    assert all(1.0 < L / TENSION_LIMIT < 1.6 for L in limits.values())
    assert sim.tension_warnings() == []  # near rest: far below
    # limits below the published tensions stand in for a reduced state with a runaway tension
    eye.tension_limit = {k: 0.5 * tensions[k] for k in limits}
    warned = sim.tension_warnings()
    assert not any("tension" in w for w in sim.envelope_warnings())  # its own list: warned on its own
    assert len(warned) == 4 and any(w.startswith("MR tension") and "maximal active force" in w for w in warned)
    sim.step()  # a state whose tensions were not computed: nothing to check
    assert sim.tension_warnings() == []
    sim.outputs()
    sim.set_activations(dict(sim.rest_activations, MR=sim.rest_activations["MR"] + 0.01))
    assert sim.tension_warnings() == []  # those were of other activations
    assert Simulation("coarse").tension_warnings() == []


def test_planner_statics_run_on_the_reduced_model(fe_run, rom_file):
    from eye_orbit_core.saccade import SaccadePlanner
    sim = Simulation("coarse", backend="rom", rom=rom_file)
    planner = SaccadePlanner(sim, search=False)
    a = dict(sim.rest_activations, MR=0.2, LR=0.06)
    s = planner.static_state(a)
    assert isinstance(s, reduced.ReducedState)
    yaw = np.degrees(fick_angles(s.bodies[0].R)[0])
    assert yaw < -0.5  # MR pulls a left eye to the right (-yaw)
    # one kept solver, the cheap tangent first, one pseudo-time step (docs/rom.md)
    solver = planner._static_solver()
    assert solver.exact_tangent is False and solver.solvers[True].factorizations == 0
    assert [t for t, _ in solver.history] == [1.0]
    planner.static_state(dict(a, MR=0.25))
    assert planner._static_solver() is solver and len(solver.history) == 2


def test_bad_rom_arguments_are_clear_errors(rom_file, tmp_path):
    with pytest.raises(ValueError, match="backend must be one of fe, rom"):
        Simulation("coarse", backend="lumped")
    with pytest.raises(ValueError, match="does not exist"):
        Simulation("coarse", backend="rom", rom=tmp_path / "nope.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a model")
    with pytest.raises(ValueError, match="not readable"):
        Simulation("coarse", backend="rom", rom=bad)
    with pytest.raises(reduced.ModelMismatchError, match="eye-orbit rom train"):
        Simulation("coarse", "seed", backend="rom", rom=rom_file)
