"""The paper's experiments on the coarse mesh, with the targets the coarse mesh meets asserted
(physics.md section 5; the ones it does not meet are reported in docs/validation.md, not here).

Each dynamic experiment is minutes on this machine, so each runs once per module."""
import numpy as np
import pytest

from eye_orbit_core.experiments import pretension_sweep
from eye_orbit_core.experiments import saccade as saccade_exp
from eye_orbit_core.experiments.report import peak_velocity_band
from eye_orbit_core.saccade import SaccadePlanner
from eye_orbit_core.simulation import Simulation


def total_variation_excess(force):
    """Total variation of a force curve over that of the smoothest curve with the same start,
    peak and end (one rise, one fall): 1 for a curve without wiggles, more for chattering."""
    f = np.asarray(force)
    smooth = (f.max() - f[0]) + (f.max() - f[-1])
    return float(np.abs(np.diff(f)).sum() / smooth)


def test_total_variation_excess_flags_chattering():
    t = np.linspace(0, 1, 400)
    bump = np.exp(-((t - 0.3) / 0.1) ** 2)
    assert total_variation_excess(bump) == pytest.approx(1.0, abs=1e-3)
    chatter = bump + 0.05 * np.sin(2 * np.pi * 60 * t)
    assert total_variation_excess(chatter) > 2.0


def test_a_plan_is_made_once_per_model_and_request(monkeypatch):
    """`experiment all` plans its saccade once: profile_for reuses a plan for the same model
    hash, time step and request, plans again when any of them differs, and hands out copies."""
    from types import SimpleNamespace
    from eye_orbit_core.saccade import ActivationProfile, PulseStep
    calls = []

    class CountingPlanner:
        def __init__(self, sim, progress=None):
            self.sim = sim

        def plan(self, amplitude_deg, direction, t0=0.0):
            calls.append((self.sim.model_hash, amplitude_deg, direction))
            return ActivationProfile({"MR": PulseStep(0.2, t0, 0.8, t0 + 0.03, 0.4, 0.04)},
                                     {"kind": "pulse_step", "search": {"trials": [(0.03, 0.1)]}})

    monkeypatch.setattr(saccade_exp, "SaccadePlanner", CountingPlanner)
    monkeypatch.setattr(saccade_exp, "_PLANS", {})
    sim = SimpleNamespace(cfg={"parameter_set": "calibrated"}, eye="left", model_hash="a", dt=1e-3, rho_inf=0.8)
    first = saccade_exp.profile_for(sim, 14.0, "right")
    first.segments["MR"].pulse = 0.0   # a caller changing its copy must not change the plan
    second = saccade_exp.profile_for(sim, 14.0, "right")
    assert len(calls) == 1 and second.segments["MR"].pulse == 0.8
    assert second.to_dict() == CountingPlanner(sim).plan(14.0, "right", saccade_exp.LEAD).to_dict()
    calls.clear()
    saccade_exp.profile_for(sim, 10.0, "right")
    saccade_exp.profile_for(sim, 14.0, "left")
    saccade_exp.profile_for(SimpleNamespace(**dict(vars(sim), model_hash="b")), 14.0, "right")
    saccade_exp.profile_for(SimpleNamespace(**dict(vars(sim), dt=5e-4)), 14.0, "right")
    assert len(calls) == 4


@pytest.fixture(scope="module")
def calibrated_14():
    sim = Simulation("coarse", "calibrated")
    return saccade_exp.run(sim, 14.0, "right", planner=SaccadePlanner(sim))


def test_calibrated_14deg_saccade_lands_and_moves_like_a_human_saccade(calibrated_14):
    res, series = calibrated_14
    assert res["profile"]["info"]["kind"] == "pulse_step"
    assert res["profile"]["info"]["search"]["converged"], res["profile"]["info"]["search"]
    yaw = np.degrees(series["fick"][:, 0])
    # lands: the largest excursion toward the nose is the requested 14 deg, within 1 deg
    assert abs(-yaw.min() - 14.0) <= 1.0, yaw.min()
    lo, hi = peak_velocity_band(res["amplitude_deg"])
    assert lo <= res["peak_velocity_deg_s"] <= hi, res["peak_velocity_deg_s"]
    # reciprocal innervation: the agonist pulls harder than at rest, the antagonist less
    T = series["tension"]
    assert T["MR"].max() > 2 * T["MR"][0] and T["LR"].min() < 0.5 * T["LR"][0]


def test_calibrated_saccade_force_is_smooth(calibrated_14):
    res, series = calibrated_14
    excess = total_variation_excess(series["tension"]["MR"])
    assert excess < 1.3, excess


@pytest.fixture(scope="module")
def seed_ramp():
    return saccade_exp.run(Simulation("coarse", "seed"))


def test_seed_ramp_reproduces_the_papers_too_fast_saccade(seed_ramp):
    """physics.md 3.5: the paper's 14 deg in 25 ms is about twice as fast as a human saccade;
    the seed set, run as printed (the increment from its pretensioned rest), shows it."""
    res, series = seed_ramp
    assert res["profile"]["info"]["kind"] == "paper_ramp"
    assert 10.0 < res["amplitude_deg"] < 20.0
    assert res["peak_velocity_deg_s"] > 1.5 * peak_velocity_band(res["amplitude_deg"])[1]
    assert res["duration_ms"] < 30.0


def test_pretension_sweep_vertical_grows_horizontal_unchanged():
    """Paper Figs 10-11 on the seed set (its saccade needs no planning): SR/IR 80 -> 100 mN."""
    summary, _ = pretension_sweep.run("coarse", "seed")
    lo, hi = summary["cases"]
    assert summary["vertical_displacement_grows"]
    assert abs(hi["vertical_displacement_deg"]) > abs(lo["vertical_displacement_deg"]) + 0.05
    assert abs(summary["horizontal_change_deg"]) < 0.1


def test_fat_modulus_sweep_softer_fat_turns_more_gaze_barely_changes():
    """Paper Table 3 on the coarse mesh, calibrated set, with the documented 14 deg saccade's
    profile (no planning): 200 against 300 Pa. What the coarse mesh meets: the softer fat near
    the globe turns further with the eye, and the gaze changes by less than 0.5 deg. Not met
    (docs/validation.md): the paper's ~1e-4 rad; here it is ~2.6e-3 rad."""
    import json
    from pathlib import Path
    from eye_orbit_core.experiments import fat_modulus_sweep
    from eye_orbit_core.saccade import ActivationProfile
    saved = Path(__file__).resolve().parents[1] / "docs/validation/runs/coarse_calibrated/saccade.json"
    profile = ActivationProfile.from_dict(json.loads(saved.read_text())["profile"])
    summary, _ = fat_modulus_sweep.run("coarse", "calibrated", moduli=(200.0, 300.0), baseline=300.0,
                                       profile=profile)
    soft, base = summary["cases"]
    assert summary["complete"] and base["gaze_difference_max_rad"] == 0.0
    assert base["fat_rotation_difference_rad"] == {"1-5": 0.0, "15-22": 0.0}
    assert 0.0 < soft["gaze_difference_max_rad"] < np.radians(0.5)
    assert abs(soft["fat_rotation_rad"]["1-5"]) > abs(base["fat_rotation_rad"]["1-5"])
    assert soft["fat_rotation_difference_rad"]["1-5"] < 0  # the near fat turns with the eye (negative yaw)
    assert abs(soft["amplitude_deg"] - base["amplitude_deg"]) < 0.5


def test_offline_experiments_may_cut_a_step_deeper_than_the_node(monkeypatch):
    """The node stops halving a failing step at dt/16; experiments go on to dt/256 (the seed
    ramp on the paper mesh needs it), and so do the sweeps' own simulations, also after reset."""
    from eye_orbit_core.experiments import MAX_CUTS, fat_modulus_sweep
    assert Simulation("coarse", "calibrated").integrator.max_cuts == 4
    sim = Simulation("coarse", "calibrated", max_cuts=MAX_CUTS)
    sim.reset()
    assert sim.integrator.max_cuts == MAX_CUTS == 8

    seen = []

    class Stop(Exception):
        pass

    def fake(model, cfg, **kw):
        seen.append(kw.get("max_cuts"))
        raise Stop

    for module in (fat_modulus_sweep, pretension_sweep):
        monkeypatch.setattr(module, "Simulation", fake)
        with pytest.raises(Stop):
            module.run("coarse", "seed")
    assert seen == [MAX_CUTS, MAX_CUTS]


def test_a_saccade_that_cannot_go_on_keeps_what_ran(monkeypatch):
    """saccade.run on a real simulation whose 13th step fails: the series ends at 12 ms, the
    result says where and why it stopped, and the numbers are of those 12 steps."""
    from eye_orbit_core.integrators import ConvergenceError
    sim = Simulation("coarse", "seed")
    step = sim.step

    def failing(h=None):
        if sim.t >= 0.012 - 1e-9:
            raise ConvergenceError("residual is not finite (an element inverted?)")
        return step(h)

    monkeypatch.setattr(sim, "step", failing)
    res, series = saccade_exp.run(sim)
    assert res["complete"] is False and res["steps"] == 12 and len(series["t"]) == 13
    assert res["stopped"]["t_s"] == pytest.approx(0.012) and "inverted" in res["stopped"]["reason"]
    assert res["t_end_s"] == pytest.approx(0.012)
    assert res["amplitude_deg"] > 0.5  # the ramp started at 5 ms: the eye has begun to turn
    full, _ = saccade_exp.run(sim, until=0.012)  # the same 12 steps, run to a chosen end instead
    assert full["complete"] is True and full["stopped"] is None
    assert full["final_gaze_deg"] == res["final_gaze_deg"]
