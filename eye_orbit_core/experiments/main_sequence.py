"""Main sequence: planned saccades of several sizes, horizontal and vertical, measured as the
oculomotor literature measures them and compared with human data (docs/validation.md):

* duration D = 2.2 ms/deg x A + 21 ms (Carpenter 1988), within report.DURATION_TOLERANCE;
* peak velocity inside the band read from Bahill et al. 1975 / Baloh et al. 1975
  (report.peak_velocity_band);
* landing within 1 deg of the target, without ringing (no second movement after the saccade).
"""
import time

from ..saccade import OutOfRange, SaccadePlanner, main_sequence_duration
from . import case_progress
from . import saccade as saccade_exp
from .report import DURATION_TOLERANCE, peak_velocity_band

AMPLITUDES_DEG = (5.0, 10.0, 14.0, 20.0, 30.0)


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
    }


def run(sim, amplitudes=AMPLITUDES_DEG, directions=("right", "left", "up", "down"), progress=None,
        on_case=None):
    """One saccade from rest per (direction, amplitude); returns (summary, series by case).
    on_case(summary so far) is called after each case, so a long run that is stopped keeps
    the cases it finished; progress(x, cases): x cases done, fractional within a case (its
    planning and steps)."""
    t0 = time.perf_counter()
    planner = SaccadePlanner(sim)
    cases, series_by_case = [], {}
    n = len(amplitudes) * len(directions)
    for d in directions:
        for A in amplitudes:
            entry = {"direction": d, "requested_amplitude_deg": float(A)}
            sub = case_progress(progress, len(cases), n)
            planner.progress = sub
            try:
                res, series = saccade_exp.run(sim, A, d, planner=planner, progress=sub)
            except OutOfRange as e:
                entry["error"] = str(e)
            else:
                stop = res.get("stopped")
                if stop:  # measured, but not judged: the saccade did not run to its end
                    entry["error"] = f"stopped at t = {stop['t_s'] * 1e3:.0f} ms: {stop['reason']}"
                entry.update({k: res[k] for k in ("amplitude_deg", "duration_ms", "peak_velocity_deg_s",
                                                  "overshoot_deg", "final_gaze_deg")})
                ag = res["profile"]["info"]["agonist"]
                entry["agonist"] = ag
                entry["peak_agonist_force_N"] = res["peak_force_N"][ag]
                entry["pulse_activation"] = res["profile"]["info"]["pulse_activation"]
                entry["pulse_s"] = res["profile"]["info"]["pulse_s"]
                entry["search_converged"] = res["profile"]["info"].get("search", {}).get("converged")
                if not stop:
                    entry.update(assess(A, res))
                series_by_case[(d, A)] = series
            cases.append(entry)
            if progress:
                progress(len(cases), n)
            if on_case:
                on_case(_summary(cases, n, t0))
    return _summary(cases, n, t0), series_by_case


CHECKS = ("lands_within_1deg", "duration_ok", "peak_velocity_ok", "no_ringing")


def _summary(cases, n, t0):
    return {"cases": list(cases), "complete": len(cases) == n,
            "all_met": {c: bool(all(x.get(c, False) for x in cases)) for c in CHECKS},
            "duration_tolerance": DURATION_TOLERANCE,
            "wall_time_s": time.perf_counter() - t0}
