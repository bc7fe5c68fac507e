"""Generalized-alpha's predictor (Newton's first guess of a step): the solution does not depend
on it, and on the FE eye the constant-velocity guess starts a burst closer than the
pseudo-acceleration one."""
import numpy as np
import pytest

from eye_orbit_core import integrators
from eye_orbit_core.integrators import GeneralizedAlpha, NewtonSettings
from eye_orbit_core.materials import neo_hooke
from eye_orbit_core.mesh import box, perturb
from eye_orbit_core.problem import Problem
from eye_orbit_core.simulation import Simulation


def block():
    mesh = perturb(box(0.01, 0.01, 0.01, 2, 2, 2), 0.2, seed=1)
    pb = Problem(mesh, {"all": neo_hooke(1.0e4, 5.0e4, density=1000.0)})
    pb.fix(mesh.node_sets["xmin"], [0, 1, 2])
    pb.add_traction(mesh.surface_sets["xmax"], lambda t: [4.0e3 if t < 0.004 else -2.0e3, 1.2e3, 0.0])
    return pb


def test_an_unknown_predictor_is_refused():
    with pytest.raises(ValueError, match="predictor must be one of"):
        GeneralizedAlpha(block(), predictor="quadratic")


def test_the_trajectory_does_not_depend_on_the_predictor():
    """Both guesses converge to the same states (tight tolerance): the predictor changes the path
    of Newton's iterations only."""
    runs = {}
    for predictor in GeneralizedAlpha.PREDICTORS:
        pb = block()
        ga = GeneralizedAlpha(pb, 0.8, NewtonSettings(rtol=1e-10), predictor=predictor)
        s, us = pb.initial_state(), []
        for _ in range(30):
            s = ga.advance(s, 2.5e-4)
            us.append(s.u.copy())
        runs[predictor] = np.array(us)
    assert np.abs(runs["velocity"]).max() > 1e-3  # it moved: more than a tenth of the block's size
    np.testing.assert_allclose(runs["velocity"], runs["acceleration"], rtol=0, atol=1e-9)


def test_a_burst_of_the_fe_eye_starts_closer_from_the_velocity(warm_rest_cache):
    """Eighteen 1 ms steps of a full LR burst on the coarse FE eye: from about the tenth step on,
    the pseudo-acceleration of its stiff tissue modes rings from step to step, so extrapolating
    with it starts Newton farther off (more line-search cuts and residual evaluations) than the
    velocity alone. The gaze is the same to the FE's tolerance."""
    warm_rest_cache()
    sim = Simulation("coarse", backend="fe", dt=1e-3)
    assert sim.integrator.predictor == "velocity"  # the FE's default
    evaluations = [0]
    evaluate = sim.problem.evaluate

    def counted(*args, **kwargs):
        evaluations[0] += 1
        return evaluate(*args, **kwargs)

    sim.problem.evaluate = counted
    figures, gaze = {}, {}
    for predictor in GeneralizedAlpha.PREDICTORS:
        sim.reset()  # a fresh integrator, no kept factorization
        sim.integrator.predictor = predictor
        evaluations[0] = cuts = 0
        for _ in range(18):
            sim.set_activations(dict(sim.rest_activations, MR=0.0, LR=1.0))
            sim.step()
            cuts += sum(stats.line_search_cuts for _, stats in sim.integrator.last_stats)
        figures[predictor] = (evaluations[0], cuts)
        gaze[predictor] = np.degrees(sim.outputs()["fick"][:2])
    print("evaluations, line-search cuts:", figures)
    assert abs(gaze["velocity"][0]) > 2.0  # the burst moved the eye
    np.testing.assert_allclose(gaze["velocity"], gaze["acceleration"], rtol=0, atol=1e-6)
    assert figures["velocity"][0] < 0.8 * figures["acceleration"][0], figures
    assert figures["velocity"][1] < figures["acceleration"][1], figures


def test_the_reduced_model_keeps_the_pseudo_acceleration_predictor():
    """Its smooth modes do not ring; on planned saccades it starts about as close as the
    velocity, and the reduced trajectories (and the bags recorded with them) stay as they were
    (docs/core.md, "Dynamics")."""
    assert Simulation("coarse", backend="rom", dt=1e-3).integrator.predictor == "acceleration"


def test_a_failed_start_is_retried_from_the_other_predictor(monkeypatch):
    """The rescue order before a step is cut: the chosen predictor, the other one, the last
    positions (then the same with a fresh tangent every iteration)."""
    pb = block()
    ga = GeneralizedAlpha(pb, 0.8, NewtonSettings(rtol=1e-10, reuse_tangent=True))
    s = ga.advance(pb.initial_state(), 2.5e-4)  # moving: v and a are nonzero, the starts differ
    starts, newton = [], integrators.newton

    def failing_first(problem, state, *args, **kwargs):
        starts.append(state._dq.copy())
        if len(starts) == 1:
            raise integrators.ConvergenceError("first start refused")
        return newton(problem, state, *args, **kwargs)

    monkeypatch.setattr(integrators, "newton", failing_first)
    ga.advance(s, 2.5e-4)
    assert len(starts) == 2
    np.testing.assert_array_equal(starts[0], s.v)
    assert not np.array_equal(starts[1], s.v) and np.any(starts[1] != 0)
