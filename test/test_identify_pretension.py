"""`eye-orbit identify-pretension` (identification.py): known pretensions are recovered from a
synthetic trajectory made by the same forward model, and bad input stops with a clear message.

The recovery test relies only on self-consistency (simulate with SR/IR at 100 mN, identify from
the parameter set's 80 mN), not on any number of the current calibrated muscle law."""
import json
import shutil
import time

import numpy as np
import pytest

from eye_orbit_core import cli, config, identification as ident
from eye_orbit_core.saccade import PulseStep

TRUE_MN = 100.0          # SR and IR; the calibrated set has 80 mN
STEPS = 24               # 1 ms steps: a 24 ms window of a small horizontal saccade
# Noise-free data: what limits the recovery is the Gauss-Newton stop (step < 0.05 mN with a
# fresh Jacobian) and the rest solve's fixed point (5e-11 in activation); measured errors are in
# docs/identification.md. 1 % (1 mN) is 20x the stop and 20x smaller than the 20 mN to be found.
TOLERANCE = 0.01


def horizontal_command(t):
    """Activation increments over rest: an MR burst of 0.05 for 10 ms then a step of 0.017, the LR
    inhibited (-0.033, then -0.01): a small saccade toward the nose of the left eye (0.4-1 deg
    within the window, depending on the state of the calibrated law)."""
    spec = {"MR": (0.05, 0.0167), "LR": (-0.033, -0.01)}
    inc = {m: np.array([PulseStep(0.0, 0.002, p, 0.012, s)(x) for x in t]) for m, (p, s) in spec.items()}
    inc.update({m: np.zeros(len(t)) for m in ("SR", "IR")})
    return inc


def test_recovers_known_vertical_pretension(tmp_path, monkeypatch, capsys):
    t0 = time.perf_counter()
    # one snapshot of the calibrated set for the data and the fit: the set may be edited meanwhile
    snapshot = tmp_path / "calibrated.yaml"
    shutil.copy(config.CONFIG_DIR / "calibrated.yaml", snapshot)
    fw = ident.PretensionModel("coarse", str(snapshot))
    _a_failed_rest_changes_nothing(fw, monkeypatch)
    t = np.arange(STEPS + 1) * fw.sim.dt
    rec = fw.simulate({"SR": TRUE_MN * 1e-3, "IR": TRUE_MN * 1e-3}, t, horizontal_command(t), record=True)
    assert rec["clipped"] == 0
    yaw = np.degrees(rec["fick"][:, 0])
    assert 0.1 < abs(yaw).max() < 5.0  # a real movement, a small one
    path = tmp_path / "trajectory.csv"
    ident.write_trajectory(path, rec["t"], rec["fick"], rec["activation"], rec["tension"])
    t_data = time.perf_counter() - t0

    out = tmp_path / "identified.json"
    code = cli.main(["identify-pretension", str(path), "--parameter-set", str(snapshot), "--json", str(out)])
    res = json.loads(out.read_text())
    print(f"\nsynthetic data {t_data:.0f} s; identification {res['wall_time_s']:.0f} s: "
          f"{res['estimate_mN']} mN, {res['simulations']} simulations, residual {res['residual_rms_deg']:.2e} deg, "
          f"condition {res['jacobian_condition']:.3g}, sensitivity {res['sensitivity_deg_per_mN']}")
    assert code == 0 and res["converged"]
    assert res["muscles"] == ["SR", "IR"] and res["initial_mN"] == {"SR": 80.0, "IR": 80.0}
    for m in ("SR", "IR"):
        assert res["estimate_mN"][m] == pytest.approx(TRUE_MN, rel=TOLERANCE), res["history"]
    assert res["residual_rms_deg"] < 0.01 * res["initial_residual_rms_deg"]
    assert res["simulations"] <= 10  # 1 + 2 (Jacobian) + steps + 2 (Jacobian confirmed at the estimate)
    assert np.isfinite(res["jacobian_condition"]) and res["jacobian_condition"] >= 1.0
    # the candidates' rests did not touch the parameter set the forward model was built with
    assert fw.model.cfg["muscle"]["pretension"] == fw.nominal == config.load(str(snapshot))["muscle"]["pretension"]
    # progress off a terminal: plain lines (no bar redrawn with carriage returns), one per
    # simulation at least every few seconds, fractional within a simulation
    err = capsys.readouterr().err
    lines = [x for x in err.splitlines() if x.startswith("identification: simulations: ")]
    assert lines and "\r" not in err, err
    assert all(x.split(": ")[2].endswith(" s") for x in lines)


def _a_failed_rest_changes_nothing(fw, monkeypatch):
    """A candidate's rest solve that fails mid-way leaves the model, its parameter set and the
    simulation's rest as they were, and is not kept."""
    import copy
    from eye_orbit_core.integrators import ConvergenceError
    model = fw.model
    before = (dict(model.activation), copy.deepcopy(model.cfg), dict(fw.sim.rest_activations), set(fw._rests))
    equilibrium = ident.RestSolver.equilibrium
    calls = []

    def failing(self, activations):
        calls.append(1)
        if len(calls) == 3:
            raise ConvergenceError("Newton did not converge (forced)")
        return equilibrium(self, activations)

    with monkeypatch.context() as mp:
        mp.setattr(ident.RestSolver, "equilibrium", failing)
        with pytest.raises(ConvergenceError, match="forced"):
            fw.rest({"SR": 0.095, "IR": 0.095})
    assert len(calls) == 3
    assert (dict(model.activation), model.cfg, dict(fw.sim.rest_activations), set(fw._rests)) == before


# ------------------------------------------------------------------------- bad input (cheap)
def _write(path, header, rows):
    path.write_text(",".join(header) + "\n" + "\n".join(",".join(f"{v:g}" for v in r) for r in rows) + "\n")
    return path


HEADER = ["t_s", "yaw_rad", "pitch_rad", "roll_rad"] + [f"activation_{m}" for m in ident.RECTI]


def _rows(t):
    return [[x, 0.0, 0.0, 0.0, 0.25, 0.24, 0.24, 0.23] for x in t]


def _fails(argv):
    with pytest.raises(SystemExit) as e:
        cli.main(["identify-pretension", *argv])
    assert isinstance(e.value.code, str), e.value.code
    assert e.value.code.startswith("eye-orbit identify-pretension: ")
    return e.value.code


def test_missing_file(tmp_path):
    msg = _fails([str(tmp_path / "nope.csv")])
    assert "nope.csv" in msg and "no such file" in msg


def test_missing_columns(tmp_path):
    header = [h for h in HEADER if h not in ("pitch_rad", "activation_IR")]
    rows = [[r[i] for i, h in enumerate(HEADER) if h in header] for r in _rows([0, 1e-3, 2e-3])]
    msg = _fails([str(_write(tmp_path / "t.csv", header, rows))])
    assert "missing column(s) pitch_rad, activation_IR" in msg


def test_unknown_muscle(tmp_path):
    path = _write(tmp_path / "t.csv", HEADER, _rows([0, 1e-3, 2e-3]))
    msg = _fails([str(path), "--muscles", "SR,SO"])
    assert "unknown muscle(s) SO" in msg and "LR, MR, SR, IR" in msg
    assert "listed twice" in _fails([str(path), "--muscles", "SR,SR"])


def test_non_monotonic_time(tmp_path):
    path = _write(tmp_path / "t.csv", HEADER, _rows([0, 1e-3, 2e-3, 1.5e-3, 3e-3]))
    msg = _fails([str(path)])
    assert "not strictly increasing" in msg and "t_s = 0.002 at data row 3" in msg


def test_other_bad_values(tmp_path):
    path = _write(tmp_path / "t.csv", HEADER, _rows([0, 1e-3, 2e-3]))
    assert "2 value(s) for 1 muscle(s)" in _fails([str(path), "--muscles", "SR", "--initial", "90,100"])
    assert "outside [1, 2000] mN" in _fails([str(path), "--initial", "SR=90,IR=5000"])
    assert "unknown parameter set 'nope'" in _fails([str(path), "--parameter-set", "nope"])
    bad = _rows([0, 1e-3, 2e-3])
    bad[1][6] = 1.5
    assert "activation_SR leaves [0, 1]" in _fails([str(_write(tmp_path / "b.csv", HEADER, bad))])
    short = _write(tmp_path / "s.csv", HEADER, _rows([0, 1e-3]))
    assert "need at least 3 samples" in _fails([str(short)])


def test_increments_are_relative_to_the_first_sample():
    t = np.arange(4) * 1e-3
    a = {m: np.array([0.2, 0.25, 0.3, 0.2]) + k for k, m in enumerate(ident.RECTI)}
    tr = ident.Trajectory(t, np.zeros((4, 3)), {m: v * 0.1 for m, v in a.items()})
    inc = tr.increments()
    assert all(inc[m][0] == 0.0 for m in ident.RECTI)
    assert np.allclose(inc["MR"], 0.1 * (a["MR"] - a["MR"][0]))
    assert len(tr.window(1.5e-3)) == 2


def test_saturated_samples_are_kept_absolute():
    """A silenced (0) or maximal (1) recorded activation is not an increment."""
    t = np.arange(4) * 1e-3
    tr = ident.Trajectory(t, np.zeros((4, 3)), {m: np.array([0.2, 0.0, 0.1, 1.0]) for m in ident.RECTI})
    sat = tr.saturated()["MR"]
    assert np.isnan(sat[[0, 2]]).all() and sat[1] == 0.0 and sat[3] == 1.0
