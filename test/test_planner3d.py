"""The 3-D saccade planner (eye_orbit_core/planner3d.py) and the generator's (yaw, pitch) targets.

Fast: the reciprocal increments, the step solver on a known smooth map (root, reach), the
pulse-step's structure, the pulse search on a stand-in plant with a sideways pull, the
generator's wiring on stand-ins (six muscles: one 3-D plan per shift; four recti: pairs
superposed, yaw-only lists unchanged). Slow: one static step of the coarse six-muscle FE model
on Listing's plane."""
import numpy as np
import pytest

from eye_orbit_core.gaze import fick_angles, fick_matrix
from eye_orbit_core.listing import listing_fick_roll
from eye_orbit_core.planner3d import PAIRS, ListingPlanner
from eye_orbit_core.saccade import STOP_FRACTION, ActivationProfile, OutOfRange, PulseStep

SIX = ["LR", "MR", "SR", "IR", "SO", "IO"]
REST6 = {"LR": 0.09, "MR": 0.08, "SR": 0.09, "IR": 0.08, "SO": 0.06, "IO": 0.05}


class StubSim:
    """What the planner reads of a Simulation without stepping: muscles, rest, dt."""
    model_name, eye, dt = "stub6", "left", 1e-3

    def __init__(self, muscles=SIX):
        self.muscles = list(muscles)
        self.rest_activations = {m: REST6.get(m, 0.1) for m in self.muscles}
        self.rest_state = None


class MapPlanner(ListingPlanner):
    """The planner on a known smooth map from increments to (yaw, pitch, torsion) instead of
    static FE solves: coupled and saturating, as the eye is (the gain falls as a pair moves)."""
    A = np.array([[2.9, 0.2, -0.08], [-0.02, -2.9, 1.26], [0.04, 0.77, 1.32]])  # rad per unit k

    def _evaluate(self, k):
        self.static_solves += 1
        return self.A @ np.tanh(1.5 * np.asarray(k)) / 1.5, None


def test_the_planner_needs_the_obliques():
    with pytest.raises(ValueError, match=r"six-muscle.*missing \['IO', 'SO'\]"):
        ListingPlanner(StubSim(SIX[:4]))


def test_reciprocal_increments_never_co_contract_beyond_rest():
    p = ListingPlanner(StubSim())
    rest = p.sim.rest_activations
    a = p.increments_to_activations([0.05, -0.02, 0.3])
    assert a["LR"] == pytest.approx(rest["LR"] + 0.05) and a["MR"] == pytest.approx(rest["MR"] - 0.05)
    assert a["IR"] == pytest.approx(rest["IR"] + 0.02) and a["SR"] == pytest.approx(rest["SR"] - 0.02)
    assert a["SO"] == pytest.approx(rest["SO"] + 0.3) and a["IO"] == 0.0  # the antagonist stops at 0
    assert p.increments_to_activations([0, 0, 0]) == rest
    for k in np.random.default_rng(3).uniform(-0.5, 0.5, (20, 3)):
        a = p.increments_to_activations(k)
        for (m, n), kk in zip(PAIRS, k):  # one of each pair at or below rest, the other above
            assert min(a[m] - rest[m], a[n] - rest[n]) <= 1e-15 and max(a[m], a[n]) > min(rest[m], rest[n])


def test_step_solves_the_three_angles_and_caches_them():
    p = MapPlanner(StubSim())
    for target in [(10.0, 0.0), (-20.0, 15.0), (20.0, -20.0)]:
        n = p.static_solves
        k, acts = p.step(target)
        g = MapPlanner.A @ np.tanh(1.5 * k) / 1.5
        assert np.allclose(np.degrees(g), [*target, 0.0], atol=0.05), (target, np.degrees(g))
        assert acts == p.increments_to_activations(k)
        again = p.static_solves
        assert np.array_equal(p.step(target)[0], k) and p.static_solves == again  # cached
        assert again - n <= 10
    assert p.step((0.0, 0.0))[1] == p.sim.rest_activations


def test_a_target_past_an_activation_bound_is_out_of_range_with_the_reach():
    p = MapPlanner(StubSim())
    # the LR's reach on the map: k = 1 - rest, yaw = 2.9 tanh(1.5 k) / 1.5 rad (~88 deg) at most; ask 100
    with pytest.raises(OutOfRange, match="needs the LR beyond activation 1") as e:
        p.step((100.0, 0.0))
    assert e.value.horizontal is True and 60.0 < e.value.reach_deg < 100.0
    assert len(e.value.reach_yaw_pitch_deg) == 2
    with pytest.raises(ValueError, match=r"\(yaw, pitch\)"):
        p.step((1.0, 2.0, 3.0))


def test_every_pair_pulses_in_proportion_to_its_step_change_with_one_pulse():
    p = ListingPlanner(StubSim(), search=False)
    steps = {(0.0, 0.0): np.zeros(3), (-10.0, -10.0): np.array([-0.07, 0.05, -0.01])}
    p.step = lambda t: (steps[tuple(t)].copy(), p.increments_to_activations(steps[tuple(t)]))
    prof = p.plan_shift((0.0, 0.0), (-10.0, -10.0), t0=0.01)
    assert isinstance(prof, ActivationProfile) and set(prof.segments) == set(SIX)
    k1 = steps[(-10.0, -10.0)]
    step = p.increments_to_activations(k1)
    extra = p.burst_activation(np.hypot(10, 10), 0.0)
    segs = prof.segments
    assert all(isinstance(s, PulseStep) for s in segs.values())
    assert len({s.t1 for s in segs.values()}) == 1 and len({s.t0 for s in segs.values()}) == 1
    # the pulse is the step change's pattern of increments, the largest scaled to the 1-D burst
    rest = p.sim.rest_activations
    assert segs["MR"].pulse == pytest.approx(step["MR"] + extra) and segs["LR"].pulse == 0.0
    assert segs["SR"].pulse == pytest.approx(step["SR"] + extra * 0.05 / 0.07) and segs["IR"].pulse == 0.0
    # the obliques change by 1/7 of the largest: a pulse of 1/7 the burst, not a step at the onset
    k_t = 0.01 + extra / 7
    assert segs["IO"].pulse == pytest.approx(rest["IO"] + k_t) and segs["SO"].pulse == pytest.approx(
        max(0.0, rest["SO"] - k_t))
    assert prof.info["bursts"]["SO/IO"]["agonist"] == "IO" and prof.info["aim_deg"] == 0.0
    t = prof.end + 1e-3
    assert prof(t) == pytest.approx(step, abs=1e-4) and prof(0.0) == pytest.approx(p.sim.rest_activations)
    with pytest.raises(ValueError, match="same gaze"):
        p.plan_shift((1.0, 1.0), (1.0, 1.0))


class PlantSim(StubSim):
    """A first-order eye for the pulse search: (yaw, pitch, torsion) relaxes with TAU toward
    the coupled map (MapPlanner.A) of each pair's reciprocal part of the activations, plus a yaw
    pull of the vertical recti's co-activation: in a downward pulse the IR bursts while the SR
    is silenced, and the pair's sum, zero in every reciprocal step, pulls the eye sideways
    (the coupling the 3-D planner's vertical saccade shows). Statics are the map's, dynamics
    are not straight."""
    TAU = 0.06
    CROSS = -0.06  # rad of yaw per unit of SR + IR co-activation

    class State:
        def __init__(self, theta, t):
            self.theta, self.t = theta.copy(), t
            self.bodies = [self]

        @property
        def R(self):
            yaw, pitch, tors = self.theta
            return fick_matrix(yaw, pitch, listing_fick_roll(yaw, pitch) + tors)

        def copy(self):
            return PlantSim.State(self.theta, self.t)

    def __init__(self):
        super().__init__()
        self.rest_state = self.State(np.zeros(3), 0.0)
        self.reset()

    @property
    def t(self):
        return self.state.t

    def reset(self):
        self.state, self.acts = self.rest_state.copy(), dict(self.rest_activations)

    def snapshot(self):
        return self.state.copy(), dict(self.acts)

    def restore(self, snap):
        self.state, self.acts = snap[0].copy(), dict(snap[1])

    def set_activations(self, a):
        self.acts.update(a)

    def step(self):
        rest, a = self.rest_activations, self.acts
        k = np.array([((a[m] - rest[m]) - (a[n] - rest[n])) / 2 for m, n in PAIRS])
        co_vertical = (a["SR"] - rest["SR"]) + (a["IR"] - rest["IR"])
        goal = MapPlanner.A @ np.tanh(1.5 * k) / 1.5 + np.array([self.CROSS * co_vertical, 0.0, 0.0])
        s = self.state
        self.state = self.State(s.theta + (goal - s.theta) * (1.0 - np.exp(-self.dt / self.TAU)), s.t + self.dt)


def landing(sim, prof, t_end=0.15):
    """Where the eye stops under `prof` from rest (speed below STOP_FRACTION of its peak), deg."""
    sim.reset()
    g = [np.zeros(2)]
    while sim.t < t_end:
        sim.set_activations(prof(sim.t))
        sim.step()
        g.append(np.degrees(fick_angles(sim.state.R)[:2]))
    g = np.array(g)
    speed = np.linalg.norm(np.diff(g, axis=0), axis=1)  # speed[i]: the step to g[i + 1]
    peak = int(speed.argmax())
    return g[1 + next(i for i in range(peak, len(speed)) if speed[i] < STOP_FRACTION * speed[peak])]


def test_the_pulse_search_lands_a_vertical_saccade_on_both_components():
    """Down 15 deg on the plant whose vertical burst pulls the eye sideways: the landing's cross
    component is zeroed by turning the pulse, its along component by the pulse's length with
    the 1-D planner's secant, within the planner's 0.25 deg in a few landings."""
    sim = PlantSim()
    p = MapPlanner(sim, slide_tau=0.01)  # a slide as fast as this plant (the eye's creeps for ~0.2 s)
    prof = p.plan_shift((0.0, 0.0), (0.0, 15.0))
    search = prof.info["search"]
    first = search["trials"][0]  # the bracket's long pulse, not turned: off across the movement
    assert abs(first[1]) > 0.5, search["trials"]
    assert search["converged"] and len(search["trials"]) <= 4, search["trials"]
    assert first[3] == 0.0 and prof.info["aim_deg"] == search["aim_deg"] != 0.0
    # the plan, run again from rest, lands where the search says, within 0.25 deg of the target
    g = landing(sim, prof)
    assert np.allclose(g - [0.0, 15.0], search["landing_error_deg"], atol=1e-9)
    assert np.hypot(*(g - [0.0, 15.0])) <= 0.25, g


# ------------------------------------------------------------------ generator (stand-ins)
class FakeSim6:
    built = []

    def __init__(self, model, parameter_set, eye, backend=None, rom=None, progress=None, activation_dynamics=None):
        self.activation_dynamics = activation_dynamics
        six = model.endswith("6")
        self.muscles = list(SIX if six else SIX[:4])
        self.rest_activations = {m: REST6[m] for m in self.muscles}
        self.eye = eye
        FakeSim6.built.append(model)


class FakeListingPlanner(ListingPlanner):
    """The 3-D planner's interface on stand-in steps: k proportional to the target."""
    def __init__(self, sim, **settings):
        super().__init__(sim, search=False)
        self.shifts = []

    def step(self, target_deg):
        k = np.array([target_deg[0], -target_deg[1], 0.2 * target_deg[1]]) * 3e-3
        return k, self.increments_to_activations(k)

    def plan_shift(self, start_deg, target_deg, t0=0.0):
        self.shifts.append((tuple(start_deg), tuple(target_deg), t0))
        return super().plan_shift(start_deg, target_deg, t0)


@pytest.fixture
def generator6(monkeypatch):
    pytest.importorskip("rclpy")
    from eye_orbit_ros import saccade_generator as sg
    from test_saccade_generator import DOMAIN, FakePlanner, generators
    monkeypatch.setattr(sg, "Simulation", FakeSim6)
    monkeypatch.setattr(sg, "SaccadePlanner", FakePlanner)
    monkeypatch.setattr(sg, "ListingPlanner", FakeListingPlanner)
    with generators(sg, DOMAIN + 2) as make:
        yield make


@pytest.mark.ros
def test_six_muscle_generator_plans_yaw_pitch_targets_in_3d(generator6):
    from test_saccade_generator import joint_state, target, tick, wait_planned
    g = generator6(model="coarse6", gaze_targets_deg=[-10.0, -10.0, 0.0, 0.0], start_delay=0.01, interval=0.5)
    (eye,) = g.eyes
    assert isinstance(eye.planner, FakeListingPlanner)
    assert eye.planner.shifts == [((0.0, 0.0), (-10.0, -10.0), 0.01), ((-10.0, -10.0), (0.0, 0.0), 0.51)]
    seq = eye.sequence
    k = np.array([-10.0, 10.0, -2.0]) * 3e-3
    assert seq(0.45) == pytest.approx(eye.planner.increments_to_activations(k), abs=1e-4)  # holds the step
    assert seq(1.0) == pytest.approx(REST6, abs=1e-4)  # back at primary
    # a live target: one 3-D plan from the measured position, all six muscles
    g2 = generator6(model="coarse6", mode="live")
    (e2,) = g2.eyes
    g2._on_joint_states(e2, joint_state(0.0, 0.0, 0.0))
    tick(g2, 0.0)
    g2._on_target(target(6.0, -4.0))
    wait_planned(g2)
    assert e2.planner.shifts == [((0.0, 0.0), (6.0, -4.0), 0.0)]
    for i in range(1, 12):
        tick(g2, 0.001 * i)
    a = dict(zip(SIX, e2.pub.data[-1]))  # in the pulse: LR and SR burst, MR and IR silent
    assert a["LR"] > REST6["LR"] and a["MR"] == 0.0 and a["SR"] > REST6["SR"] and a["IR"] == 0.0


@pytest.mark.ros
def test_four_recti_generator_takes_pairs_and_still_yaw_only_lists(generator6):
    g = generator6(model="coarse", gaze_targets_deg=[6.0, -4.0])
    (eye,) = g.eyes
    assert eye.planner.calls == [(6.0, "left", 0.0), (4.0, "up", 0.0)]  # the two axes superposed
    g = generator6(model="coarse", targets_deg=[-10.0, 0.0])
    assert g.eyes[0].planner.calls == [(10.0, "right", 0.0), (10.0, "left", -10.0)]
    with pytest.raises(ValueError, match="odd number"):
        generator6(model="coarse", gaze_targets_deg=[6.0, -4.0, 1.0])


# ------------------------------------------------------------------ FE (slow)
@pytest.mark.slow
def test_coarse6_static_step_is_on_listings_plane():
    """One grid point of the coarse six-muscle FE model (10 up, 10 toward the nose of the left
    eye): the step holds the gaze to the planner's tolerance (0.05 deg) with Listing's torsion
    (issue 13: <= 1 deg), by reciprocal increments from rest."""
    from eye_orbit_core.simulation import Simulation
    sim = Simulation("coarse6", "calibrated", backend="fe")
    p = ListingPlanner(sim)
    k, acts = p.step((-10.0, -10.0))
    s = p.static_of((-10.0, -10.0))
    yaw, pitch, tors = np.degrees(p.angles(s))
    assert abs(yaw + 10.0) <= 0.05 and abs(pitch + 10.0) <= 0.05 and abs(tors) <= 0.05, (yaw, pitch, tors)
    rest = sim.rest_activations
    assert acts["MR"] > rest["MR"] and acts["SR"] > rest["SR"]  # gaze right (left eye) and up
    for m, n in PAIRS:
        assert min(acts[m] - rest[m], acts[n] - rest[n]) <= 1e-12  # no co-contraction beyond rest
    assert p.static_solves <= 3 + 6


@pytest.mark.slow
def test_a_small_3d_saccade_whose_shortest_pulse_overshoots_gets_a_lower_burst():
    """5 deg up on the shipped six-muscle reduced model: the shortest pulse with the law's burst
    lands about 2.6 deg past the target, so the burst is searched (as in 1-D); the plan lands
    within the search's tolerance on both components."""
    from eye_orbit_core.simulation import Simulation
    p = ListingPlanner(Simulation("coarse6", "calibrated", backend="rom"))
    prof = p.plan_shift((0.0, 0.0), (0.0, -5.0))
    search = prof.info["search"]
    assert dict(search["burst_trials"])[1.0] > 1.0, search  # the full burst overshoots (up: -pitch)
    assert 0.0 < prof.info["burst_fraction"] < 1.0
    assert search["converged"] and np.hypot(*search["landing_error_deg"]) <= p.landing_tolerance_deg, search


@pytest.mark.slow
def test_the_second_landing_is_aimed_by_the_coast_measured_at_the_probes_end():
    """(14, 14) deg on the shipped six-muscle reduced model: the probe's end lands past the
    target; how far the eye coasts on after it, measured there, aims the second landing (the
    main-sequence rule's 39 ms pulse, the former second landing, left the search creeping up
    the pulse one step a landing after the aim turned, 0.48 deg off after six landings). The
    search now lands within its 0.25 deg in fewer than six landings."""
    from eye_orbit_core.simulation import Simulation
    p = ListingPlanner(Simulation("coarse6", "calibrated", backend="rom"))
    prof = p.plan_shift((0.0, 0.0), (14.0, 14.0))
    search = prof.info["search"]
    u = np.array([1.0, 1.0]) / np.sqrt(2.0)
    first, second = search["trials"][:2]
    assert first[0] > second[0] and float(np.dot(first[1:3], u)) > 1.0, search  # the probe's end: long, past
    assert search["converged"] and len(search["trials"]) < p.max_trials, search
    assert np.hypot(*search["landing_error_deg"]) <= p.landing_tolerance_deg


@pytest.mark.slow
def test_a_bracket_end_landed_at_an_earlier_aim_leaves_the_bracket_on_the_fe():
    """(14, 14) deg on the six-muscle FE eye: after the aim turned, the pulse bracket closed
    between 47 ms (landed at the last aim, short) and 48 ms (landed at an earlier aim, long),
    and the search stopped 0.35 deg off. An end landed at another aim now leaves the bracket
    and the secant: the search lands within its tolerance."""
    from eye_orbit_core.simulation import Simulation
    p = ListingPlanner(Simulation("coarse6", "calibrated"))
    prof = p.plan_shift((0.0, 0.0), (14.0, 14.0))
    search = prof.info["search"]
    aims = [t[3] for t in search["trials"]]
    assert len(set(aims)) >= 3, search["trials"]  # the pulse was turned twice
    assert search["converged"] and np.hypot(*search["landing_error_deg"]) <= p.landing_tolerance_deg, search


@pytest.mark.ros
def test_the_generator_plans_the_drive_for_a_node_with_activation_dynamics(generator6):
    """activation_dynamics true: the planning simulation filters the commands as the node does."""
    assert generator6(model="coarse", targets_deg=[-10.0]).eyes[0].sim.activation_dynamics is None
    assert generator6(model="coarse", targets_deg=[-10.0], activation_dynamics=True).eyes[0].sim.activation_dynamics


def test_the_six_muscle_planner_refuses_a_plan_without_landings():
    """landings 0 (a pulse aimed by the probe alone) is the four-recti planner's: the 2-D search
    needs a landing, and says so instead of planning nothing."""
    from eye_orbit_core.simulation import Simulation
    with pytest.raises(ValueError, match="landings 0"):
        ListingPlanner(Simulation("coarse6", "calibrated", backend="rom"), landings=0)
