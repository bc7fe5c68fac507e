"""The saccade experiment: a gaze shift driven by an activation profile, measured as the
oculomotor literature measures saccades (movements.py).

seed set: the paper's MR ramp, w_a 0.1129 -> 0.5 in 20 ms, the other recti at rest. Taken
literally it cannot start from the pretensioned rest: 80 mN needs w_a = 0.557 on the MR with the
seed constants (physics.md 3.1), so the literal ramp begins with a drop of w_a from 0.557 to 0.1129
in one step, which inverts elements of the seed's 17.92 Pa muscles. The experiment therefore
runs the paper's increment (+0.3871 in 20 ms) from the MR's resting w_a; `literal=True` runs the
printed numbers;
calibrated set: the planner's pulse-step with antagonist inhibition (saccade.py).
"""
import copy
import time

import numpy as np

from .. import movements
from ..integrators import ConvergenceError
from ..saccade import ActivationProfile, SaccadePlanner, paper_ramp

SETTLE = 0.080  # s simulated after the profile stops changing
LEAD = 0.005    # s at rest before the saccade starts


def simulate(sim, profile, t_end, progress=None):
    """Step `sim` from its current state to t_end under `profile`; returns the time series
    (every step): t, fick (N, 3) rad, line_of_sight (N, 3), tension {m: (N,)}, activation
    {m: (N,)}, iterations, wall time, and `stopped`: None, or {t_s, reason} when a step could
    not be solved (the series then ends at the last solved step: what ran is kept)."""
    rec = {"t": [], "fick": [], "line_of_sight": [], "tension": {m: [] for m in sim.muscles},
           "activation": {m: [] for m in sim.muscles}, "iterations": []}

    def sample(iterations):
        o = sim.outputs()
        rec["t"].append(sim.t)
        rec["fick"].append(o["fick"])
        rec["line_of_sight"].append(o["line_of_sight"])
        for m in sim.muscles:
            rec["tension"][m].append(o["muscle_tension"][m])
            rec["activation"][m].append(sim.activations[m])
        rec["iterations"].append(iterations)

    t0 = time.perf_counter()
    sim.set_activations(profile(sim.t))
    sample(0)
    n = int(round((t_end - sim.t) / sim.dt))
    stopped = None
    for k in range(n):
        sim.set_activations(profile(sim.t))  # zero-order hold over the step, as the node does
        try:
            r = sim.step()
        except ConvergenceError as e:
            stopped = {"t_s": float(sim.t), "reason": str(e)}
            break
        sample(r.iterations)
        if progress:
            progress(k + 1, n)
    out = {"t": np.array(rec["t"]), "fick": np.array(rec["fick"]), "line_of_sight": np.array(rec["line_of_sight"]),
           "tension": {m: np.array(v) for m, v in rec["tension"].items()},
           "activation": {m: np.array(v) for m, v in rec["activation"].items()},
           "iterations": np.array(rec["iterations"]), "wall_time_s": time.perf_counter() - t0,
           "stopped": stopped}
    return out


def _movements(series):
    """The movements of a series and the largest of them (None when there is none)."""
    moves = movements.detect(series["t"], series["line_of_sight"], forces=series["tension"])
    return moves, (max(moves, key=lambda mv: mv["amplitude_deg"]) if moves else None)


def _joined(first, more):
    """A series continued by `more`, whose first sample repeats the last of `first`."""
    out = {}
    for k, v in first.items():
        if isinstance(v, np.ndarray):
            out[k] = np.concatenate([v, more[k][1:]])
        elif isinstance(v, dict):
            out[k] = {m: np.concatenate([v[m], more[k][m][1:]]) for m in v}
    out["wall_time_s"] = first["wall_time_s"] + more["wall_time_s"]
    out["stopped"] = more["stopped"]
    return out


# plans made by the default planner in this process, keyed by what they depend on (the model's
# hash covers mesh, parameters and eye): `experiment all` plans the saccade once, and the sweeps'
# baseline cases (the default model) reuse it instead of repeating the search
_PLANS = {}


def profile_for(sim, amplitude_deg=14.0, direction=None, planner=None, literal=False, progress=None):
    """The experiment's activation profile for the simulation's parameter set; progress: the
    default planner's (SaccadePlanner), when it plans."""
    if sim.cfg["parameter_set"] == "seed":
        if literal:
            return paper_ramp(sim.rest_activations, t0=LEAD)
        a0 = sim.rest_activations["MR"]
        return paper_ramp(sim.rest_activations, start=a0, end=a0 + (0.5 - 0.1129), t0=LEAD)
    direction = direction or default_direction(sim.eye)
    if planner is not None:
        return planner.plan(amplitude_deg, direction, t0=LEAD)
    # a plan is the backend's: the reduced model (and which file) plans other pulses than the FE
    backend = getattr(sim, "backend", "fe")
    rom = sim.describe().get("rom_sha256") if backend == "rom" else None
    key = (sim.model_hash, backend, rom, sim.dt, sim.rho_inf, float(amplitude_deg), direction)
    if key not in _PLANS:
        _PLANS[key] = SaccadePlanner(sim, progress=progress).plan(amplitude_deg, direction, t0=LEAD).to_dict()
    return ActivationProfile.from_dict(copy.deepcopy(_PLANS[key]))


def default_direction(eye):
    """Toward the nose: the MR's action (right for the left eye)."""
    return "right" if eye == "left" else "left"


def run(sim, amplitude_deg=14.0, direction=None, progress=None, planner=None, profile=None, until=None,
        plan_progress=None):
    """Run one saccade from rest (with `profile`, or the one profile_for makes) to `until` (s;
    default: SETTLE after the profile ends); returns (result dict, time series). A run whose
    step could not be solved is measured over the part that ran: "complete" is then false and
    "stopped" says when and why. progress(k, n): after each of the n time steps;
    plan_progress(k): the default planner's, when it plans."""
    direction = direction or default_direction(sim.eye)
    t_plan = time.perf_counter()
    prof = profile or profile_for(sim, amplitude_deg, direction, planner, progress=plan_progress)
    t_plan = time.perf_counter() - t_plan
    sim.reset()
    t_end = prof.end + SETTLE if until is None else min(prof.end + SETTLE, float(until))
    series = simulate(sim, prof, t_end, progress)
    moves, main = _movements(series)
    hold_end = main["offset_s"] + movements.DRIFT_WINDOW_S if main else 0.0
    planned = prof.info.get("kind") == "pulse_step"
    if planned and until is None and series["stopped"] is None and hold_end > series["t"][-1] + 0.5 * sim.dt:
        # a planned saccade whose profile settles before its drift window ends (a small one):
        # the hold is run to the window's end (the paper's ramp is measured over what it runs)
        series = _joined(series, simulate(sim, prof, hold_end))
        moves, main = _movements(series)
    final = np.degrees(series["fick"][-1])
    yaw = np.degrees(series["fick"][:, 0]) if direction in ("left", "right") else np.degrees(series["fick"][:, 1])
    sgn = 1.0 if direction in ("left", "down") else -1.0
    excursion = sgn * yaw  # along the requested direction
    res = {
        "parameter_set": sim.parameter_set, "model": sim.model_name, "dt_s": sim.dt,
        "requested_amplitude_deg": amplitude_deg if prof.info.get("kind") != "paper_ramp" else None,
        "direction": direction, "profile": prof.to_dict(),
        "amplitude_deg": main["amplitude_deg"] if main else 0.0,
        "duration_ms": main["duration_ms"] if main else None,
        "peak_velocity_deg_s": main["peak_velocity_deg_s"] if main else 0.0,
        "peak_force_N": {m: float(v.max()) for m, v in series["tension"].items()},
        "final_gaze_deg": [float(v) for v in final],
        "overshoot_deg": float(excursion.max() - excursion[-1]),
        "movements": moves,
        "threshold": f"onset/offset at {movements.THRESHOLD:.0%} of peak line-of-sight speed",
        "planning_wall_time_s": t_plan,
        "simulation_wall_time_s": series["wall_time_s"],
        "steps": int(len(series["t"]) - 1),
        "t_end_s": float(series["t"][-1]),
        "complete": series["stopped"] is None,
        "stopped": series["stopped"],
        "newton_iterations_total": int(series["iterations"].sum()),
    }
    if main:
        res["peak_force_in_movement_N"] = main["peak_force_N"]
        res["post_saccadic_drift_deg"], res["drift_window_s"] = movements.drift(
            series["t"], series["line_of_sight"], main["offset_s"])
    return res, series
