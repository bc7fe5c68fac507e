"""`eye-orbit rom train` / `rom check`: the designed training set, the Dask runs (one worker and
two give the same model; a stopped training resumes from its store, a re-run re-fits without
FE), the command line's errors, and the shipped coarse reduced model."""
import json
import shutil
import types

import numpy as np
import pytest

from eye_orbit_core import cli
from eye_orbit_core.experiments import rom
from eye_orbit_core.reduced import training_set as ts
from eye_orbit_core.reduced.plant import ROM_DIR
from eye_orbit_core.saccade import SaccadePlanner

MUSCLES = ["LR", "MR", "SR", "IR"]
REST = {"LR": 0.10, "MR": 0.08, "SR": 0.09, "IR": 0.08}


def ladder(reach=25.0):
    """A step-activation ladder as the ladder cases find it (agonist increment k per target)."""
    lad = {"rest": dict(REST)}
    for d, ag, ant in (("left", "LR", "MR"), ("right", "MR", "LR"), ("up", "SR", "IR"), ("down", "IR", "SR")):
        targets = [t for t in (5.0, 10.0, 15.0, 20.0, 25.0, 30.0) if t <= reach]
        lad[d] = {"targets_deg": targets, "k": [0.012 * t for t in targets], "agonist": ag, "antagonist": ant}
    return lad


def test_the_designed_set_covers_8_directions_all_kinds_and_the_step_budget():
    design = ts.training_design()
    assert {c["direction"] for c in ts.ladder_cases(design)} == set(ts.SEMI_AXES)
    cases = [ts.resolve(c, ladder(), "left", MUSCLES) for c in ts.trajectory_cases(design)]
    kinds, directions = set(), set()
    for c in cases:
        if c["kind"] == "saccades":
            for kind, d in ts.saccade_kinds(c):
                kinds.add(kind)
                if kind == "from primary":
                    directions.add(tuple(np.round(d, 6)))
    assert directions == {tuple(np.round(v, 6)) for v in ts.DIRECTIONS.values()}
    assert kinds == {"from primary", "return to primary", "eccentric"}
    assert sum(c["kind"] == "random" for c in cases) == 2
    holds = ts.hold_cases(design, ladder())
    assert len(holds) == 4 and {tuple(np.sign(h["gaze_deg"])) for h in holds} == {(1, 1), (1, -1), (-1, 1), (-1, -1)}
    amplitudes = [a for _, a in design.out_and_back]
    assert min(amplitudes) <= 10 and max(amplitudes) == 30
    steps = sum(c["duration_s"] for c in cases) / 1e-3
    assert 2500 <= steps <= 3500
    json.dumps(cases)  # the cases are plain data: the metadata lists them
    # the check's cases are held out: none of its activation schedules is a training one
    held = [ts.resolve(c, ladder(), "left", MUSCLES) for c in ts.trajectory_cases(ts.check_design())]
    trained = {json.dumps(c.get("profiles") or c.get("knots"), sort_keys=True) for c in cases}
    assert not trained & {json.dumps(c.get("profiles") or c.get("knots"), sort_keys=True) for c in held}
    assert 600 <= sum(c["duration_s"] for c in held) / 1e-3 <= 900


def test_saccade_profiles_are_the_planners_and_past_the_reach_are_capped():
    lad = ladder(reach=20.0)
    fake = types.SimpleNamespace(muscles=MUSCLES, eye="left", rest_activations=dict(REST))
    planner = SaccadePlanner(fake, search=False)
    step, used = ts.step_activations(lad, (-15.0, 0.0))
    assert used == [-15.0, 0.0] and step["MR"] == pytest.approx(REST["MR"] + 0.18) and step["LR"] == 0.0
    planner._steps[(True, -15.0)] = step  # what the planner's static search would have found
    mine = ts.saccade_profile(REST, step, (0.0, 0.0), (-15.0, 0.0), 0.005, "left", MUSCLES)
    theirs = planner.plan(15.0, "right", t0=0.005)
    for t in np.arange(0.0, 0.2, 1e-3):
        assert mine(t) == pytest.approx(theirs(t), abs=1e-12)
    # a diagonal drives both pairs with one pulse; beyond the reach (20 deg) the target is capped
    case = ts.resolve({"kind": "saccades", "label": "x", "start_deg": [0.0, 0.0], "duration_s": 0.1,
                       "saccades": [{"target_deg": [30.0, -30.0], "t0_s": 0.005}]}, lad, "left", MUSCLES)
    s = case["saccades"][0]
    assert s["capped"] and s["target_used_deg"] == [20.0, -20.0]
    pairs = case["profiles"][0]["info"]["pairs"]
    assert {(p["agonist"], p["antagonist"]) for p in pairs} == {("LR", "MR"), ("SR", "IR")}
    a = ts.Schedule(case)(0.02)
    assert a["MR"] == 0.0 and a["IR"] == 0.0 and a["LR"] > step["MR"] and a["SR"] > REST["SR"]


def test_cli_bad_arguments_give_clear_errors(tmp_path, capsys):
    def fails(argv, match):
        with pytest.raises(SystemExit) as e:
            cli.main(argv)
        text = str(e.value.code) + capsys.readouterr().err
        assert match in text, text
    out = str(tmp_path / "m.npz")
    fails(["rom", "train", "--out", str(tmp_path / "nowhere" / "m.npz")], "does not exist")
    fails(["rom", "train", "--out", str(tmp_path / "m.txt")], "must end in .npz")
    fails(["rom", "train", "--out", out, "--workers", "0"], "--workers must be at least 1")
    fails(["rom", "train", "--out", out, "--ecsw-tol", "2"], "--ecsw-tol must be in (0, 1)")
    fails(["rom", "train", "--out", out, "--saccade-ms", "5"], "saccade_s must be > 20 ms")
    fails(["rom", "train", "--out", out, "--model", "fine"], "invalid choice")
    fails(["rom", "check", str(tmp_path / "none.npz"), "--out", str(tmp_path / "c")], "does not exist")
    (tmp_path / "bad.npz").write_text("not a model")
    fails(["rom", "check", str(tmp_path / "bad.npz"), "--out", str(tmp_path / "c")], "not readable")
    fails(["rom"], "required")


@pytest.mark.skipif(not (ROM_DIR / "coarse.npz").is_file(),
                    reason="no coarse reduced model shipped yet: `eye-orbit rom train --model coarse` (docs/rom.md)")
def test_the_shipped_coarse_rom_loads_with_the_models_hash():
    from eye_orbit_core import config
    from eye_orbit_core.reduced import ModelMismatchError, ReducedModel
    from eye_orbit_core.simulation import load_mesh, model_hash
    path = ROM_DIR / "coarse.npz"
    cfg = config.load("calibrated")
    hashes = {eye: model_hash(load_mesh("coarse", eye), cfg, eye) for eye in ("left", "right")}
    m = ReducedModel.load(path, hashes["left"])
    meta = m.metadata
    assert meta["model_hash"] == hashes and meta["trained_eye"] == "left"
    assert meta["model"] == "coarse" and meta["parameter_set"] == "calibrated"
    assert meta["command"].startswith("eye-orbit rom train") and meta["wall_time_s"] > 0 and meta["machine"]["cpu"]
    env = meta["envelope"]
    assert len(env["q_min"]) == len(env["q_max"]) == m.r and set(env["activation_max"]) == set(MUSCLES)
    used = [c for c in meta["training"] if c["used"]]
    # the shipped model is trained on a partial set (docs/rom.md): holds, saccades and random
    # sequences, every used case's states in it, stopped cases listed and not used
    assert {"hold", "saccades", "random"} <= {c["kind"] for c in used}
    assert all(c["stopped"] is None for c in used)
    assert sum(c["steps"] for c in used) < meta["n_states"]
    with pytest.raises(ModelMismatchError, match="eye-orbit rom train"):
        ReducedModel.load(path, "0" * 16)


TINY = ts.Design(ladder_deg=(1.0,), out_and_back=(("left", 1.0),), eccentric=(), diagonal_holds_deg=1.0,
                 saccade_s=0.021, random_sequences=1, random_s=0.003)


@pytest.mark.slow
def test_tiny_training_one_worker_equals_two_and_a_stopped_one_resumes(tmp_path):
    """A tiny design (FE: 4 one-target ladders, 4 holds, a 1 deg saccade and its return, 3 random
    steps): two workers and one
    give the same states and the same model; with its store a re-run needs no FE (an unreachable
    scheduler is never contacted), and a stopped run (a case missing) runs only what is missing."""
    kw = dict(design=TINY, energy_tol=1e-4, max_modes=6, ecsw_tol=1e-2, ecsw_every=4, log=lambda *a: None)
    two = rom.train("coarse", "calibrated", tmp_path / "two.npz", workers=2, **kw)
    store_one = tmp_path / "one.npz.trajectories"
    store_one.mkdir()
    for p in (tmp_path / "two.npz.trajectories").glob("ladder-*.pkl"):  # the ladder is not what differs
        shutil.copy(p, store_one)
    one = rom.train("coarse", "calibrated", tmp_path / "one.npz", workers=1, **kw)
    assert np.array_equal(one.V, two.V)
    assert np.array_equal(one.sampling.elements, two.sampling.elements)
    assert np.array_equal(one.sampling.element_weights, two.sampling.element_weights)
    assert one.metadata["envelope"] == two.metadata["envelope"]
    kinds = [c["kind"] for c in two.metadata["training"]]
    assert kinds.count("saccades") == 1 and kinds.count("random") == 1 and kinds.count("hold") == 4
    # re-fit from the store: no FE, so no scheduler needed
    refit = rom.train("coarse", "calibrated", tmp_path / "two.npz", scheduler="tcp://127.0.0.1:9", **kw)
    assert np.array_equal(refit.V, two.V)
    # a run stopped before its last case: only that one runs again
    stored = sorted((tmp_path / "two.npz.trajectories").glob("saccades-*.pkl"))
    before = {p: p.stat().st_mtime_ns for p in stored}
    stored[0].unlink()
    with pytest.raises(ConnectionError):
        rom.train("coarse", "calibrated", tmp_path / "two.npz", scheduler="tcp://127.0.0.1:9", **kw)
    again = rom.train("coarse", "calibrated", tmp_path / "two.npz", workers=1, **kw)
    assert np.array_equal(again.V, two.V)
    assert all(p.stat().st_mtime_ns == t for p, t in before.items() if p != stored[0])


def test_check_figures_are_the_errors_of_the_rom_runs_against_the_fe_runs(tmp_path):
    """compare() on made-up runs with known errors: a 0.05 deg yaw offset, one muscle's tension 2 %
    of its peak off, a rest tension 0.5 % off, a static position 0.3 deg off (a FAIL)."""
    t = np.arange(0.0, 0.0505, 1e-3)
    fick = np.zeros((len(t), 3))
    fick[:, 0] = np.radians(10.0) * np.minimum(t / 0.02, 1.0)
    tension = np.tile([0.08, 0.10, 0.09, 0.08], (len(t), 1))
    tension[:, 1] += 0.1 * np.minimum(t / 0.02, 1.0)  # MR peaks at 0.2 N
    fe_run = {"t": t, "fick": fick, "tension": tension, "stopped": None, "wall_time_s": 1.0}
    rom_run = dict(fe_run, fick=fick + [np.radians(0.05), 0.0, 0.0], tension=tension + [0.0, 0.004, 0.0, 0.0])
    case = {"kind": "saccades", "label": "left 10", "start_deg": [0.0, 0.0], "duration_s": 0.05,
            "saccades": [{"target_deg": [10.0, 0.0], "t0_s": 0.0}]}
    rest = {"kind": "hold", "label": "rest", "gaze_deg": [0.0, 0.0], "activations": dict(REST)}
    static = {"kind": "hold", "label": "static left", "gaze_deg": [25.0, 0.0], "activations": dict(REST)}
    fe_rest = {"fick": np.zeros(3), "tension": np.array([0.08, 0.08, 0.08, 0.08]), "stopped": None}
    rom_rest = dict(fe_rest, tension=fe_rest["tension"] * [1.005, 1.0, 1.0, 1.0])
    fe_static = {"fick": np.radians([25.0, 0.0, 0.0]), "tension": np.ones(4), "stopped": None}
    rom_static = dict(fe_static, fick=np.radians([25.3, 0.0, 0.0]))
    s = rom.compare([(case, fe_run), (rest, fe_rest), (static, fe_static)],
                    [(case, rom_run), (rest, rom_rest), (static, rom_static)], MUSCLES, tmp_path)
    assert s["gaze_rms_deg"] == pytest.approx(0.05) and s["gaze_max_deg"] == pytest.approx(0.05)
    assert s["final_position_error_deg"] == pytest.approx([0.05])
    assert s["tension_max_pct"] == pytest.approx(2.0)
    assert s["tension_rms_pct"] == pytest.approx(np.sqrt(4.0 / 4))  # one muscle of four at 2 %
    assert s["rest_tension"]["LR"]["error_pct"] == pytest.approx(0.5)
    assert s["static_positions"]["static left"]["error_deg"] == pytest.approx(0.3)
    assert s["pass"] == {"gaze_rms": True, "gaze_max": True, "final_position": True, "tension_rms": True,
                         "tension_max": True, "rest_tensions": True, "static_positions": False,
                         "all_runs_complete": True}
    assert (tmp_path / "left_10.png").stat().st_size > 10_000
    assert any("FAIL" in line and "static" in line for line in rom.verdict_lines(s))
