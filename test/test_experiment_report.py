"""`eye-orbit experiment all` and its report: the target table from hand-made result dicts (no
simulation), report.md, the orchestration with the experiments replaced by stubs, and the
determinism of an experiment's JSON (forced duction run twice on the coarse mesh, ~1.5 min)."""
import copy
import json
import re
from pathlib import Path

import pytest

from eye_orbit_core import cli
from eye_orbit_core.experiments import report, run_one
from eye_orbit_core.experiments.run_one import ExperimentError, Options
from eye_orbit_core.integrators import ConvergenceError
from eye_orbit_core.saccade import main_sequence_duration

VALIDATION = Path(__file__).resolve().parents[1] / "docs" / "validation"


def _rest(tensions=(0.081, 0.079, 0.0805, 0.0798), gaze=(0.01, -0.02, -0.5)):
    names = ("LR", "MR", "SR", "IR")
    return {"muscle_tension_N": dict(zip(names, tensions)), "pretension_target_N": {m: 0.08 for m in names},
            "gaze_deg": list(gaze), "line_of_sight_error_deg": float((gaze[0] ** 2 + gaze[1] ** 2) ** 0.5),
            "wall_time_s": 123456.789}


def _forced_duction(nasal=0.12, temporal=0.11):
    return {"stiffness_nasal_Nmm_per_deg": nasal, "stiffness_temporal_Nmm_per_deg": temporal,
            "nasal": {"rotation_deg": -18.0, "torque_Nmm": -2.28, "wall_time_s": 1.0},
            "temporal": {"rotation_deg": 18.0, "torque_Nmm": 2.28, "wall_time_s": 1.0}}


def _saccade(amplitude=14.2, duration=None, velocity=420.0, mr=0.44, kind="pulse_step", requested=14.0):
    duration = main_sequence_duration(amplitude) * 1e3 if duration is None else duration
    info = {"kind": kind, "agonist": "MR", "antagonist": "LR"} if kind == "pulse_step" else \
        {"kind": kind, "muscle": "MR"}
    return {"parameter_set": "calibrated" if kind == "pulse_step" else "seed", "model": "coarse",
            "requested_amplitude_deg": requested if kind == "pulse_step" else None, "direction": "right",
            "profile": {"segments": {}, "info": info}, "amplitude_deg": amplitude, "duration_ms": duration,
            "peak_velocity_deg_s": velocity, "peak_force_N": {"LR": 0.05, "MR": mr, "SR": 0.1, "IR": 0.1},
            "final_gaze_deg": [-14.0, -0.5, 0.1], "overshoot_deg": 0.1,
            "planning_wall_time_s": 98765.4, "simulation_wall_time_s": 98765.4}


def _fat_deformation(near=0.45, far=0.10):
    bands = {"1-5": {"fraction_3d_mean": near, "fraction_2d_mean": near + 0.001},
             "15-22": {"fraction_3d_mean": far, "fraction_2d_mean": far - 0.001}}
    return {"bands": bands, "gaze_positions": [{"target_deg": t, "bands": bands} for t in (-10.0, 10.0)],
            "points": [], "wall_time_s": 1.0}


def _fat_modulus_sweep(gaze=(1.2e-4, 0.9e-4), fat200=(3e-4, 5e-4), fat400=(2.4e-4, 4e-4)):
    def case(E, g, fat):
        return {"intraconal_E_Pa": E, "amplitude_deg": 14.0, "peak_velocity_deg_s": 400.0,
                "gaze_difference_max_rad": g, "fat_rotation_rad": {"1-5": -0.1, "15-22": -0.01},
                "fat_rotation_difference_rad": {"1-5": fat[0], "15-22": -fat[1]}}
    return {"baseline_E_Pa": 300.0, "cases": [case(200.0, gaze[0], fat200), case(300.0, 0.0, (0.0, 0.0)),
                                              case(400.0, gaze[1], fat400)], "wall_time_s": 1.0}


def _pretension_sweep(v=(-0.50, -0.60), h=(-14.0, -13.95)):
    return {"cases": [{"vertical_pretension_N": T, "horizontal_displacement_deg": hh, "vertical_displacement_deg": vv,
                       "amplitude_deg": 14.0, "peak_velocity_deg_s": 400.0}
                      for T, hh, vv in zip((0.08, 0.1), h, v)], "wall_time_s": 1.0}


def good_results():
    return {"rest": _rest(), "forced-duction": _forced_duction(), "saccade": _saccade(),
            "fat-deformation": _fat_deformation(), "fat-modulus-sweep": _fat_modulus_sweep(),
            "pretension-sweep": _pretension_sweep()}


def by_target(rows, experiment, pattern):
    hits = [r for r in rows if r["experiment"] == experiment and re.search(pattern, r["target"])]
    assert len(hits) == 1, (experiment, pattern, [r["target"] for r in rows if r["experiment"] == experiment])
    return hits[0]


def test_every_target_met():
    rows = report.targets(good_results())
    assert [r["experiment"] for r in rows] == sorted((r["experiment"] for r in rows), key=report.EXPERIMENTS.index)
    judged = [r for r in rows if r["met"] is not None]
    assert judged and all(r["met"] and r["applies"] for r in judged), [r for r in judged if not r["met"]]
    assert len([r for r in rows if r["experiment"] == "rest"]) == 5          # four recti + gaze
    assert len([r for r in rows if r["experiment"] == "fat-modulus-sweep"]) == 4  # two cases x two targets
    smooth = by_target(rows, "saccade", "smooth")
    assert smooth["met"] is None and "not evaluated" in smooth["note"]


@pytest.mark.parametrize("name, result, pattern", [
    ("rest", _rest(tensions=(0.0850, 0.079, 0.0805, 0.0798)), "^LR tension"),   # +6.25 %
    ("rest", _rest(gaze=(0.08, 0.08, 0.0)), "gaze within"),                      # 0.113 deg
    ("forced-duction", _forced_duction(nasal=0.089), "nasal"),
    ("forced-duction", _forced_duction(temporal=0.16), "temporal"),              # the paper's value
    ("saccade", _saccade(amplitude=12.9), "amplitude"),
    ("saccade", _saccade(mr=0.50), r"peak agonist \(MR\) force"),
    ("saccade", _saccade(duration=67.0), "duration"),
    ("saccade", _saccade(velocity=1612.0), "peak velocity"),
    ("fat-deformation", _fat_deformation(near=0.55), "^rotation fraction 1-5"),
    ("fat-deformation", _fat_deformation(far=0.027), "^rotation fraction 15-22"),
    ("fat-modulus-sweep", _fat_modulus_sweep(gaze=(2e-5, 0.9e-4)), "E 200 Pa: gaze changes"),   # too small
    ("fat-modulus-sweep", _fat_modulus_sweep(gaze=(1.2e-4, 4e-4), fat400=(5e-4, 6e-4)), "E 400 Pa: gaze"),
    ("fat-modulus-sweep", _fat_modulus_sweep(fat400=(3e-4, 1e-5)), "E 400 Pa: fat rotations"),
    ("pretension-sweep", _pretension_sweep(v=(-0.50, -0.45)), "vertical displacement grows"),
    ("pretension-sweep", _pretension_sweep(h=(-9.32, -9.05)), "horizontal displacement unchanged"),
])
def test_a_target_not_met(name, result, pattern):
    results = good_results()
    results[name] = result
    rows = report.targets(results)
    row = by_target(rows, name, pattern)
    assert row["met"] is False
    others = [r for r in rows if r is not row and r["met"] is not None]
    assert all(r["met"] for r in others)


def test_tolerance_edges():
    rows = report.targets({"rest": _rest(tensions=(0.0839, 0.0761, 0.08, 0.08), gaze=(0.0999, 0.0, 0.0))})
    assert all(r["met"] for r in rows)                      # inside +-5 % and 0.1 deg
    rows = report.targets({"pretension-sweep": _pretension_sweep(h=(-14.0, -13.91))})
    assert by_target(rows, "pretension-sweep", "horizontal")["met"] is True
    rows = report.targets({"pretension-sweep": _pretension_sweep(h=(-14.0, -13.89))})
    assert by_target(rows, "pretension-sweep", "horizontal")["met"] is False


def test_main_sequence_references():
    assert report.peak_velocity_band(5.0) == (250.0, 350.0)
    assert report.peak_velocity_band(14.5) == (350.0, 500.0)
    assert report.peak_velocity_band(30.0) == (450.0, 650.0)
    lo, hi = report.peak_velocity_band(10.0)                 # docs/validation.md: about 300-450 at 10 deg
    assert 295 < lo < 310 and 420 < hi < 450
    assert report.peak_velocity_band(2.0) == (250.0, 350.0) and report.peak_velocity_band(40.0) == (450.0, 650.0)
    row = by_target(report.targets({"saccade": _saccade(amplitude=14.0, duration=52.0 * 1.19)}), "saccade", "duration")
    assert row["met"] and "52 ms" in row["target"] and "Carpenter" in row["target"]
    row = by_target(report.targets({"saccade": _saccade(amplitude=14.0, duration=52.0 * 1.21)}), "saccade", "duration")
    assert row["met"] is False
    row = by_target(report.targets({"saccade": _saccade()}), "saccade", "velocity")
    assert "Bahill" in row["target"]


def test_seed_ramp_targets_reported_with_a_note():
    """The seed set's saccade is the paper's ramp: the main sequence does not apply, but is
    still evaluated and shown; amplitude and force are the paper's own claims and apply."""
    rows = report.targets({"saccade": _saccade(amplitude=15.89, duration=17.0, velocity=1612.0, mr=0.746,
                                               kind="paper_ramp")})
    for pattern in ("duration", "peak velocity"):
        r = by_target(rows, "saccade", pattern)
        assert r["applies"] is False and r["met"] is False and "does not apply" in r["note"]
    for pattern in ("amplitude 14 ", "agonist"):
        r = by_target(rows, "saccade", pattern)
        assert r["applies"] is True and r["met"] is False


def test_other_amplitude_and_direction():
    """A 10 deg calibrated saccade: amplitude judged against the request, the 14-15 deg force
    range flagged as not applying; a leftward saccade's agonist is the LR (left eye)."""
    r = _saccade(amplitude=9.43, requested=10.0, duration=67.0, velocity=496.0, mr=0.259)
    rows = report.targets({"saccade": r})
    amp = by_target(rows, "saccade", "amplitude")
    assert amp["target"].startswith("amplitude 10 ") and amp["met"] is True and "14 deg" in amp["note"]
    force = by_target(rows, "saccade", "agonist")
    assert force["applies"] is False and "14-15 deg" in force["note"]
    left = copy.deepcopy(r)
    left["direction"], left["profile"] = "left", {}
    left["parameter_set"] = "calibrated"
    assert "(LR)" in by_target(report.targets({"saccade": left}), "saccade", "agonist")["target"]


def test_failed_experiment_and_unreadable_result():
    results = good_results()
    results["saccade"] = {"error": "eye-orbit experiment saccade: the recti reach -13.70 deg"}
    results["pretension-sweep"] = {"cases": "garbage"}
    rows = report.targets(results)
    sac = [r for r in rows if r["experiment"] == "saccade"]
    assert [r["target"] for r in sac] == report.STATIC_TARGETS["saccade"]
    assert all(r["met"] is None and r["result"] == "experiment failed" for r in sac)
    bad = [r for r in rows if r["experiment"] == "pretension-sweep"]
    assert len(bad) == 1 and bad[0]["met"] is None and "TypeError" in bad[0]["result"]
    assert all(r["met"] for r in rows if r["met"] is not None)


@pytest.mark.parametrize("name, path", [
    ("saccade", "saccade_coarse_seed.json")] + [
    (name, f"runs/coarse_calibrated/{name}.json") for name in report.EXPERIMENTS] + [
    (name, f"runs/paper_seed/{name}.json")  # runs that stopped early
    for name in ("saccade", "fat-modulus-sweep", "pretension-sweep")])
def test_shipped_results_are_readable(name, path):
    """The JSON the experiments really write (docs/validation/) has what the table needs."""
    rows = report.targets({name: json.loads((VALIDATION / path).read_text())})
    assert rows and all(r["target"] != "results readable" for r in rows)
    assert any(r["met"] is not None for r in rows)


def _write_pngs(out, names):
    for name in names:
        for png in report.OUTPUTS[name]["plots"]:
            (out / png).write_bytes(b"\x89PNG\r\n\x1a\n")


def test_report_md(tmp_path):
    results = good_results()
    results["fat-modulus-sweep"] = {"error": "ConvergenceError: residual is not finite | (an element inverted?)"}
    _write_pngs(tmp_path, [n for n in report.EXPERIMENTS if n != "fat-modulus-sweep"])
    (tmp_path / "fat-modulus-sweep.png").unlink(missing_ok=True)
    meta = {"model": "coarse", "parameter_set": "calibrated", "amplitude_deg": 14.0, "git_commit": "abc123",
            "command": ".venv/bin/eye-orbit experiment all --model coarse --parameter-set calibrated --out D"}
    path = report.write_report(str(tmp_path), results, meta)
    text = Path(path).read_text()
    assert Path(path) == tmp_path / "report.md"
    # header: model, parameter set, commit, the command; no dates, no wall times
    assert "`coarse`" in text and "`calibrated`" in text and "abc123" in text and meta["command"] in text
    assert not re.search(r"\b20\d\d-\d\d-\d\d\b", text)
    assert "123456" not in text and "98765" not in text and "wall_time" not in text
    # every referenced image exists, relative to the report; every plotted experiment is embedded
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert images and all(not Path(p).is_absolute() and (tmp_path / p).is_file() for p in images)
    plotted = [n for n in report.EXPERIMENTS if n != "fat-modulus-sweep"]
    assert set(images) == {p for n in plotted for p in report.OUTPUTS[n]["plots"]}
    # one section per experiment, the table header, the failure recorded
    for name in report.EXPERIMENTS:
        assert f"\n## {name}\n" in text
    assert text.count("| target | result | met? | note |") == len(report.EXPERIMENTS)
    assert "residual is not finite" in text and "**failed**" in text
    # deterministic: the same input gives the same page
    assert report.render(str(tmp_path), results, meta) == text


def test_report_flags_a_missing_plot(tmp_path):
    report.write_report(str(tmp_path), {"saccade": _saccade()}, {"model": "coarse", "parameter_set": "calibrated"})
    text = (tmp_path / "report.md").read_text()
    assert "![" not in text and "`saccade.png` missing" in text
    assert "git commit: not available" in text


def test_git_commit(tmp_path):
    c = report.git_commit()
    assert c is None or re.match(r"^[0-9a-f]{40}( \(uncommitted changes\))?$", c)
    assert report.git_commit(str(tmp_path)) is None     # outside a repository: None, no exception


def test_git_commit_flags_changed_code_not_changed_docs(tmp_path):
    import shutil
    import subprocess
    if shutil.which("git") is None:
        pytest.skip("no git")
    git = ["git", "-C", str(tmp_path), "-c", "user.name=t", "-c", "user.email=t@t"]
    for rel in ("eye_orbit_core/model.py", "config/calibrated.yaml", "docs/validation.md"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text("x\n")
    subprocess.run(git + ["init", "-q"], check=True)
    subprocess.run(git + ["add", "-A"], check=True)
    subprocess.run(git + ["commit", "-qm", "c"], check=True)
    sub = str(tmp_path / "eye_orbit_core")
    assert re.fullmatch(r"[0-9a-f]{40}", report.git_commit(sub))
    (tmp_path / "docs/validation.md").write_text("edited while the run ran\n")
    assert re.fullmatch(r"[0-9a-f]{40}", report.git_commit(sub))
    for rel in ("config/calibrated.yaml", "eye_orbit_core/model.py"):
        (tmp_path / rel).write_text("y\n")
        assert report.git_commit(sub).endswith(" (uncommitted changes)")
        subprocess.run(git + ["checkout", "-q", "--", rel], check=True)


def test_all_runs_every_experiment_and_continues_after_a_failure(tmp_path, monkeypatch, capsys):
    """The orchestration with the experiments stubbed: every one is called once with a copy of
    the options, a failing one (ExperimentError, ConvergenceError) is recorded and the others
    still run, stale files are removed, report.md is written, the exit status is 1."""
    out = tmp_path / "all"
    out.mkdir()
    (out / "saccade.json").write_text(json.dumps(_saccade()))    # stale: must not be reported
    (out / "saccade.png").write_bytes(b"stale")
    results, calls = good_results(), []

    def fake(args):
        calls.append(args.name)
        assert args.out == str(out) and args.parameter_set == "seed"
        if args.name == "saccade":
            raise ExperimentError("eye-orbit experiment saccade: the recti reach -13.70 deg")
        if args.name == "fat-modulus-sweep":
            raise ConvergenceError("Newton did not converge")
        (out / f"{args.name}.json").write_text(json.dumps(results[args.name]))
        _write_pngs(out, [args.name])
        return 0

    monkeypatch.setattr(run_one, "run", fake)
    assert cli.main(["experiment", "all", "--parameter-set", "seed", "--out", str(out)]) == 1
    assert calls == list(report.EXPERIMENTS)
    text = (out / "report.md").read_text()
    assert "the recti reach -13.70 deg" in text and "ConvergenceError: Newton did not converge" in text
    assert not (out / "saccade.json").exists() and not (out / "saccade.png").exists()
    assert "![saccade]" not in text and "![pretension-sweep](pretension-sweep.png)" in text
    assert "--parameter-set seed" in text
    log = capsys.readouterr().out
    for i, name in enumerate(report.EXPERIMENTS, 1):
        assert f"[{i}/6] {name} (elapsed" in log
    assert "[3/6] saccade FAILED" in log and "failed: saccade, fat-modulus-sweep" in log


def test_all_exits_zero_when_everything_ran(tmp_path, monkeypatch):
    results = good_results()

    def fake(args):
        (tmp_path / f"{args.name}.json").write_text(json.dumps(results[args.name]))
        return 0

    monkeypatch.setattr(run_one, "run", fake)
    assert cli.main(["experiment", "all", "--out", str(tmp_path)]) == 0
    assert "**failed**" not in (tmp_path / "report.md").read_text()


def _without_wall_times(o):
    if isinstance(o, dict):
        return {k: _without_wall_times(v) for k, v in o.items() if "wall_time" not in k}
    if isinstance(o, list):
        return [_without_wall_times(v) for v in o]
    return o


def test_experiment_json_is_deterministic(tmp_path):
    """The same command twice gives the same JSON but for wall times, and the same report."""
    texts, data = [], []
    for k in range(2):
        out = tmp_path / f"run{k}"
        assert cli.main(["experiment", "forced-duction", "--model", "coarse", "--parameter-set", "calibrated",
                         "--out", str(out)]) == 0
        d = json.loads((out / "forced-duction.json").read_text())
        data.append(d)
        report.write_report(str(out), {"forced-duction": d}, {"model": "coarse", "parameter_set": "calibrated"})
        texts.append((out / "report.md").read_text())
    assert "wall_time_s" in data[0]["nasal"]           # kept in the JSON ...
    assert _without_wall_times(data[0]) == _without_wall_times(data[1])
    assert texts[0] == texts[1]                       # ... and left out of the report


def test_single_experiment_json_records_the_commit_it_started_with(tmp_path, monkeypatch):
    commits = iter(["aaaa", "bbbb"])
    monkeypatch.setattr(report, "git_commit", lambda path=None: next(commits))

    def fake_saccade(opts):
        report.git_commit()  # the tree changes during the run: a later look sees "bbbb"
        (tmp_path / "saccade.json").write_text(json.dumps(_saccade()))
        return 0

    monkeypatch.setattr(run_one, "run_saccade", fake_saccade)
    assert run_one.run(Options("saccade", str(tmp_path))) == 0
    assert json.loads((tmp_path / "saccade.json").read_text())["git_commit"] == "aaaa"


def test_report_is_rebuilt_from_the_json_files_present(tmp_path, capsys):
    """`experiment report`: experiments run one by one (or a stopped `all`) get their report;
    absent ones are 'not run', an unreadable JSON is reported as such, commits are listed."""
    results = good_results()
    for name in ("rest", "forced-duction", "saccade"):
        (tmp_path / f"{name}.json").write_text(json.dumps(dict(results[name], git_commit="c1")))
    (tmp_path / "pretension-sweep.json").write_text("{not json")
    _write_pngs(tmp_path, ["forced-duction", "saccade"])
    assert cli.main(["experiment", "report", "--model", "paper", "--parameter-set", "seed",
                     "--out", str(tmp_path)]) == 0
    text = (tmp_path / "report.md").read_text()
    assert "| [fat-deformation](#fat-deformation) | not run |" in text
    assert "pretension-sweep.json is unreadable" in text and "![saccade](saccade.png)" in text
    assert "git commit: c1" in text and "experiment report --out" in text
    assert "4/6 experiments found" in capsys.readouterr().out
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(SystemExit, match="no experiment JSON"):
        cli.main(["experiment", "report", "--out", str(empty)])
    with pytest.raises(SystemExit, match="is not a directory"):
        cli.main(["experiment", "report", "--out", str(tmp_path / "missing")])


def test_a_failed_single_experiment_leaves_its_reason(tmp_path, monkeypatch):
    monkeypatch.setattr(report, "git_commit", lambda path=None: "cccc")

    def failing(opts):
        raise ExperimentError("eye-orbit experiment saccade: residual is not finite (an element inverted?)")

    monkeypatch.setattr(run_one, "run_saccade", failing)
    with pytest.raises(SystemExit, match="element inverted"):  # the command's message, from the error
        cli.main(["experiment", "saccade", "--model", "paper", "--parameter-set", "seed", "--out", str(tmp_path)])
    data = json.loads((tmp_path / "saccade.json").read_text())
    assert "element inverted" in data["error"] and data["git_commit"] == "cccc" and data["model"] == "paper"
    assert cli.main(["experiment", "report", "--out", str(tmp_path)]) == 0
    text = (tmp_path / "report.md").read_text()
    assert "| [saccade](#saccade) | **failed** |" in text and "element inverted" in text


def test_profile_option_reads_a_saccade_json_exactly(tmp_path):
    """--profile: a planned profile read back from the saccade.json that holds it is the same
    profile (floats survive JSON), so a sweep run apart from `experiment all` repeats its input."""
    from eye_orbit_core.saccade import ActivationProfile, PulseStep
    prof = ActivationProfile({"MR": PulseStep(0.0762178015656, 0.005, 0.6530545974794612, 0.036, 0.16, 0.04),
                              "LR": PulseStep(0.1025, 0.005, 0.0, 0.036, 0.05, 0.04)},
                             {"kind": "pulse_step", "search": {"trials": [[0.031, -0.19]]}})
    path = tmp_path / "saccade.json"
    path.write_text(json.dumps(dict(_saccade(), profile=prof.to_dict())))
    opts = Options("pretension-sweep", "D", profile=str(path))
    got = run_one.load_profile(opts)
    assert got.segments == prof.segments and got.info["source"] == str(path)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"profile": {"segments": {"MR": {"kind": "spline"}}}}))
    opts.profile = str(bad)
    with pytest.raises(ExperimentError, match="not an activation profile"):
        run_one.load_profile(opts)
    opts.profile = str(tmp_path / "missing.json")
    with pytest.raises(ExperimentError, match="missing.json: not an activation profile"):
        run_one.load_profile(opts)


def test_a_run_that_stops_early_is_reported_as_such(tmp_path, monkeypatch, capsys):
    """A saccade whose step cannot be solved keeps what ran: its JSON is written with
    "complete": false and where it stopped, the command exits with STOPPED_EARLY (not 0, not
    a failure record), and the report adds a target row that is not met."""
    stopped = {"t_s": 0.041, "reason": "residual is not finite (an element inverted?)"}
    res = dict(_saccade(kind="paper_ramp"), complete=False, stopped=stopped, t_end_s=0.041)
    assert report.targets({"saccade": dict(res, complete=True, stopped=None)})[-1]["target"] != \
        "the run reaches its planned end"
    row = report.targets({"saccade": res})[-1]
    assert row["target"] == "the run reaches its planned end" and row["met"] is False
    assert "41.0 ms" in row["result"] and "element inverted" in row["result"]
    assert capsys.readouterr().out == ""
    assert run_one.stopped_early("saccade", res) == run_one.STOPPED_EARLY
    assert "STOPPED EARLY at t = 41.0 ms" in capsys.readouterr().out
    assert run_one.stopped_early("saccade", dict(res, stopped=None)) == 0

    # the dispatcher stamps the partial JSON instead of replacing it with a failure record
    monkeypatch.setattr(report, "git_commit", lambda path=None: "dddd")

    def partial(opts):
        (tmp_path / "saccade.json").write_text(json.dumps(res))
        return run_one.stopped_early("saccade", res)

    monkeypatch.setattr(run_one, "run_saccade", partial)
    assert cli.main(["experiment", "saccade", "--model", "paper", "--parameter-set", "seed",
                     "--out", str(tmp_path)]) == run_one.STOPPED_EARLY
    data = json.loads((tmp_path / "saccade.json").read_text())
    assert data["complete"] is False and data["git_commit"] == "dddd" and "error" not in data


def test_a_sweep_compares_its_cases_where_all_of_them_ran(monkeypatch):
    """When one case of the pretension sweep stops early, the later cases run only that far
    (`until`), and both are compared at the same time."""
    import numpy as np
    from eye_orbit_core.experiments import pretension_sweep
    from eye_orbit_core.saccade import ActivationProfile, PulseStep

    class FakeSim:
        def __init__(self, model, cfg, **kw):
            self.tension = cfg["muscle"]["pretension"]["SR"]
            self.rest_activations = {m: 0.1 for m in ("LR", "MR", "SR", "IR")}

    calls = []

    def fake_run(sim, amplitude, direction, profile=None, until=None, progress=None):
        calls.append(until)
        n = 41 if sim.tension < 0.09 else 61  # the first case stops at 40 ms
        n = n if until is None else min(n, int(round(until * 1e3)) + 1)
        t = np.arange(n) * 1e-3
        fick = np.column_stack([-t * 100 * (1 + sim.tension), -t * sim.tension, 0 * t])
        stop = {"t_s": 0.040, "reason": "residual is not finite"} if sim.tension < 0.09 else None
        res = {"amplitude_deg": 1.0, "peak_velocity_deg_s": 1.0, "duration_ms": 1.0, "complete": stop is None,
               "stopped": stop, "t_end_s": float(t[-1])}
        return res, {"t": t, "fick": fick}

    monkeypatch.setattr(pretension_sweep, "Simulation", FakeSim)
    monkeypatch.setattr(pretension_sweep.saccade_exp, "run", fake_run)
    prof = ActivationProfile({"MR": PulseStep(0.1)}, {"kind": "paper_ramp"})
    summary, _ = pretension_sweep.run("coarse", "seed", profile=prof)
    assert calls == [None, 0.040]
    lo, hi = summary["cases"]
    assert lo["compared_at_s"] == hi["compared_at_s"] == pytest.approx(0.040)
    assert hi["vertical_displacement_deg"] == pytest.approx(np.degrees(-0.040 * 0.1))
    assert summary["complete"] is False
    row = report.targets({"pretension-sweep": summary})[-1]
    assert row["met"] is False and "40.0 ms" in row["result"]


def test_report_regenerates_with_the_model_and_set_the_results_were_made_with(tmp_path):
    (tmp_path / "rest.json").write_text(json.dumps(dict(_rest(), model="paper", parameter_set="seed")))
    assert cli.main(["experiment", "report", "--out", str(tmp_path)]) == 0  # no --model: defaults are coarse
    text = (tmp_path / "report.md").read_text()
    assert "model: `paper`" in text and "parameter set: `seed`" in text
    assert "experiment rest --model paper --parameter-set seed --out" in text
    assert "--model coarse" not in text


def test_progress_off_a_terminal_is_plain_lines_and_a_phase_that_never_reports_prints_nothing(capsys):
    """The commands' progress (run_one.progress_bar): under pytest stderr is not a terminal, so
    plain lines with the count and ETA, the first at once, then at most every 2 s, and the last
    when the work is done; a phase that may have nothing to do (a cached rest) shows nothing then."""
    with run_one.progress_bar("rest: static solves", lazy=True) as p:
        pass
    assert capsys.readouterr().err == ""
    with run_one.progress_bar("saccade: time steps") as p:
        for k in range(1, 101):
            p(k, 100)
    lines = capsys.readouterr().err.splitlines()
    assert lines[0].startswith("saccade: time steps: 1/100 (1 %), ETA ")
    assert lines[-1].startswith("saccade: time steps: 100/100 (100 %)") and len(lines) == 2
    with run_one.progress_bar("rest: static solves") as p:
        p(1)
    assert capsys.readouterr().err.startswith("rest: static solves: 1 done, ")
