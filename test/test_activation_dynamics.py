"""Muscle activation dynamics (eye_orbit_core/activation.py): neural drive u -> activation a by
da/dt = (u - a) / tau, tau_act rising, tau_deact falling; the closed form over a held-excitation
step, exactness against a numerical integration of the ODE, the coupled scheme's second order,
Newton consistency, the configuration, and the Simulation and node that use it.

Unit tests run on a small muscle block; the ones that build the eye (the shipped reduced model
of the coarse eye, ~2 s once compiled) are in the slow tier.
"""
import math
import time

import numpy as np
import pytest

from eye_orbit_core import config
from eye_orbit_core.activation import ActivationDynamics
from eye_orbit_core.integrators import GeneralizedAlpha, NewtonSettings, StaticSolver
from eye_orbit_core.materials import muscle
from eye_orbit_core.mesh import box
from eye_orbit_core.problem import Problem
from eye_orbit_core.rigid import RigidBody

TAU_ACT, TAU_DEACT = 0.005, 0.020  # distinct, so that using the wrong one shows


# ------------------------------------------------------------------ the ODE alone

def test_step_up_follows_the_activation_time_constant():
    """A step of excitation from 0.1 to 0.8: one time constant brings a 1 - 1/e of the way,
    ln 2 time constants half way, and dA/dt = (u - a) / tau_act all along."""
    dyn = ActivationDynamics(TAU_ACT, TAU_DEACT)
    s = dyn.step(0.3, 0.1, 0.8)  # starts at t0 = 0.3 s
    assert s.tau == TAU_ACT
    assert s.at(0.3) == 0.1
    assert s.at(0.3 + TAU_ACT) == pytest.approx(0.8 - 0.7 / math.e, rel=1e-14)
    assert s.at(0.3 + TAU_ACT * math.log(2.0)) == pytest.approx(0.45, rel=1e-14)
    for t in (0.3005, 0.302, 0.31):
        h = 1e-7
        rate = (s.at(t + h) - s.at(t - h)) / (2 * h)
        assert rate == pytest.approx((0.8 - s.at(t)) / TAU_ACT, rel=1e-6)
    assert s.at(0.3 + 1.0) == pytest.approx(0.8, abs=1e-15)  # settles on the excitation


def test_step_down_follows_the_deactivation_time_constant():
    dyn = ActivationDynamics(TAU_ACT, TAU_DEACT)
    s = dyn.step(0.0, 0.9, 0.2)
    assert s.tau == TAU_DEACT
    assert s.at(TAU_DEACT) == pytest.approx(0.2 + 0.7 / math.e, rel=1e-14)
    assert s.at(TAU_DEACT * math.log(2.0)) == pytest.approx(0.55, rel=1e-14)
    # a held activation equal to its excitation stays put
    assert dyn.advance(0.4, 0.4, 0.05) == 0.4


def rk4(a, u, tau_of, h, n):
    """n classical Runge-Kutta steps of da/dt = (u - a) / tau(u, a), u constant."""
    f = lambda a: (u - a) / tau_of(u, a)  # noqa: E731
    for _ in range(n):
        k1 = f(a)
        k2 = f(a + 0.5 * h * k1)
        k3 = f(a + 0.5 * h * k2)
        k4 = f(a + h * k3)
        a += h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return a


def test_exact_against_a_numerical_integration_of_the_ode():
    """Under a varying excitation sequence (held per 1 ms step, as commands arrive, with rises,
    falls, holds and reversals), the stepped closed form is the ODE's solution: RK4 with 1/8,
    1/16 and 1/32 of a step converges to it at fourth order (errors / 16 per halving), and the
    finest is within 1e-9 of it. tau is chosen by the ODE's own switching rule in RK4."""
    rng = np.random.default_rng(7)
    dt = 1e-3
    u_seq = np.concatenate([np.full(6, 0.9), rng.uniform(0, 1, 20), np.full(8, 0.0), [0.5, 0.5, 0.2, 0.7]])
    dyn = ActivationDynamics(TAU_ACT, TAU_DEACT)
    a = [0.1]
    for u in u_seq:
        a.append(dyn.advance(a[-1], u, dt))
    a = np.array(a)
    errors = []
    for sub in (8, 16, 32):
        ref = [0.1]
        for u in u_seq:
            ref.append(rk4(ref[-1], u, dyn.tau, dt / sub, sub))
        errors.append(np.max(np.abs(np.array(ref) - a)))
    assert errors[-1] < 1e-9, errors
    for coarse, fine in zip(errors, errors[1:]):
        assert 12 < coarse / fine < 20, errors  # fourth order of the reference, not of ours: ours is exact
    # ours at any step size: two half steps give the same activation as one step
    for a0, u in ((0.1, 0.9), (0.8, 0.05)):
        half = dyn.advance(dyn.advance(a0, u, dt / 2), u, dt / 2)
        assert half == pytest.approx(dyn.advance(a0, u, dt), rel=1e-14)


@pytest.mark.parametrize("kwargs, text", [
    ({"tau_activation": -0.005, "tau_deactivation": 0.005}, "tau_activation = -0.005 s is outside"),
    ({"tau_activation": 0.005, "tau_deactivation": 0.0}, "tau_deactivation = 0.0 s is outside"),
    ({"tau_activation": 0.005, "tau_deactivation": float("nan")}, "tau_deactivation = nan"),
    ({"tau_activation": "fast", "tau_deactivation": 0.005}, "tau_activation must be a time in s"),
])
def test_bad_time_constants_name_the_problem(kwargs, text):
    with pytest.raises(ValueError, match=text):
        ActivationDynamics(**kwargs)


def test_mapping_needs_both_time_constants():
    with pytest.raises(ValueError, match="needs exactly"):
        ActivationDynamics.from_mapping({"tau_activation": 0.005})
    with pytest.raises(ValueError, match="needs exactly"):
        ActivationDynamics.from_mapping({"tau_activation": 0.005, "tau_deactivation": 0.005, "tau": 1})
    d = ActivationDynamics.from_mapping({"tau_activation": 0.004, "tau_deactivation": 0.006})
    assert d.as_dict() == {"tau_activation": 0.004, "tau_deactivation": 0.006}


# ------------------------------------------------------------------ configuration

def _cfg(**activation_dynamics):
    data = __import__("yaml").safe_load((config.CONFIG_DIR / "calibrated.yaml").read_text())
    data["activation_dynamics"] = activation_dynamics or None
    return data


def test_parameter_sets_seed_has_none_calibrated_has_the_upat_constants():
    assert config.load("seed").get("activation_dynamics") is None
    assert config.load("calibrated")["activation_dynamics"] == {"tau_activation": 0.005, "tau_deactivation": 0.005}
    assert "activation_dynamics" not in config.validate(_cfg())  # null = none


@pytest.mark.parametrize("entry, text", [
    ({"tau_activation": "-5 ms", "tau_deactivation": "5 ms"}, "activation_dynamics.tau_activation = '-5 ms' is out of range"),
    ({"tau_activation": "5 ms", "tau_deactivation": "2 s"}, "activation_dynamics.tau_deactivation = '2 s' is out of range"),
    ({"tau_activation": "5 mN", "tau_deactivation": "5 ms"}, "activation_dynamics.tau_activation"),
    ({"tau_activation": "5 ms"}, "missing key 'activation_dynamics.tau_deactivation'"),
    ({"tau_activation": "5 ms", "tau_deactivation": "5 ms", "tau_act": "5 ms"}, "unknown key 'activation_dynamics.tau_act'"),
])
def test_config_errors_name_the_key(entry, text):
    with pytest.raises(config.ConfigError, match=text):
        config.validate(_cfg(**entry), "calibrated.yaml")


def test_model_hash_leaves_the_activation_dynamics_out():
    """The filter is not part of the FE model: the hash (rest cache, reduced-model files) is the
    same with and without it, and still changes with a parameter of the FE model."""
    from eye_orbit_core.simulation import model_hash
    mesh = box(0.01, 0.01, 0.01, 1, 1, 1)
    with_ = config.validate(_cfg(tau_activation="5 ms", tau_deactivation="7 ms"))
    without = config.validate(_cfg())
    other = config.validate(_cfg(tau_activation="1 ms", tau_deactivation="50 ms"))
    assert model_hash(mesh, with_, "left") == model_hash(mesh, without, "left") == model_hash(mesh, other, "left")
    stiffer = dict(without, muscle=dict(without["muscle"], mu=2 * without["muscle"]["mu"]))
    assert model_hash(mesh, stiffer, "left") != model_hash(mesh, without, "left")


# ------------------------------------------------------------------ a muscle block driven by excitation

class Driver:
    """The block's activation as a function of time: the rest ramp in static pseudo-time t <= 0,
    then whatever `law` gives; records the times it is asked for."""

    def __init__(self, rest):
        self.rest, self.law, self.times = rest, None, []

    def __call__(self, t):
        if t <= 0.0:
            return self.rest * (1.0 + t)
        self.times.append(t)
        return self.law(t)


def muscle_block(driver, cells=(6, 2, 2)):
    """The demo's block (eye_orbit_core/demo.py): 20 x 4 x 4 mm of the muscle law, clamped at x = 0,
    its free end carried by a 7.5 g plate pulled by 80 mN; at static rest at w_a = 0.1129."""
    L, w = 0.02, 0.004
    mesh = box(L, w, w, *cells, origin=(0.0, -w / 2, -w / 2))
    mesh.fibres[:] = (1.0, 0.0, 0.0)
    mat = muscle(17.92e3, 15.0, 1.0, 0.7866, kappa=1000.0, density=1060.0, viscosity=5.0)
    problem = Problem(mesh, {"all": mat})
    problem.fix(mesh.node_sets["xmin"])
    problem.add_rigid_body(RigidBody("plate", mesh.node_sets["xmax"], 7.5e-3, 7.5e-3 * w ** 2 / 6 * np.eye(3),
                                     np.array([L, 0.0, 0.0])))
    problem.add_body_force("plate", lambda t: [0.08 * min(1.0, 1.0 + t), 0.0, 0.0])
    problem.set_activation("all", driver)
    rest = StaticSolver(problem).solve(problem.initial_state(t=-1.0), t_end=0.0, steps=5)
    return problem, rest


W_REST = 0.1129


def excitation(t):
    """Commands held per 2 ms: up to 0.3 for 4 ms, then down to 0.02 (both time constants)."""
    return 0.3 if t < 0.004 - 1e-12 else 0.02


def run_block(h, t_end=0.008, lag=False, settings=None):
    """Generalized-alpha on the block with activation dynamics, step h; returns the plate's
    x (m) at t_end, the Newton stats of each step and the driver. lag=True holds each step's
    start activation over the step instead (what a filter updated outside the step does)."""
    dyn = ActivationDynamics(TAU_ACT, TAU_DEACT)
    drv = Driver(W_REST)
    problem, state = muscle_block(drv)
    integ = GeneralizedAlpha(problem, rho_inf=0.8, settings=settings)
    a, stats = W_REST, []
    for _ in range(int(round(t_end / h))):
        step = dyn.step(state.t, a, excitation(state.t))
        drv.law = (lambda t, a=a: a) if lag else step.at
        state = integ.advance(state, h)
        a = step.at(state.t)
        stats += [s for _, s in integ.last_stats]
    return float(state.bodies[0].c[0]), stats, drv


@pytest.mark.slow  # 84 steps of the block, ~15 s
def test_coupled_scheme_is_second_order_and_a_lagged_filter_is_not():
    """The plate's position at 8 ms with the closed-form activation inside the step, at steps of
    2, 1 and 0.5 ms: successive differences fall ~4x per halving (generalized-alpha's second
    order is kept). Holding the step's start activation instead (a filter advanced outside the
    implicit step) is first order: its differences fall ~2x."""
    x = {lag: [run_block(h, lag=lag)[0] for h in (2e-3, 1e-3, 0.5e-3)] for lag in (False, True)}
    ratio = {lag: (v[0] - v[1]) / (v[1] - v[2]) for lag, v in x.items()}
    print("plate x (m)", x, "difference ratios", ratio)
    assert 3.5 < ratio[False] < 4.5, (x, ratio)
    assert 1.6 < ratio[True] < 2.6, (x, ratio)
    # both converge to the same motion
    assert abs(x[True][2] - x[False][2]) < 3 * abs(x[True][1] - x[True][2])


def test_newton_sees_the_activation_at_the_step_end_and_converges_quadratically():
    """Generalized-alpha (this Lie-group form) evaluates the muscle at t_n+1 only: every residual
    of a step asks the activation at t_n + h, so the closed form's value there is what the step
    solves with: the same Newton iterations, to the bit, as holding that value. With full Newton
    the residual falls quadratically (no unknown was added, the tangent is the mechanical one)."""
    full = NewtonSettings(rtol=1e-12)
    x, stats, drv = run_block(1e-3, t_end=0.004, settings=full)
    steps = 4
    assert sorted(set(np.round(drv.times, 12))) == [pytest.approx(k * 1e-3, abs=1e-15) for k in range(1, steps + 1)]
    # the same run holding a_{n+1} = the closed form at the step end, as a plain activation
    dyn = ActivationDynamics(TAU_ACT, TAU_DEACT)
    drv2 = Driver(W_REST)
    problem, state = muscle_block(drv2)
    integ = GeneralizedAlpha(problem, rho_inf=0.8, settings=full)
    a, held_stats = W_REST, []
    for _ in range(steps):
        a_end = dyn.step(state.t, a, excitation(state.t)).at(state.t + 1e-3)
        drv2.law = lambda t, v=a_end: v
        state = integ.advance(state, 1e-3)
        a = a_end
        held_stats += [s for _, s in integ.last_stats]
    assert float(state.bodies[0].c[0]) == x
    assert [s.iterations for s in held_stats] == [s.iterations for s in stats]
    for s in stats:
        r = np.array(s.residuals)
        r = r[r > 1e-10 * r[0]]  # above round-off
        assert len(r) >= 3, s.residuals
        # quadratic: log(r_k+1 / r_0) / log(r_k / r_0) -> 2 in the last iterations
        orders = np.log(r[2:] / r[0]) / np.log(r[1:-1] / r[0])
        assert orders[-1] > 1.7, (s.residuals, orders)


# ------------------------------------------------------------------ the Simulation (builds the eye)

@pytest.fixture(scope="module")
def rom_pair():
    """The shipped reduced model of the coarse eye, with and without activation dynamics."""
    from eye_orbit_core.simulation import Simulation
    return Simulation("coarse", backend="rom"), Simulation("coarse", backend="rom", activation_dynamics=True)


@pytest.mark.slow
def test_simulation_hash_and_shipped_reduced_model_unchanged(rom_pair):
    """The shipped coarse ROM loads with activation dynamics on (its file is checked against the
    model hash), and the hash is the one without."""
    off, on = rom_pair
    assert on.model_hash == off.model_hash
    assert on.describe()["activation_dynamics"] == {"tau_activation": 0.005, "tau_deactivation": 0.005}
    assert off.describe()["activation_dynamics"] is None


@pytest.mark.slow
def test_simulation_activation_lags_the_excitation(rom_pair):
    """With dynamics the command is the excitation: the activation after k steps is the closed
    form of the 5 ms time constant, the muscle law is driven by it, and outputs() reports both;
    without, the command is the activation at once."""
    off, on = rom_pair
    for sim in rom_pair:
        sim.reset()
    r = on.rest_activations
    assert on.outputs()["activation"] == on.outputs()["excitation"] == r
    cmd = dict(r, MR=0.6)
    on.set_activations(cmd)
    off.set_activations(cmd)
    assert on.activations["MR"] == r["MR"] and on.excitations["MR"] == 0.6
    for k in range(1, 4):
        on.step()
        off.step()
        o = on.outputs()
        want = 0.6 + (r["MR"] - 0.6) * math.exp(-k * on.dt / 0.005)
        assert o["activation"]["MR"] == pytest.approx(want, rel=1e-12)
        assert o["excitation"]["MR"] == 0.6 and o["activation"]["LR"] == r["LR"]
        assert off.outputs()["activation"]["MR"] == 0.6 == off.outputs()["excitation"]["MR"]
    # the muscle feels less than the held command: less tension than without dynamics
    assert on.outputs()["muscle_tension"]["MR"] < off.outputs()["muscle_tension"]["MR"]


@pytest.mark.slow
def test_simulation_snapshot_restore_reset_and_failed_step(rom_pair):
    """The activations are state: a restored snapshot continues bit for bit, reset returns to
    activation = excitation = rest, and a failed step leaves them as they were."""
    from eye_orbit_core.simulation import ConvergenceError
    _, sim = rom_pair
    sim.reset()
    r = sim.rest_activations
    sim.set_activations(dict(r, LR=0.5, MR=0.0))
    sim.step()
    sim.step()
    snap = sim.snapshot()
    sim.set_activations(dict(r, LR=0.0, MR=0.3))  # commanded after the snapshot: part of the run

    def run():
        out = []
        for _ in range(3):
            sim.step()
            o = sim.outputs()
            out.append((o["quaternion_xyzw"].tolist(), o["activation"], o["excitation"]))
        return out
    first = run()
    again = []
    for _ in range(2):
        sim.restore(snap)
        assert sim.excitations == dict(r, LR=0.5, MR=0.0)
        sim.set_activations(dict(r, LR=0.0, MR=0.3))
        again.append(run())
    assert again[0] == again[1]  # bit for bit
    # the same activations; the gaze within Newton's tolerance (the continued run reused its
    # factorization, a restore starts a fresh integrator; REALTIME_NEWTON keeps the gaze within
    # 1e-4 deg of a 1e-10 solve; these few steps agree to 1e-7 in quaternion components)
    assert [a[1:] for a in again[0]] == [f[1:] for f in first]
    assert np.allclose([a[0] for a in again[0]], [f[0] for f in first], rtol=0, atol=1e-7)
    act = sim.activations
    real = sim.integrator.advance

    def failing(state, h):
        raise ConvergenceError("Newton did not converge")
    sim.integrator.advance = failing
    with pytest.raises(ConvergenceError):
        sim.step()
    assert sim.activations == act
    sim.integrator.advance = real
    sim.reset()
    assert sim.activations == sim.excitations == r


@pytest.mark.slow
def test_simulation_reduced_integrator_asks_the_step_end(rom_pair, monkeypatch):
    """The reduced model's generalized-alpha also evaluates the muscles at t_n+1 only."""
    from eye_orbit_core import activation
    _, sim = rom_pair
    sim.reset()
    asked = []
    real = activation.Step.at
    monkeypatch.setattr(activation.Step, "at", lambda self, t: asked.append(t) or real(self, t))
    sim.set_activations(dict(sim.rest_activations, SR=0.4))
    sim.step()
    sim.step()
    assert sorted(set(asked)) == [sim.dt, 2 * sim.dt]


def test_options_refused_with_a_reason():
    """True needs time constants in the parameter set (seed has none); other values are refused."""
    from eye_orbit_core.simulation import Simulation
    sim = Simulation.__new__(Simulation)
    sim.cfg, sim.parameter_set = config.load("seed"), "seed"
    with pytest.raises(ValueError, match="parameter set 'seed' has no activation_dynamics"):
        sim._activation_dynamics(True)
    with pytest.raises(ValueError, match="activation_dynamics must be None, False, True"):
        sim._activation_dynamics("on")
    assert sim._activation_dynamics(None) is None and sim._activation_dynamics(False) is None
    assert sim._activation_dynamics({"tau_activation": 0.01, "tau_deactivation": 0.02}).tau_deactivation == 0.02


# ------------------------------------------------------------------ the node (ROS)

@pytest.mark.slow
@pytest.mark.ros
def test_node_publishes_the_activation_lagging_the_command_and_replays(tmp_path):
    """The node with activation_dynamics true: ~/activation_state is published (and recorded) in
    muscle_names order, lags the command by the 5 ms time constant, and the bag replays bit for
    bit (the metadata carries the time constants)."""
    import json

    rclpy = pytest.importorskip("rclpy")
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from std_msgs.msg import Float64MultiArray

    from eye_orbit_core import cli
    from eye_orbit_ros.eye_dynamics import EyeDynamics
    from eye_orbit_ros.mcap_log import read_bag

    ctx = Context()
    rclpy.init(context=ctx, domain_id=90 + __import__("os").getpid() % 10)
    bag = tmp_path / "dyn.mcap"
    try:
        node = EyeDynamics(autostart=False, context=ctx, parameter_overrides=[
            Parameter("backend", value="rom"), Parameter("activation_dynamics", value=True),
            Parameter("log.enabled", value=True), Parameter("log.path", value=str(bag)),
            Parameter("output_rate_hz", value=1000.0)])
        got = []
        sub_node = rclpy.create_node("probe_activation", context=ctx)
        sub_node.create_subscription(Float64MultiArray, "/eye_dynamics/activation_state", got.append, 20)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(sub_node)
        deadline = time.monotonic() + 10.0
        while node.pub_activation.get_subscription_count() == 0 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        sim = node.sim
        r = [sim.rest_activations[m] for m in sim.muscles]
        node.runner.publish_current()
        for k in range(8):
            if k == 1:
                node._on_activations(Float64MultiArray(data=[r[0], 0.7, r[2], r[3]]))
            assert node.runner.step()[0]
        node.shutdown()
        while len(got) < 9 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        executor.shutdown()
        sub_node.destroy_node()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
    b = read_bag(bag)
    md = b.eye_orbit()
    assert md["activation_dynamics"] == {"tau_activation": 0.005, "tau_deactivation": 0.005}
    assert md["parameters"]["activation_dynamics"] is True
    series = b.topics["/eye_dynamics/activation_state"]
    mr = sim.muscles.index("MR")
    times = [t for t, _ in series]
    assert times == [k * 1_000_000 for k in range(9)]
    a = [m.data[mr] for _, m in series]
    # the command applies at the step from t = 1 ms: a(t) = 0.7 + (rest - 0.7) exp(-(t - 1 ms) / 5 ms)
    assert a[:2] == [r[mr], r[mr]]
    for k in range(2, 9):
        assert a[k] == pytest.approx(0.7 + (r[mr] - 0.7) * math.exp(-(k - 1) * 1e-3 / 0.005), rel=1e-12)
    assert a[-1] < 0.6  # still 0.15 below the command after 7 ms (without dynamics: 0.7 from the first step)
    assert [list(m.data) for m in got] == [list(m.data) for _, m in series]  # what a subscriber receives
    out = tmp_path / "replay.json"
    assert cli.main(["replay", str(bag), "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["max_difference_rad"] == 0.0 and res["activation_dynamics"] == md["activation_dynamics"], res
