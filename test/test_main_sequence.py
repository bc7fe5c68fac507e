"""The main-sequence experiment's judging and bookkeeping, with the FE saccade replaced by a stub
(the planned saccades themselves are minutes each: test_experiments.py runs one, and
docs/validation.md records the full run); saccades on the reduced model from the command line,
as Dask tasks, and the backend options' errors."""
from types import SimpleNamespace

import pytest

from eye_orbit_core.experiments import main_sequence
from eye_orbit_core.saccade import OutOfRange, main_sequence_duration


def _result(amplitude, duration_ms, velocity, overshoot=0.1, second=None, drift=0.2, window=0.3):
    moves = [{"amplitude_deg": amplitude}] + ([{"amplitude_deg": second}] if second else [])
    info = {"agonist": "MR", "pulse_activation": 0.7, "pulse_s": 0.03, "search": {"converged": True}}
    return {"amplitude_deg": amplitude, "duration_ms": duration_ms, "peak_velocity_deg_s": velocity,
            "overshoot_deg": overshoot, "final_gaze_deg": [-amplitude, 0.0, 0.0], "movements": moves,
            "profile": {"info": info}, "peak_force_N": {"MR": 0.4, "LR": 0.05},
            "post_saccadic_drift_deg": drift, "drift_window_s": window}


def test_assess_judges_each_target_at_the_measured_amplitude():
    human = main_sequence_duration(10.0) * 1e3
    good = main_sequence.assess(10.0, _result(10.0, human, 420.0))
    assert good["lands_within_1deg"] and good["duration_ok"] and good["peak_velocity_ok"] and good["no_ringing"]
    assert good["duration_reference_ms"] == pytest.approx(human)
    assert not main_sequence.assess(10.0, _result(8.9, human, 420.0))["lands_within_1deg"]
    assert not main_sequence.assess(10.0, _result(10.0, 1.3 * human, 420.0))["duration_ok"]
    assert not main_sequence.assess(10.0, _result(10.0, human, 900.0))["peak_velocity_ok"]
    assert not main_sequence.assess(10.0, _result(10.0, human, 420.0, second=0.8))["no_ringing"]
    assert not main_sequence.assess(10.0, _result(10.0, human, 420.0, overshoot=1.5))["no_ringing"]
    # a corrective movement below 0.5 deg is not ringing
    assert main_sequence.assess(10.0, _result(10.0, human, 420.0, second=0.3))["no_ringing"]
    # drift: at most 0.3 deg, judged over the whole 300 ms window only
    assert good["drift_ok"]
    assert not main_sequence.assess(10.0, _result(10.0, human, 420.0, drift=0.45))["drift_ok"]
    assert not main_sequence.assess(10.0, _result(10.0, human, 420.0, drift=0.1, window=0.2))["drift_ok"]


def test_run_reports_every_case_as_it_goes_and_keeps_out_of_range_ones(monkeypatch):
    def fake_run(sim, A, d, planner=None, progress=None):
        if progress:
            planner.progress(7)     # the planner's open-ended count: work goes on, no fraction
        if A > 20:
            raise OutOfRange(f"the recti cannot turn the eye further {d}")
        if progress:
            progress(30, 120)       # a quarter of the saccade's steps
        return _result(A, main_sequence_duration(A) * 1e3, 400.0), {"t": []}

    monkeypatch.setattr(main_sequence.saccade_exp, "run", fake_run)
    monkeypatch.setattr(main_sequence, "SaccadePlanner", lambda sim: SimpleNamespace(progress=None))
    seen, reported = [], []
    summary, series = main_sequence.run(SimpleNamespace(), amplitudes=(10.0, 30.0), directions=("right", "up"),
                                        on_case=lambda s: seen.append(s), progress=lambda x, n: reported.append((x, n)))
    # cases done, fractional within a case (its planning, then its steps)
    assert reported == [(0, 4), (0.25, 4), (1, 4), (1, 4), (2, 4), (2, 4), (2.25, 4), (3, 4), (3, 4), (4, 4)]
    assert [len(s["cases"]) for s in seen] == [1, 2, 3, 4]
    assert [s["complete"] for s in seen] == [False, False, False, True] and summary["complete"]
    assert "cannot turn" in summary["cases"][1]["error"] and set(series) == {("right", 10.0), ("up", 10.0)}
    # an out-of-range case fails every check of the summary
    assert summary["all_met"] == {c: False for c in main_sequence.CHECKS}
    ok, _ = main_sequence.run(SimpleNamespace(), amplitudes=(10.0,), directions=("right",))
    assert ok["all_met"]["lands_within_1deg"] and ok["all_met"]["no_ringing"]


def test_main_sequence_runs_as_dask_tasks_on_the_reduced_model(tmp_path, monkeypatch):
    """`experiment main-sequence --backend rom`: the planned saccades on the shipped reduced model
    (seconds, not the FE's minutes) as Dask tasks: two workers give the cases one worker gives,
    the JSON says which backend and file ran them, and a re-run reads the stored cases without
    starting a cluster."""
    import json

    from eye_orbit_core import cli, tasks

    def run(out, workers):
        assert cli.main(["experiment", "main-sequence", "--backend", "rom", "--direction", "right",
                         "--amplitudes", "5,10", "--workers", str(workers), "--out", str(out)]) == 0
        return json.loads((out / "main-sequence.json").read_text())

    two, one = run(tmp_path / "two", 2), run(tmp_path / "one", 1)
    assert two["cases"] == one["cases"] and two["complete"]
    assert two["simulation"]["backend"] == "rom" and two["simulation"]["rom_file"].endswith("coarse.npz")
    assert [c["requested_amplitude_deg"] for c in two["cases"]] == [5.0, 10.0]
    for c in two["cases"]:
        assert c["search_converged"] and c["lands_within_1deg"], c
        assert abs(c["amplitude_deg"] - c["requested_amplitude_deg"]) < 0.5, c
    assert len(list((tmp_path / "two" / "main-sequence-cases").glob("*.pkl"))) == 2

    def no_cluster(*args, **kwargs):
        raise AssertionError("a re-run with every case stored started a cluster")
    monkeypatch.setattr(tasks, "connect", no_cluster)
    assert run(tmp_path / "two", 2)["cases"] == two["cases"]


@pytest.mark.parametrize("argv, message", [
    (["forced-duction", "--backend", "rom"],
     "runs on the FE model only; --backend rom is for saccade and main-sequence"),
    (["all", "--backend", "rom"], "runs on the FE model only"),
    (["saccade", "--rom", "some.npz"], "--rom some.npz needs --backend rom"),
])
def test_backend_options_that_do_not_fit_are_clear_errors_before_anything_is_written(tmp_path, argv, message):
    from eye_orbit_core import cli
    out = tmp_path / "out"
    out.mkdir()
    (out / "forced-duction.json").write_text("{}")  # an earlier result: kept
    with pytest.raises(SystemExit, match=message):
        cli.main(["experiment", *argv, "--out", str(out)])
    assert sorted(p.name for p in out.iterdir()) == ["forced-duction.json"]
    assert (out / "forced-duction.json").read_text() == "{}"


def test_the_saccade_experiment_plans_through_activation_dynamics(tmp_path):
    """`experiment saccade --backend rom --activation-dynamics`: the planner's profile is the
    neural drive and the 5 ms activation stage delays the force, so the speed peaks later in the
    movement than with the drive as activation, and the searched saccade still lands."""
    import json

    from eye_orbit_core import cli

    def run(*extra):
        out = tmp_path / ("on" if extra else "off")
        assert cli.main(["experiment", "saccade", "--backend", "rom", "--amplitude", "10", "--direction", "right",
                         "--out", str(out), *extra]) == 0
        return json.loads((out / "saccade.json").read_text())

    off, on = run(), run("--activation-dynamics")
    assert off["simulation"]["activation_dynamics"] is None
    assert on["simulation"]["activation_dynamics"]["tau_activation"] == pytest.approx(0.005)
    main = [max(r["movements"], key=lambda m: m["amplitude_deg"]) for r in (off, on)]
    assert main[1]["acceleration_fraction"] > 1.5 * main[0]["acceleration_fraction"], main
    assert abs(on["amplitude_deg"] - 10.0) < 0.5 and on["profile"]["info"]["search"]["converged"]
