"""Modified Newton (kept factorization) reaches the same states as full Newton, with fewer
factorizations; it refactors by itself when the kept tangent stops converging fast."""
import numpy as np

from eye_orbit_core.integrators import GeneralizedAlpha, NewtonSettings
from eye_orbit_core.materials import neo_hooke_from_E_nu
from eye_orbit_core.mesh import box
from eye_orbit_core.problem import Problem
from eye_orbit_core.rigid import RigidBody, log_so3


def plate_on_block(torque):
    mesh = box(0.04, 0.04, 0.02, 4, 4, 2)
    pb = Problem(mesh, {"all": neo_hooke_from_E_nu(1000.0, 0.49, volumetric="nodal", viscosity=0.5)})
    pb.fix(mesh.node_sets["zmin"])
    pb.add_rigid_body(RigidBody("plate", mesh.node_sets["zmax"], 7.5e-3, 4.3e-7, [0.02, 0.02, 0.02]))
    pb.add_body_torque("plate", lambda t: [0.0, 0.0, torque * min(t / 0.01, 1.0)])
    return pb


def run(pb, reuse, steps=40, h=1e-3):
    ga = GeneralizedAlpha(pb, 0.8, NewtonSettings(reuse_tangent=reuse, rtol=1e-10))
    s = pb.initial_state()
    angles, facts, iters = [], 0, 0
    for _ in range(steps):
        s = ga.advance(s, h)
        angles.append(log_so3(s.bodies[0].R)[2])
        facts += sum(st.factorizations for _, st in ga.last_stats)
        iters += sum(st.iterations for _, st in ga.last_stats)
    return np.array(angles), facts, iters


def test_same_trajectory_fewer_factorizations():
    # a large torque: the plate turns ~30 degrees, so the tangent changes along the way
    full, f_full, _ = run(plate_on_block(4e-3), False)
    mod, f_mod, it_mod = run(plate_on_block(4e-3), True)
    assert np.max(np.abs(full)) > np.radians(15), "the test needs a nonlinear rotation"
    assert np.max(np.abs(mod - full)) < 1e-7 * np.max(np.abs(full))
    assert f_mod < 0.5 * f_full, (f_mod, f_full)
    assert f_mod > 1, "a large rotation should force refactorizations"
    assert it_mod >= 40


def count_tangents(pb):
    """Wraps pb.evaluate: returns {True: calls with the tangent, False: residual only}."""
    calls = {True: 0, False: 0}
    evaluate = pb.evaluate

    def counted(*args, want_K=True, **kwargs):
        calls[bool(want_K)] += 1
        return evaluate(*args, want_K=want_K, **kwargs)
    pb.evaluate = counted
    return calls


def test_a_step_that_starts_converged_evaluates_no_tangent():
    # no load: rest is the equilibrium, every step starts converged and has no factor to reuse;
    # its tangent used to be evaluated anyway (the reduced eye holding rest paid 2.9 of its 3.8 ms)
    pb = plate_on_block(0.0)
    calls = count_tangents(pb)
    ga = GeneralizedAlpha(pb, 0.8, NewtonSettings(reuse_tangent=True, rtol=1e-10))
    s = pb.initial_state()
    for _ in range(5):
        s = ga.advance(s, 1e-3)
        assert [st.iterations for _, st in ga.last_stats] == [0]
    assert calls == {True: 0, False: 5}
    # under load the first step still evaluates its tangent (after the residual alone), and the
    # trajectory is full Newton's, as above
    pb = plate_on_block(4e-3)
    calls = count_tangents(pb)
    ga = GeneralizedAlpha(pb, 0.8, NewtonSettings(reuse_tangent=True, rtol=1e-10))
    ga.advance(pb.initial_state(), 1e-3)
    assert calls[True] >= 1 and ga.last_stats[0][1].factorizations >= 1
