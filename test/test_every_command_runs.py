"""Every valid command runs: violent but valid activation commands on the coarse eye, on the FE
model and on the shipped reduced model, run without a solver failure and with finite outputs.

(a) a return saccade from 20 deg (right) to primary: the planner's rule for a pulse from a held
    position (burst of the agonist, silenced antagonist, slide to the resting step);
(b) an instant switch from (MR 1, LR 0) to (MR 0, LR 1) while the eye is at about 20 deg.

The eye starts held at 20 deg right: the static equilibrium with the reciprocal step MR rest +
0.2, LR 0 (checked to be 20 +- 2 deg on each backend: an input, not a result). FE steps of the
coarse eye cost seconds each, so the FE runs are short (dt 2 ms; 16 ms of the return, 2 ms of
MR 1 and 12 ms after the switch: through the burst onset and the reversal, where Newton is
tested hardest; 40 and 30 ms also ran without failure once, at 10-18 s per step on a loaded
machine); the reduced model runs 100 ms of each at dt 1 ms.
"""
import numpy as np
import pytest

from eye_orbit_core.runner import outputs_finite
from eye_orbit_core.saccade import SLIDE_TAU, ActivationProfile, PulseStep, SaccadePlanner, main_sequence_duration
from eye_orbit_core.simulation import Simulation

pytestmark = pytest.mark.slow

STEP_K = 0.2  # MR rest + 0.2, LR 0: holds about 20 deg to the right (left eye: MR adducts)
RUNS = {"fe": {"dt": 2e-3, "return_s": 0.016, "t_switch": 0.002, "switch_s": 0.014},
        "rom": {"dt": 1e-3, "return_s": 0.100, "t_switch": 0.004, "switch_s": 0.100}}


@pytest.fixture(scope="module", params=["rom", "fe"])
def held_20(request, warm_rest_cache):
    """(simulation, snapshot of the eye held at ~20 deg right, the activations holding it)."""
    backend = request.param
    if backend == "fe":
        warm_rest_cache()
    sim = Simulation("coarse", backend=backend, dt=RUNS[backend]["dt"])
    r = sim.rest_activations
    hold = dict(r, MR=r["MR"] + STEP_K, LR=max(0.0, r["LR"] - STEP_K))
    s = SaccadePlanner(sim, search=False).static_state(hold)
    yaw = np.degrees(sim.model.gaze(s)["fick_rad"][0])
    assert -22.0 < yaw < -18.0, f"{backend}: the hold is at {yaw:.2f} deg, not about -20"
    s.t = 0.0
    sim.restore((s, sim.snapshot()[1]))
    sim.set_activations(hold)
    return backend, sim, sim.snapshot(), hold, yaw


def run(sim, profile, duration):
    """Step `duration` s under profile(t); every output finite. Returns the yaw (deg) per step."""
    yaws = []
    for _ in range(int(round(duration / sim.dt))):
        sim.set_activations(profile(sim.t))
        sim.step()  # raises ConvergenceError if Newton fails even after halving
        o = sim.outputs()
        assert outputs_finite(o), f"non-finite output at t = {sim.t:.4f} s"
        yaws.append(float(np.degrees(o["fick"][0])))
    return np.array(yaws)


def test_return_saccade_from_20_deg_to_primary(held_20):
    backend, sim, snap, hold, yaw0 = held_20
    sim.restore(snap)
    sim.set_activations(hold)
    r = sim.rest_activations
    planner = SaccadePlanner(sim, search=False)
    pulse = planner.pulse_fraction * main_sequence_duration(20.0)  # the rule from a held position
    burst = planner.burst_activation(20.0, r["LR"])
    segs = {m: PulseStep(hold[m]) for m in sim.muscles}
    segs["LR"] = PulseStep(hold["LR"], 0.0, burst, pulse, r["LR"], SLIDE_TAU)
    segs["MR"] = PulseStep(hold["MR"], 0.0, 0.0, pulse, r["MR"], SLIDE_TAU)
    yaws = run(sim, ActivationProfile(segs), RUNS[backend]["return_s"])
    print(f"{backend}: yaw from {yaw0:.2f} deg: max {yaws.max():.2f} deg, end {yaws[-1]:.2f} deg")
    assert yaws.max() > yaw0 + 2.0  # the eye turned back towards primary


def test_instant_switch_from_medial_to_lateral_rectus_at_20_deg(held_20):
    backend, sim, snap, _, _ = held_20
    sim.restore(snap)
    r = sim.rest_activations
    t_switch = RUNS[backend]["t_switch"]
    medial = dict(r, MR=1.0, LR=0.0)
    lateral = dict(r, MR=0.0, LR=1.0)
    yaws = run(sim, lambda t: medial if t < t_switch - 1e-9 else lateral, RUNS[backend]["switch_s"])
    k = int(round(t_switch / sim.dt))
    print(f"{backend}: yaw at the switch {yaws[k - 1]:.2f} deg, min {yaws.min():.2f}, end {yaws[-1]:.2f} deg")
    assert -24.0 < yaws[k - 1] < -18.0  # about 20 deg when the command flips
    assert yaws[-1] > yaws[k - 1] + 2.0  # and the lateral rectus then turns the eye back, to the left


def jumping_commands(seed, low, high):
    """A command stream that jumps every step: each muscle an independent value drawn from
    [low, high] and clipped to [0, 1], as the node's command intake clips (runner.Runner.submit)."""
    rng = np.random.default_rng(seed)
    return lambda muscles: dict(zip(muscles, np.clip(rng.uniform(low, high, len(muscles)), 0.0, 1.0)))


@pytest.mark.parametrize("low, high, seed", [(0.0, 1.0, 7)] + [(-0.5, 1.5, k) for k in (2, 5, 7, 27, 31)],
                         ids=["uniform-7"] + [f"clipped-fuzz-{k}" for k in (2, 5, 7, 27, 31)])
def test_commands_that_jump_every_step_run_on_the_reduced_model(low, high, seed):
    """(c) every muscle jumps to a new random activation every step, 100 steps: the uniform
    stream in [0, 1] and the clipped output of fuzz inputs in [-0.5, 1.5] (a third of the values
    are 0 or 1). The eye swings at up to 160 deg/s under co-contraction, and the integrator's
    predictor (constant pseudo-acceleration) carried it into an inverted element: the uniform
    stream failed at step 18 (t = 18 ms) before Newton learnt to start from the last positions
    instead (integrators.NonFiniteStart). The clipped seeds 2, 5, 27 and 31 (of 32) stopped at
    steps 7, 7, 37 and 8 until every failed start was tried again from the last positions, and
    with a fresh tangent every iteration, before a step cut (integrators.GeneralizedAlpha._step)."""
    sim = Simulation("coarse", backend="rom", dt=1e-3)
    draw = jumping_commands(seed, low, high)
    yaws = run(sim, lambda t: draw(sim.muscles), 0.100)
    print(f"jumping commands [{low}, {high}], seed {seed}: yaw from {yaws.min():.2f} to {yaws.max():.2f} deg")
    assert np.ptp(yaws) > 1.0  # the commands did move the eye


def test_a_clipped_fuzz_stream_runs_on_the_fe_model(warm_rest_cache):
    """The clipped fuzz stream of seed 5 on the FE eye (dt 1 ms), through step 4, where Newton
    stopped: the predictor's state had a residual of 1e57 (a nearly inverted element of the
    globe's contact layer, whose least J falls to 0.008 in this stream) and the kept tangent's
    linear convergence ran out of iterations at every step cut. Six steps here; 100 ran
    (docs/validation.md)."""
    warm_rest_cache()
    sim = Simulation("coarse", backend="fe", dt=1e-3)
    draw = jumping_commands(5, -0.5, 1.5)
    yaws = run(sim, lambda t: draw(sim.muscles), 0.006)
    assert np.ptp(yaws) > 0.1, yaws  # the commands did move the eye
