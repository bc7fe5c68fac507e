"""Main sequence: planned saccades of several sizes, horizontal and vertical, measured as the
oculomotor literature measures them and compared with human data (docs/validation.md):

* duration D = 2.2 ms/deg x A + 21 ms (Carpenter 1988), within report.DURATION_TOLERANCE;
* peak velocity inside the band read from Bahill et al. 1975 / Baloh et al. 1975
  (report.peak_velocity_band);
* landing within 1 deg of the target, without ringing (no second movement after the saccade);
* post-saccadic drift at most 0.3 deg over the 300 ms after the offset (movements.drift).
"""
import hashlib
import json
import time

from .. import movements
from ..saccade import OutOfRange, SaccadePlanner, main_sequence_duration
from . import case_progress
from . import saccade as saccade_exp
from .report import DURATION_TOLERANCE, peak_velocity_band

AMPLITUDES_DEG = (5.0, 10.0, 14.0, 20.0, 30.0)
MAX_DRIFT_DEG = 0.3  # over movements.DRIFT_WINDOW_S after the offset (issue 15)


def assess(requested_deg, result):
    """Targets of one saccade: the dict of checks and the numbers they compare (the references
    at the measured amplitude, as report.py judges the saccade experiment)."""
    amp = result["amplitude_deg"]
    d_ref = main_sequence_duration(amp) * 1e3
    lo, hi = peak_velocity_band(amp)
    dur = result["duration_ms"]
    secondary = [m for m in result["movements"] if m["amplitude_deg"] > 0.5][1:]
    return {
        "duration_reference_ms": d_ref,
        "velocity_band_deg_s": [lo, hi],
        "lands_within_1deg": bool(abs(amp - requested_deg) <= 1.0),
        "duration_ok": bool(dur is not None and abs(dur - d_ref) <= DURATION_TOLERANCE * d_ref),
        "peak_velocity_ok": bool(lo <= result["peak_velocity_deg_s"] <= hi),
        "no_ringing": bool(not secondary and result["overshoot_deg"] <= 1.0),
        # judged only over the whole window: a run that ends sooner has not shown the hold
        "drift_ok": bool(result.get("post_saccadic_drift_deg") is not None
                         and result["drift_window_s"] >= movements.DRIFT_WINDOW_S - 1e-9
                         and result["post_saccadic_drift_deg"] <= MAX_DRIFT_DEG),
    }


def case(sim, direction, amplitude, progress=None):
    """One saccade from rest, planned by a fresh planner, measured and judged: (entry, series;
    None when out of range). A fresh planner (its step cache and static walks start anew), and
    the simulation reset by the planner and the run: a case's result depends on nothing run
    before it, so neither on the order of the cases nor on the worker that ran it."""
    entry = {"direction": direction, "requested_amplitude_deg": float(amplitude)}
    planner = SaccadePlanner(sim)
    planner.progress = progress
    try:
        res, series = saccade_exp.run(sim, amplitude, direction, planner=planner, progress=progress)
    except OutOfRange as e:
        entry["error"] = str(e)
        return entry, None
    stop = res.get("stopped")
    if stop:  # measured, but not judged: the saccade did not run to its end
        entry["error"] = f"stopped at t = {stop['t_s'] * 1e3:.0f} ms: {stop['reason']}"
    entry.update({k: res[k] for k in ("amplitude_deg", "duration_ms", "peak_velocity_deg_s",
                                      "overshoot_deg", "final_gaze_deg")})
    entry["post_saccadic_drift_deg"] = res.get("post_saccadic_drift_deg")
    main = max(res["movements"], key=lambda m: m["amplitude_deg"]) if res["movements"] else {}
    entry["acceleration_fraction"] = main.get("acceleration_fraction")
    ag = res["profile"]["info"]["agonist"]
    entry["agonist"] = ag
    entry["peak_agonist_force_N"] = res["peak_force_N"][ag]
    entry["pulse_activation"] = res["profile"]["info"]["pulse_activation"]
    entry["pulse_s"] = res["profile"]["info"]["pulse_s"]
    entry["search_converged"] = res["profile"]["info"].get("search", {}).get("converged")
    if not stop:
        entry.update(assess(amplitude, res))
    return entry, series


def run(sim, amplitudes=AMPLITUDES_DEG, directions=("right", "left", "up", "down"), progress=None,
        on_case=None):
    """The cases one after the other in this process; returns (summary, series by case).
    on_case(summary so far) is called after each case, so a long run that is stopped keeps
    the cases it finished; progress(x, cases): x cases done, fractional within a case (its
    planning and steps)."""
    t0 = time.perf_counter()
    cases, series_by_case = [], {}
    n = len(amplitudes) * len(directions)
    for d in directions:
        for A in amplitudes:
            entry, series = case(sim, d, A, case_progress(progress, len(cases), n))
            if series is not None:
                series_by_case[(d, A)] = series
            cases.append(entry)
            if progress:
                progress(len(cases), n)
            if on_case:
                on_case(_summary(cases, n, t0))
    return _summary(cases, n, t0), series_by_case


_SIMULATIONS = {}  # a worker's simulations, built once per spec


def case_task(spec, direction, amplitude):
    """case() as a Dask task: the Simulation(**spec) of this worker process (built on its first
    case), the entry (the series stay on the worker)."""
    from ..simulation import Simulation
    key = json.dumps(spec, sort_keys=True)
    if key not in _SIMULATIONS:
        _SIMULATIONS[key] = Simulation(**spec)
    return case(_SIMULATIONS[key], direction, amplitude)[0]


def run_tasks(spec, version, amplitudes, directions, store, cluster, progress=None, on_case=None):
    """The cases as Dask tasks (tasks.run_cases: each finished case is stored in `store` as it
    arrives, so a killed run resumes; a case stored by an earlier run of the same `version`, a
    JSON-able value naming everything else a result depends on: the model's hash, the reduced
    model's file hash, the code's commit, is read, not run). cluster: a tasks.Cluster, connected
    only if a case is missing. Returns the summary, its cases in the order asked for; on_case
    and progress(cases done, cases) as for run()."""
    from .. import tasks
    t0 = time.perf_counter()
    keyed = {}
    for d in directions:
        for A in amplitudes:
            h = hashlib.sha256(json.dumps([spec, version, d, A], sort_keys=True).encode()).hexdigest()[:12]
            keyed[f"{d}-{A:g}-{h}"] = {"spec": spec, "direction": d, "amplitude": float(A)}
    n = len(keyed)
    missing = [k for k in keyed if not tasks.is_stored(store, k)]

    reported = [None]

    def done(k, total):
        if on_case and k != reported[0]:  # a case finished (progress is also called as a heartbeat)
            reported[0] = k
            finished = [tasks.load_case(store, key) for key in keyed]
            on_case(_summary([c for c in finished if c is not None], n, t0))
        if progress:
            progress(k, total)
    res = tasks.run_cases(case_task, keyed, store, client=cluster.client() if missing else None, progress=done)
    return _summary([res[k] for k in keyed], n, t0)


CHECKS = ("lands_within_1deg", "duration_ok", "peak_velocity_ok", "no_ringing", "drift_ok")


def _summary(cases, n, t0):
    return {"cases": list(cases), "complete": len(cases) == n,
            "all_met": {c: bool(all(x.get(c, False) for x in cases)) for c in CHECKS},
            "duration_tolerance": DURATION_TOLERANCE,
            "wall_time_s": time.perf_counter() - t0}
