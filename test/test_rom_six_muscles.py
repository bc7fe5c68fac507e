"""The six-muscle reduced model: its training design (torsion spanned by the SO/IO pair, the
four-recti design untouched), the shipped coarse6 file (hash, provenance, errors), and the ROM
against the FE on held-out steps that move all six muscles (slow)."""
import json

import numpy as np
import pytest

from eye_orbit_core.reduced import training_set as ts
from eye_orbit_core.reduced.plant import ROM_DIR, shipped_path

SIX = ["LR", "MR", "SR", "IR", "SO", "IO"]
REST6 = {"LR": 0.0908, "MR": 0.0838, "SR": 0.0896, "IR": 0.0785, "SO": 0.0629, "IO": 0.0504}
SHIPPED = ROM_DIR / "coarse6.npz"


def ladder(rest):
    lad = {"rest": dict(rest)}
    for d, ag, ant in (("left", "LR", "MR"), ("right", "MR", "LR"), ("up", "SR", "IR"), ("down", "IR", "SR")):
        lad[d] = {"targets_deg": [10.0, 20.0, 25.0, 30.0], "k": [0.06, 0.24, 0.41, 0.65], "agonist": ag,
                  "antagonist": ant}
    return lad


def _activations(case, muscles):
    sched = ts.Schedule(case)
    t = np.arange(int(round(sched.duration / 1e-3))) * 1e-3
    return np.array([[sched(x)[m] for m in muscles] for x in t])


# ------------------------------------------------------------------ design (fast)
def test_six_muscle_design_spans_torsion_with_both_signs_within_the_budget():
    design = ts.six_muscle_design()
    lad = ladder(REST6)
    cases = [ts.resolve(c, lad, "left", SIX) for c in ts.trajectory_cases(design)]
    holds = ts.hold_cases(design, lad)
    so, io = SIX.index("SO"), SIX.index("IO")
    moved_up, moved_down = False, False
    for c in cases:
        a = _activations(c, SIX)
        if "oblique_gain" not in c:  # recti-only cases: the obliques held at rest
            assert np.all(a[:, so] == REST6["SO"]) and np.all(a[:, io] == REST6["IO"]), c["label"]
            continue
        # reciprocal pair: where one oblique rises above rest the other is not above it
        up, down = a[:, io] > REST6["IO"] + 0.02, a[:, so] > REST6["SO"] + 0.02
        moved_up |= bool(np.any(up & (a[:, so] <= REST6["SO"])))
        moved_down |= bool(np.any(down & (a[:, io] <= REST6["IO"])))
    assert moved_up and moved_down
    # looking up: IO above, SO below rest (and the reverse looking down), as a Listing planner does
    acts, _ = ts.step_activations(lad, (0.0, -20.0), design.oblique_gain)
    assert acts["IO"] > REST6["IO"] and acts["SO"] < REST6["SO"] and acts["SR"] > REST6["SR"]
    acts, _ = ts.step_activations(lad, (0.0, 20.0), design.oblique_gain)
    assert acts["SO"] > REST6["SO"] and acts["IO"] < REST6["IO"] and acts["IR"] > REST6["IR"]
    torsion = [h for h in holds if h["gaze_deg"] == [0.0, 0.0]]
    assert sorted(np.sign(h["activations"]["SO"] - REST6["SO"]) for h in torsion) == [-1, 1]
    assert {c["kind"] for c in cases} == {"saccades", "random"}
    steps = sum(c["duration_s"] for c in cases) / 1e-3
    assert 1200 <= steps <= 1600
    json.dumps(cases)
    # the random sequences jitter all six muscles
    rnd = [c for c in cases if c["kind"] == "random"]
    assert rnd and all(np.ptp(c["knots"][m]) > 0 for c in rnd for m in SIX)
    # the check for a six-muscle model is held out and moves the obliques too
    check = ts.for_six_muscles(ts.check_design(saccades=1))
    held = [ts.resolve(c, lad, "left", SIX) for c in ts.trajectory_cases(check)]
    assert all(c.get("oblique_gain") for c in held)
    trained = {json.dumps(c.get("profiles") or c.get("knots"), sort_keys=True) for c in cases}
    assert not trained & {json.dumps(c.get("profiles") or c.get("knots"), sort_keys=True) for c in held}


def test_oblique_cases_need_the_obliques_and_the_four_recti_keys_stay():
    design = ts.six_muscle_design()
    rest4 = {m: REST6[m] for m in SIX[:4]}
    case = [c for c in ts.trajectory_cases(design) if c.get("oblique_gain")][0]
    with pytest.raises(ValueError, match="moves the obliques"):
        ts.resolve(case, ladder(rest4), "left", SIX[:4])
    with pytest.raises(ValueError, match="oblique_gain > 0"):
        ts.Design(torsion_holds=(0.05,))
    # the four-recti design's cases (hence the keys of existing stores) are as before the
    # six-muscle design: these are the keys the design had before it, with this ladder
    four = ts.training_design()
    keys = [ts.key(c, ["h", "fe"]) for c in ts.hold_cases(four, ladder(rest4))[:1]]
    keys += [ts.key(ts.resolve(c, ladder(rest4), "left", SIX[:4]), ["h", "fe"])
             for c in ts.trajectory_cases(four)[:1]]
    assert all("oblique_gain" not in c for c in ts.trajectory_cases(four))
    assert keys == ["hold-a5a9b0cf1cfe", "saccades-01031f015061"]


def test_a_wild_newton_trial_of_a_cable_is_non_finite_not_an_exception():
    """Training runs step the FE through bursts whose Newton trials can be far out; the line
    search rejects a non-finite residual and halves, but an exception ended the run. A cable at a
    trial that puts its last pulley inside the globe, or that stretches it past the passive
    exponential's range, gives a non-finite load; a sane pose stays finite."""
    from eye_orbit_core import config
    from eye_orbit_core.simulation import build_model
    _, _, m = build_model("coarse6", config.load("calibrated"), "left")
    io, so = m.cables["IO"], m.cables["SO"]
    towards = (io.last_pulley - io.centre) / np.linalg.norm(io.last_pulley - io.centre)
    load = io.load(0.0, 5e-3 * towards, np.eye(3))  # the pulley 10.3 mm from the centre, r = 12 mm
    assert not np.isfinite(load.force).any() and not np.isfinite(load.stiffness).any()
    assert np.isfinite(so.law.tension(3.0 * so.reference_length)[0])  # large, still finite
    assert so.law.tension(8.0 * so.reference_length)[0] == np.inf  # the exponential overflows: inf
    ok = io.load(0.0, np.zeros(3), np.eye(3))
    assert np.isfinite(ok.force).all() and np.isfinite(ok.stiffness).all()


# ------------------------------------------------------------------ the shipped file
@pytest.mark.skipif(not SHIPPED.is_file(), reason="no coarse6 reduced model shipped")
def test_the_shipped_coarse6_rom_loads_with_the_six_muscle_models_hash():
    from eye_orbit_core import config
    from eye_orbit_core.reduced import ModelMismatchError, ReducedModel
    from eye_orbit_core.simulation import build_model, model_hash
    assert shipped_path("coarse6") == SHIPPED
    cfg = config.load("calibrated")
    hashes = {}
    for eye in ("left", "right"):
        _, mesh, m = build_model("coarse6", cfg, eye)
        hashes[eye] = model_hash(mesh, cfg, eye, m.cable_spec())
    rom = ReducedModel.load(SHIPPED, hashes["left"])
    meta = rom.metadata
    assert meta["model_hash"] == hashes and meta["model"] == "coarse6" and meta["parameter_set"] == "calibrated"
    assert meta["command"].startswith("eye-orbit rom train") and meta["machine"]["cpu"]
    assert list(meta["rest_activations"]) == SIX and set(meta["envelope"]["activation_max"]) == set(SIX)
    used = [c for c in meta["training"] if c["used"]]
    assert any(c.get("oblique_gain") for c in used) and any(c["kind"] == "random" for c in used)
    assert meta["design"]["oblique_gain"] > 0
    # trained on the six-muscle model: the four-recti model's hash is refused, naming the fix
    _, mesh4, _ = build_model("coarse", cfg, "left")
    with pytest.raises(ModelMismatchError, match="eye-orbit rom train"):
        ReducedModel.load(SHIPPED, model_hash(mesh4, cfg, "left"))


def test_no_paper6_rom_is_a_clear_error():
    with pytest.raises(FileNotFoundError, match="eye-orbit rom train --model paper6"):
        shipped_path("paper6")


# ------------------------------------------------------------------ against the FE (slow)
STEPS = 12


def _six_muscle_steps(rest):
    """Held-out activations moving all six: MR and SR up, LR and IR down, the IO up and the SO
    down (an up-right Listing-style move), ramped over the first 6 ms."""
    target = dict(rest, MR=0.30, LR=0.03, SR=0.25, IR=0.03, IO=0.15, SO=0.02)
    return [{m: rest[m] + min(1.0, (k + 1) / 6) * (target[m] - rest[m]) for m in SIX} for k in range(STEPS)]


@pytest.mark.slow
@pytest.mark.skipif(not SHIPPED.is_file(), reason="no coarse6 reduced model shipped")
def test_shipped_coarse6_rom_follows_the_fe_and_rests_with_its_torsion():
    """Backend rom on coarse6 without a file is the shipped ROM. Its rest is the six-muscle FE rest
    (torsion below 0.01 deg, as the FE's); on held-out steps moving all six muscles its gaze
    (yaw, pitch and torsion) stays within 10 % of the FE's motion (the bound of the four-recti
    test in test_rom_backend.py)."""
    from eye_orbit_core.simulation import Simulation
    rom = Simulation("coarse6", backend="rom")
    assert rom.describe()["backend"] == "rom" and rom.describe()["rom_file"] == str(SHIPPED)
    fe = Simulation("coarse6", backend="fe")
    fe_rest, rom_rest = np.degrees(fe.outputs()["fick"]), np.degrees(rom.outputs()["fick"])
    assert abs(fe_rest[2]) < 0.01 and abs(rom_rest[2]) < 0.01, (fe_rest, rom_rest)
    assert np.abs(rom_rest - fe_rest).max() < 0.005
    for m in SIX:  # the check's rest-tension target, 1 % (trained section weights for the recti; measured 0.1 %)
        assert rom.outputs()["muscle_tension"][m] == pytest.approx(fe.outputs()["muscle_tension"][m], rel=1e-2)
    for m in ("SO", "IO"):  # a cable's tension is its law at the exact globe state: the FE's own
        assert rom.outputs()["muscle_tension"][m] == pytest.approx(fe.outputs()["muscle_tension"][m], rel=1e-9)
    acts = _six_muscle_steps(fe.rest_activations)
    fe_g, rom_g = [], []
    for a in acts:
        for sim, out in ((fe, fe_g), (rom, rom_g)):
            sim.set_activations(a)
            sim.step()
            out.append(np.degrees(sim.outputs()["fick"]))
    fe_g, rom_g = np.array(fe_g) - fe_rest, np.array(rom_g) - fe_rest
    motion = np.linalg.norm(fe_g[-1])
    err = np.linalg.norm(rom_g - fe_g, axis=1).max()
    assert abs(fe_g[-1, 2]) > 0.1 and motion > 1.0, fe_g[-1]  # the sequence turns the eye, torsion too
    assert err < 0.1 * motion, (err, motion, fe_g[-1], rom_g[-1])
    assert not rom.envelope_warnings()


@pytest.mark.slow
@pytest.mark.ros
@pytest.mark.skipif(not SHIPPED.is_file(), reason="no coarse6 reduced model shipped")
def test_node_on_coarse6_with_the_default_backend_runs_the_shipped_rom():
    rclpy = pytest.importorskip("rclpy")
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from eye_orbit_ros.eye_dynamics import EyeDynamics
    ctx = Context()
    rclpy.init(context=ctx, domain_id=96)
    node = None
    try:
        node = EyeDynamics(autostart=False, context=ctx, parameter_overrides=[Parameter("model", value="coarse6")])
        d = node.sim.describe()
        assert d["backend"] == "rom" and d["rom_file"] == str(SHIPPED) and d["muscles"] == SIX
        ok, msg = node.runner.step()
        assert ok, msg
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.shutdown(context=ctx)
