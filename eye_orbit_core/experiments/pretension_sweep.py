"""Pretension sweep (paper Figs 10-11): the same horizontal saccade with the vertical recti
(SR, IR) pretensioned to 80 and to 100 mN. The paper reports that the vertical displacement
grows with the vertical pretension while the horizontal motion is unchanged.

Each case has its own resting equilibrium (equilibrium.solve finds the activations for its
pretension); the horizontal muscles then follow the same activation profile (the baseline
case's), the vertical recti hold their own resting activations.
"""
import copy
import time

import numpy as np

from ..saccade import ActivationProfile, PulseStep
from ..simulation import Simulation
from . import MAX_CUTS, case_progress
from . import saccade as saccade_exp

CASES_N = (0.080, 0.100)
VERTICAL = ("SR", "IR")


def run(model="coarse", parameter_set="calibrated", amplitude_deg=14.0, direction=None, progress=None,
        cases=CASES_N, profile=None):
    """profile: the horizontal muscles' activation profile (default: the first case's own);
    progress(x, cases): x cases done, fractional within a case (its rest, planning and steps)."""
    from .. import config as config_mod
    t0 = time.perf_counter()
    base_cfg = config_mod.load(parameter_set)
    out, series_by_case, until = [], {}, None
    for i, tension in enumerate(cases):
        cfg = copy.deepcopy(base_cfg)
        for m in VERTICAL:
            cfg["muscle"]["pretension"][m] = tension
        sub = case_progress(progress, i, len(cases))
        sim = Simulation(model, cfg, max_cuts=MAX_CUTS, progress=sub)
        if profile is None:
            profile = saccade_exp.profile_for(sim, amplitude_deg, direction, progress=sub)
        # the horizontal muscles' profile, this case's own resting vertical activations
        segs = dict(profile.segments)
        for m in VERTICAL:
            segs[m] = PulseStep(sim.rest_activations[m])
        prof = ActivationProfile(segs, dict(profile.info, vertical_pretension_N=tension))
        # a case that stopped early (saccade.run) sets how far the later ones need to run
        res, series = saccade_exp.run(sim, amplitude_deg, direction, profile=prof, until=until, progress=sub)
        if res["stopped"]:
            until = res["t_end_s"] if until is None else min(until, res["t_end_s"])
        entry = {"vertical_pretension_N": tension, "rest_activations": sim.rest_activations,
                 "amplitude_deg": res["amplitude_deg"], "peak_velocity_deg_s": res["peak_velocity_deg_s"],
                 "duration_ms": res["duration_ms"], "complete": res["complete"], "stopped": res["stopped"],
                 "t_end_s": res["t_end_s"]}
        out.append(entry)
        series_by_case[tension] = series
        if progress:
            progress(i + 1, len(cases))
    # displacements at the same time in every case: the end, or where the earliest stopped run ended
    n = min(len(s["t"]) for s in series_by_case.values())
    for entry, series in zip(out, series_by_case.values()):
        deg = np.degrees(series["fick"][:n])
        entry.update({"horizontal_displacement_deg": float(deg[-1, 0] - deg[0, 0]),
                      "vertical_displacement_deg": float(deg[-1, 1] - deg[0, 1]),
                      "max_abs_vertical_deg": float(np.abs(deg[:, 1] - deg[0, 1]).max()),
                      "compared_at_s": float(series["t"][n - 1])})
    lo, hi = out[0], out[-1]
    summary = {
        "cases": out,
        "vertical_displacement_grows": bool(abs(hi["vertical_displacement_deg"]) > abs(lo["vertical_displacement_deg"])),
        "horizontal_change_deg": float(hi["horizontal_displacement_deg"] - lo["horizontal_displacement_deg"]),
        "complete": all(c["complete"] for c in out),
        "wall_time_s": time.perf_counter() - t0,
    }
    return summary, series_by_case
