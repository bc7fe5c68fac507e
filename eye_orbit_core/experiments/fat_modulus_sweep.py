"""Fat modulus sweep (paper Table 3, Figs 8-9): the same saccade with the intraconal fat's
Young's modulus at 200, 300 and 400 Pa. The paper finds the gaze changes by ~1e-4 rad while
the fat itself rotates measurably differently.

Every case runs the baseline case's activation profile (the middle modulus) from its own
resting equilibrium; reported per case: the largest gaze difference to the baseline over the
trajectory (rad, rotation angle between the two line-of-sight vectors at equal times) and the
rotation of the followed fat points (fat_deformation) at the end, and its difference.
"""
import copy
import time

import numpy as np

from .. import movements
from ..simulation import Simulation
from . import fat_deformation
from . import MAX_CUTS, case_progress
from . import saccade as saccade_exp

MODULI_PA = (200.0, 300.0, 400.0)


def run(model="coarse", parameter_set="calibrated", amplitude_deg=14.0, direction=None, progress=None,
        moduli=MODULI_PA, baseline=300.0, profile=None):
    """profile: the activation profile every case runs (default: the baseline case's own);
    progress(x, cases): x cases done, fractional within a case (its rest, planning and steps)."""
    from .. import config as config_mod
    t0 = time.perf_counter()
    base_cfg = config_mod.load(parameter_set)
    order = [baseline] + [E for E in moduli if E != baseline]
    runs, until = {}, None
    for i, E in enumerate(order):
        cfg = copy.deepcopy(base_cfg)
        cfg["fat"]["intraconal"]["E"] = float(E)
        sub = case_progress(progress, i, len(order))
        sim = Simulation(model, cfg, max_cuts=MAX_CUTS, progress=sub)
        if profile is None:
            profile = saccade_exp.profile_for(sim, amplitude_deg, direction, progress=sub)
        # a case that stopped early (saccade.run) sets how far the later ones need to run
        res, series = saccade_exp.run(sim, amplitude_deg, direction, profile=profile, until=until, progress=sub)
        if res["stopped"]:
            until = res["t_end_s"] if until is None else min(until, res["t_end_s"])
        pts = fat_deformation.fat_points(sim)
        rot = {band: fat_deformation.rotation_angles(sim, sim.state, nodes)[0] for band, (nodes, _) in pts.items()}
        runs[E] = {"result": res, "series": series, "fat_rotation_rad": rot}
        if progress:
            progress(i + 1, len(order))
    ref = runs[baseline]
    cases = []
    for E in moduli:
        r = runs[E]
        n = min(len(r["series"]["t"]), len(ref["series"]["t"]))
        dgaze = movements.angle_between(r["series"]["line_of_sight"][:n], ref["series"]["line_of_sight"][:n])
        # fat rotations are taken where each run ended: comparable only at the same time
        same_end = r["result"]["t_end_s"] == ref["result"]["t_end_s"]
        cases.append({
            "complete": r["result"]["complete"], "stopped": r["result"]["stopped"],
            "t_end_s": r["result"]["t_end_s"], "compared_until_s": float(ref["series"]["t"][n - 1]),
            "intraconal_E_Pa": E,
            "amplitude_deg": r["result"]["amplitude_deg"],
            "peak_velocity_deg_s": r["result"]["peak_velocity_deg_s"],
            "final_gaze_deg": r["result"]["final_gaze_deg"],
            "gaze_difference_max_rad": float(dgaze.max()),
            "fat_rotation_rad": {b: float(np.mean(v)) for b, v in r["fat_rotation_rad"].items()},
            "fat_rotation_difference_rad": {b: float(np.mean(v - ref["fat_rotation_rad"][b])) if same_end else None
                                            for b, v in r["fat_rotation_rad"].items()},
        })
    return {"baseline_E_Pa": baseline, "cases": cases, "complete": all(c["complete"] for c in cases),
            "wall_time_s": time.perf_counter() - t0}, runs
