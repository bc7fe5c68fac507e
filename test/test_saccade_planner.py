"""The saccade planner's static step on the coarse model: reciprocal innervation that holds a
requested gaze in static equilibrium (a few static FE solves)."""
import numpy as np
import pytest

from eye_orbit_core.saccade import ActivationProfile, SaccadePlanner
from eye_orbit_core.simulation import Simulation


@pytest.fixture(scope="module")
def sim():
    return Simulation("coarse", "calibrated")


def test_step_holds_the_target_with_reciprocal_innervation(sim):
    planner = SaccadePlanner(sim, search=False)
    rest = sim.rest_activations
    step = planner.step_activations(-5.0, "right")      # 5 deg toward the nose of the left eye
    assert step["MR"] > rest["MR"] and step["LR"] < rest["LR"]
    assert step["MR"] - rest["MR"] == pytest.approx(rest["LR"] - step["LR"])
    assert step["SR"] == rest["SR"] and step["IR"] == rest["IR"]
    # the equilibrium it was found for, checked independently of the search's own bookkeeping
    state = planner.static_state(step)
    yaw, pitch = np.degrees(sim.model.gaze(state)["fick_rad"][:2])
    assert yaw == pytest.approx(-5.0, abs=0.06)
    assert abs(pitch) < 1.0


def test_plan_without_search_is_a_pulse_step(sim):
    planner = SaccadePlanner(sim, search=False)
    prof = planner.plan(5.0, "right", t0=0.01)
    pulse = prof.info["pulse_s"]
    a = prof(0.01 + 0.5 * pulse)
    step = planner.step_activations(-5.0, "right")
    # burst above the step by the saturating law, and inhibition
    burst = step["MR"] + planner.burst_gain * (1.0 - np.exp(-5.0 / planner.burst_scale_deg))
    assert a["MR"] == pytest.approx(burst) and a["LR"] == 0.0
    assert prof.info["pulse_activation"] == pytest.approx(burst)
    late = prof(prof.end + 0.01)
    assert late["MR"] == pytest.approx(step["MR"], abs=1e-4) and late["LR"] == pytest.approx(step["LR"], abs=1e-4)
    assert prof(0.0) == pytest.approx(sim.rest_activations)


def test_burst_grows_with_amplitude_and_saturates_at_full_activation(sim):
    planner = SaccadePlanner(sim, search=False)
    extra = [planner.burst_activation(A, 0.2) - 0.2 for A in (2.0, 5.0, 10.0, 20.0, 40.0)]
    assert all(b > a for a, b in zip(extra, extra[1:]))
    assert extra[-1] < planner.burst_gain
    assert planner.burst_activation(30.0, 0.9) == 1.0
    with pytest.raises(ValueError, match="burst_gain"):
        SaccadePlanner(sim, burst_gain=0.0)


def test_fat_behind_the_globe_follows_about_half_the_rotation(sim):
    """Fat deformation (paper Table 2): the near band's target is met on the coarse mesh; the far
    band (15-22 mm) hardly rotates (about -0.02 of the eye with the Hill-type calibrated law, +0.03
    with the former one), far below the 0.07-0.18 target (docs/validation.md), so only that it
    follows much less than the near band is asserted."""
    from eye_orbit_core.experiments import fat_deformation
    r = fat_deformation.run(sim, targets_deg=(-10.0, 10.0))
    near, far = r["bands"]["1-5"], r["bands"]["15-22"]
    assert near["meets_target_3d"] and near["meets_target_2d"], near
    assert abs(far["fraction_3d_mean"]) < near["fraction_3d_mean"] / 3
    for g in r["gaze_positions"]:
        assert abs(abs(g["eye_rotation_rad"]) - np.radians(10.0)) < np.radians(0.06)


@pytest.fixture(scope="module")
def rom_sim():
    return Simulation("coarse", "calibrated", backend="rom")  # the shipped reduced model


def _stop(sim, prof, axis, t_end=0.2):
    """Gaze (deg) where the eye stops under `prof` from where the simulation is (speed below
    the planner's STOP_FRACTION of its peak), and the largest excursion from the start."""
    from eye_orbit_core.saccade import STOP_FRACTION
    g = [np.degrees(sim.model.gaze(sim.state)["fick_rad"][axis])]
    while sim.t < t_end:
        sim.set_activations(prof(sim.t))
        sim.step()
        g.append(np.degrees(sim.model.gaze(sim.state)["fick_rad"][axis]))
    g = np.array(g)
    speed = np.abs(np.diff(g))
    peak = int(speed.argmax())
    return g[1 + next(i for i in range(peak, len(speed)) if speed[i] < STOP_FRACTION * speed[peak])], g


def test_a_return_saccade_is_searched_from_its_held_start(rom_sim):
    """10 deg back to primary from 10 deg right: the pulse search runs from the static equilibrium
    of the start (it used to run from rest only, and the rule's pulse overshot primary by 3.7 deg
    in the node): it lands within 0.5 deg of primary, and the plan, replayed from the held start,
    stops where the search says."""
    sim = rom_sim
    planner = SaccadePlanner(sim)
    prof = planner.plan(10.0, "left", start_deg=-10.0, t0=0.005)
    search = prof.info["search"]
    assert abs(search["landing_error_deg"]) <= 0.5, search
    planner._start_held((planner._held[(True, -10.0)], planner.step_activations(-10.0, "left")))
    assert np.degrees(sim.model.gaze(sim.state)["fick_rad"][0]) == pytest.approx(-10.0, abs=0.06)
    stop, _ = _stop(sim, prof, 0)
    assert stop == pytest.approx(search["landing_error_deg"], abs=0.15)  # target 0: the error is the gaze
    assert abs(stop) <= 0.5, stop


def test_the_probe_aims_the_landing_search(rom_sim):
    """10 deg to the right from rest: the first trial is the pulse end where the probe, coasting
    on for COAST_S, lands on the target, not the probe's own (longest) end; the search lands
    within its tolerance in at most two landings (the secant from the probe's end took three),
    and the plan, replayed from rest, stops there."""
    sim = rom_sim
    sim.reset()
    planner = SaccadePlanner(sim)
    prof = planner.plan(10.0, "right", t0=0.005)
    search = prof.info["search"]
    first_error = search["trials"][0][1]
    assert abs(first_error) < 1.0, search  # the probe's end (45 ms) lands 2.8 deg past
    assert search["converged"] and len(search["trials"]) <= 2, search
    sim.reset()
    stop, _ = _stop(sim, prof, 0)
    assert -stop - 10.0 == pytest.approx(search["landing_error_deg"], abs=0.05)


def test_reduced_static_solves_with_the_cheap_tangent_reach_the_exact_ones_equilibrium(rom_sim):
    """The planner's static solves on the reduced model use the stepper's tangent (without the
    groups' volume Hessians) and fall back to the exact one where Newton fails: both reach the
    same equilibrium, within the planner's static tolerance."""
    from eye_orbit_core.equilibrium import ramp
    from eye_orbit_core.integrators import ConvergenceError, NewtonSettings
    sim = rom_sim
    r = sim.rest_activations
    hold = dict(r, LR=r["LR"] + 0.15, MR=max(0.0, r["MR"] - 0.15))
    settings = NewtonSettings(rtol=1e-6, increment_tol=1e-4, max_iterations=40, shift_indefinite=True,
                              reuse_tangent=True, reuse_ratio=0.5)

    def solve(solver):
        s = sim.rest_state.copy()
        s.t = 0.0
        with sim.model.driven_by(ramp(r, hold)):
            s = solver.solve(s, 1.0, steps=1)
        return np.degrees(sim.model.gaze(s)["fick_rad"][:2])

    exact = solve(sim.static_solver(settings))
    cheap = sim.static_solver(settings)
    cheap.exact_tangent = False
    assert exact[0] > 5.0  # the LR turns a left eye to the left (+yaw)
    assert np.allclose(solve(cheap), exact, atol=1e-4)
    assert cheap.solvers[True].factorizations == 0  # the cheap tangent did it
    failing = sim.static_solver(settings)
    failing.exact_tangent = False
    solve_with = failing._solve_with

    def cheap_fails(volume_hessian, *args):
        if not volume_hessian:
            raise ConvergenceError("stand-in for a stalled cheap solve")
        return solve_with(volume_hessian, *args)
    failing._solve_with = cheap_fails
    assert np.allclose(solve(failing), exact, atol=1e-4)
    assert failing.solvers[True].factorizations > 0


def test_a_small_saccade_whose_shortest_pulse_overshoots_gets_a_lower_burst(rom_sim):
    """5 deg to the left from rest: even the shortest pulse with the law's burst lands about
    1.4 deg past the target (the slide back to the step carries the eye on), so the search
    lowers the burst at that pulse length; the plan lands within the search's tolerance, and
    replayed from rest it stops there. The shortest pulse's full burst is not landed in the
    search: the secant through two longer pulses' landings estimates it; replayed here, it lands
    near the estimate."""
    sim = rom_sim
    planner = SaccadePlanner(sim)
    prof = planner.plan(5.0, "left", t0=0.005)
    search = prof.info["search"]
    assert all(e > 0.5 for _, e in search["trials"]), search  # the law's burst overshoots
    full = search["shortest_pulse_estimate_deg"]
    assert full > 0.5 and 1.0 not in dict(search["burst_trials"]), search
    assert search["converged"] and abs(search["landing_error_deg"]) <= planner.landing_tolerance_deg, search
    burst = prof.info["burst_fraction"]
    assert 0.0 < burst < 1.0
    step = planner.step_activations(5.0, "left")
    law = planner.burst_activation(5.0, step["LR"])
    assert prof.info["pulse_activation"] == pytest.approx(step["LR"] + burst * (law - step["LR"]))
    sim.reset()
    stop, _ = _stop(sim, prof, 0)
    assert stop - 5.0 == pytest.approx(search["landing_error_deg"], abs=0.05)
    d = prof.to_dict()  # the same pulse with the law's full burst
    d["segments"]["LR"]["pulse"] = law
    sim.reset()
    stop, _ = _stop(sim, ActivationProfile.from_dict(d), 0)
    assert stop - 5.0 == pytest.approx(full, abs=0.1)


def test_a_saccade_too_small_for_no_burst_gets_a_shallower_antagonist_pause(rom_sim):
    """2 deg to the left from rest: even with no burst above the step the eye stops about
    0.3 deg past the target (the antagonist's full pause and the slide carry it on; the search
    stopped there, not converged, before). Below no burst the search makes the antagonist's
    pause shallower (a negative fraction: the antagonist keeps -fraction of its step through
    the pulse): the plan lands within the tolerance, and replayed from rest it stops there;
    the same pulse with the full pause, replayed, stops past the tolerance as the search's
    own no-burst landing did."""
    sim = rom_sim
    planner = SaccadePlanner(sim)
    prof = planner.plan(2.0, "left", t0=0.005)
    search = prof.info["search"]
    assert search["converged"] and abs(search["landing_error_deg"]) <= planner.landing_tolerance_deg, search
    burst = prof.info["burst_fraction"]
    assert -1.0 <= burst < 0.0, search
    step = planner.step_activations(2.0, "left")
    assert prof.info["pulse_activation"] == pytest.approx(step["LR"])  # no burst above the step
    assert prof.info["antagonist_pulse_activation"] == pytest.approx(-burst * step["MR"])
    assert 0.0 < prof.segments["MR"].pulse < step["MR"]
    bursts = dict(search["burst_trials"])
    assert bursts[0.0] > planner.landing_tolerance_deg, search  # no burst is landed first, and overshoots
    assert len(bursts) <= 4, search  # the law's burst, one secant, no burst, one below
    sim.reset()
    stop, _ = _stop(sim, prof, 0)
    assert stop - 2.0 == pytest.approx(search["landing_error_deg"], abs=0.05)
    d = prof.to_dict()  # the same pulse with no burst and the antagonist's full pause
    d["segments"]["LR"]["pulse"], d["segments"]["MR"]["pulse"] = step["LR"], 0.0
    sim.reset()
    stop, _ = _stop(sim, ActivationProfile.from_dict(d), 0)
    assert stop - 2.0 > planner.landing_tolerance_deg


def test_landings_0_aims_the_pulse_by_the_probe_alone(rom_sim):
    """landings=0 (a live generator's quick plan): the pulse end the probe aims at, with no
    landing simulated: the full search's first trial, for fewer time steps; the eye, run from
    rest, stops where that trial landed (0.64 deg past: within the main sequence's 1 deg, not the
    search's tolerance; it drifts back to 0.02 deg by 350 ms). A pulse shorter than
    AIM_MIN_PULSE_S (5 deg: the burst is too strong, the aimed pulse lands 1.6 deg past) is
    searched as usual, on the same probe."""
    from eye_orbit_core.saccade import AIM_MIN_PULSE_S
    sim = rom_sim
    full = SaccadePlanner(sim).plan(10.0, "left", t0=0.005)
    aimed = SaccadePlanner(sim, landings=0).plan(10.0, "left", t0=0.005)
    s, f = aimed.info["search"], full.info["search"]
    assert s["aimed_by_probe"] and s["trials"] == [] and s["converged"] is None, s
    assert aimed.info["pulse_s"] >= AIM_MIN_PULSE_S and aimed.info["burst_fraction"] == 1.0
    assert f["trials"][0][0] == pytest.approx(aimed.info["pulse_s"]), (f, s)
    assert s["steps"] < f["steps"]
    sim.reset()
    stop, _ = _stop(sim, aimed, 0)
    assert stop - 10.0 == pytest.approx(f["trials"][0][1], abs=0.05)
    assert abs(stop - 10.0) <= 1.0, stop  # the main sequence's landing check, not the search's 0.25 deg
    # 5 deg: the aimed pulse is too short to trust, and the plan is the full search's
    small_full = SaccadePlanner(sim).plan(5.0, "right", t0=0.005)
    small = SaccadePlanner(sim, landings=0).plan(5.0, "right", t0=0.005)
    assert small.info["search"]["trials"] and "aimed_by_probe" not in small.info["search"]
    assert small.to_dict()["segments"] == small_full.to_dict()["segments"]
    with pytest.raises(ValueError, match="landings"):
        SaccadePlanner(sim, landings=-1)


def test_a_step_search_starts_from_the_equilibria_found_on_its_side(rom_sim):
    """The step's secant starts from the two static equilibria nearest the target that the
    planner has found on that side (rest among them): after the 10 deg step, the 20 deg one
    needs fewer static solves than a fresh planner's, and holds the same gaze to the search's
    tolerance (0.05 deg)."""
    warm = SaccadePlanner(rom_sim, search=False)
    warm.step_activations(10.0, "left")
    before = warm.static_solves
    step_warm = warm.step_activations(20.0, "left")
    solves_warm = warm.static_solves - before
    fresh = SaccadePlanner(rom_sim, search=False)
    step_fresh = fresh.step_activations(20.0, "left")
    print(f"20 deg step: {solves_warm} static solves after the 10 deg one, {fresh.static_solves} fresh")
    assert solves_warm < fresh.static_solves
    for planner, step in ((warm, step_warm), (fresh, step_fresh)):
        yaw = np.degrees(rom_sim.model.gaze(planner.static_state(step))["fick_rad"][0])
        assert yaw == pytest.approx(20.0, abs=0.06)
    # the other side and the other axis are searched from rest as before
    before = warm.static_solves
    warm.step_activations(-10.0, "right")
    other = SaccadePlanner(rom_sim, search=False)
    other.step_activations(-10.0, "right")
    assert warm.static_solves - before == other.static_solves
