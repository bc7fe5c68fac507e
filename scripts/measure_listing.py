"""Listing's law on the six-muscle eye with the 3-D planner (eye_orbit_core/planner3d.py;
docs/obliques.md, "3-D planner and Listing's law"): static steps on a grid of gaze points (the
torsional component of the rotation vector from primary, the reach) and saccades from primary
(landing error on both components, torsion transient and final, the obliques' peak tensions).
Prints the figures and writes them to a JSON file.

    PYTHONPATH=. .venv/bin/python scripts/measure_listing.py --out listing.json
    PYTHONPATH=. .venv/bin/python scripts/measure_listing.py --parts saccades --out sacc.json
    # plans of the reduced model run on the FE (the FE's landing against the plan's search)
    PYTHONPATH=. .venv/bin/python scripts/measure_listing.py --parts saccades --plan-backend rom --out replay.json
"""
import argparse
import json
import time

import numpy as np

from eye_orbit_core.listing import listing_fick_roll, torsion
from eye_orbit_core.planner3d import ListingPlanner
from eye_orbit_core.saccade import OutOfRange
from eye_orbit_core.simulation import Simulation

GRID = "0:-20,20:-20,20:0,20:20,0:20,-20:20,-20:0,-20:-20,0:0"   # a walk round the +-20 deg square
REACH = "30:0,-30:0,0:25,0:-25"                                      # the static reach
SACCADES = "0:0>0:15,0:0>-10:-10"                                   # 15 deg down; 10 up and 10 nasal (left eye)


def points(text):
    return [tuple(float(v) for v in p.split(":")) for p in text.split(",") if p]


def static_point(planner, target):
    sim = planner.sim
    t0, n0 = time.perf_counter(), planner.static_solves
    try:
        k, acts = planner.step(target)
    except OutOfRange as e:
        return {"target_deg": list(target), "out_of_range": str(e), "reach_deg": e.reach_deg,
                "reach_yaw_pitch_deg": getattr(e, "reach_yaw_pitch_deg", None),
                "static_solves": planner.static_solves - n0, "wall_s": time.perf_counter() - t0}
    s = planner.static_of(target)
    yaw, pitch, tors = np.degrees(planner.angles(s))
    fick = np.degrees(sim.model.gaze(s)["fick_rad"])
    return {"target_deg": list(target), "yaw_deg": yaw, "pitch_deg": pitch, "listing_torsion_deg": tors,
            "fick_roll_deg": fick[2],
            "listing_fick_roll_deg": float(np.degrees(listing_fick_roll(*np.radians(target)))),
            "k": k.tolist(), "activations": acts,
            "tension_mN": {m: v * 1e3 for m, v in sim.model.muscle_tensions(s, acts).items()},
            "static_solves": planner.static_solves - n0, "wall_s": time.perf_counter() - t0}


def saccade(planner, start, target, after=0.2, replay=None):
    """Plan (with the pulse search) and run the planned profile from the held start for the
    pulse and `after` s; the landing is where the eye stops (speed below the planner's
    STOP_FRACTION of the peak, as the search measures it). replay: a planner on another
    Simulation (e.g. the FE) that runs the plan instead (from its own held start)."""
    from eye_orbit_core.saccade import STOP_FRACTION
    t0, n0 = time.perf_counter(), planner.solves
    prof = planner.plan_shift(start, target)
    plan_s, plan_solves = time.perf_counter() - t0, planner.solves - n0
    replay = replay or planner
    sim = replay.sim
    replay._start_at(start)
    rows = []
    t_end = prof.info["pulse_s"] + after
    while sim.t < t_end - 1e-12:
        sim.set_activations(prof(sim.t))
        sim.step()
        o = sim.outputs()
        R = sim.state.bodies[0].R
        rows.append([sim.t, *np.degrees(o["fick"][:2]), np.degrees(torsion(R)),
                     *(o["muscle_tension"][m] * 1e3 for m in sim.muscles)])
    sim.reset()
    a = np.array(rows)
    g = a[:, 1:3]
    speed = np.r_[np.linalg.norm(g[0] - np.array(start)), np.linalg.norm(np.diff(g, axis=0), axis=1)] / sim.dt
    peak = speed.max()
    i_peak = int(speed.argmax())
    stop = next((i for i in range(i_peak, len(speed)) if speed[i] < STOP_FRACTION * peak), len(speed) - 1)
    tens = {m: a[:, 4 + j] for j, m in enumerate(sim.muscles)}
    return {"start_deg": list(start), "target_deg": list(target), "pulse_s": prof.info["pulse_s"],
            "aim_deg": prof.info["aim_deg"], "bursts": prof.info["bursts"], "search": prof.info.get("search"),
            "planned_on": planner.sim.backend, "run_on": sim.backend,
            "plan_wall_s": plan_s, "plan_fe_solves": plan_solves,
            "peak_speed_deg_s": float(peak), "offset_s": float(a[stop, 0]),
            "landing_deg": g[stop].tolist(), "landing_error_deg": (g[stop] - np.array(target)).tolist(),
            "final_deg": g[-1].tolist(), "final_error_deg": (g[-1] - np.array(target)).tolist(),
            "torsion_peak_abs_deg": float(np.abs(a[:, 3]).max()),
            "torsion_peak_t_s": float(a[np.abs(a[:, 3]).argmax(), 0]),
            "torsion_at_landing_deg": float(a[stop, 3]), "torsion_final_deg": float(a[-1, 3]),
            "t_final_s": float(a[-1, 0]),
            "peak_tension_mN": {m: float(v.max()) for m, v in tens.items()},
            "min_tension_mN": {m: float(v.min()) for m, v in tens.items()},
            "start_tension_mN": {m: float(v[0]) for m, v in tens.items()},
            "final_tension_mN": {m: float(v[-1]) for m, v in tens.items()},
            "trace": {"columns": ["t", "yaw", "pitch", "torsion"] + [f"T_{m}_mN" for m in sim.muscles],
                      "rows": a.round(5).tolist()}}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="coarse6")
    ap.add_argument("--parameter-set", default="calibrated")
    ap.add_argument("--backend", default="fe")
    ap.add_argument("--plan-backend", default=None,
                    help="plan the saccades on this backend (e.g. rom) and run the plans on --backend")
    ap.add_argument("--out", required=True)
    ap.add_argument("--parts", default="grid,reach,saccades", help="comma-separated: grid, reach, saccades")
    ap.add_argument("--grid", default=GRID, help="yaw:pitch points, deg (+left, +down)")
    ap.add_argument("--reach", default=REACH, help="yaw:pitch points, deg")
    ap.add_argument("--saccades", default=SACCADES, help="start>target pairs of yaw:pitch, deg")
    a = ap.parse_args()
    parts = set(a.parts.split(","))
    res = {"model": a.model, "parameter_set": a.parameter_set, "backend": a.backend,
           "plan_backend": a.plan_backend or a.backend}

    def dump():
        with open(a.out, "w") as f:
            json.dump(res, f, indent=1)

    t0 = time.perf_counter()
    sim = Simulation(a.model, a.parameter_set, backend=a.backend)
    planner = ListingPlanner(sim)
    res["rest_jacobian_deg_per_unit_k"] = np.degrees(planner.rest_jacobian()).tolist()
    for part, text in (("grid", a.grid), ("reach", a.reach)):
        if part not in parts:
            continue
        res[part] = []
        for target in points(text):
            rec = static_point(planner, target)
            res[part].append(rec)
            print(part, json.dumps({k: v for k, v in rec.items() if k not in ("activations",)}), flush=True)
            dump()
        held = [r for r in res[part] if "listing_torsion_deg" in r]
        if held:
            worst = max(max(abs(r["yaw_deg"] - r["target_deg"][0]), abs(r["pitch_deg"] - r["target_deg"][1]))
                        for r in held)
            print(f"{part}: max |Listing torsion| {max(abs(r['listing_torsion_deg']) for r in held):.4f} deg, "
                  f"max gaze error {worst:.4f} deg over {len(held)} of {len(res[part])} points", flush=True)
    if "saccades" in parts:
        res["saccades"] = []
        replay = None
        if a.plan_backend and a.plan_backend != a.backend:
            replay, planner = planner, ListingPlanner(Simulation(a.model, a.parameter_set, backend=a.plan_backend))
        for pair in a.saccades.split(","):
            start, target = (tuple(float(v) for v in p.split(":")) for p in pair.split(">"))
            rec = saccade(planner, start, target, replay=replay)
            res["saccades"].append(rec)
            print("saccade", json.dumps({k: v for k, v in rec.items() if k != "trace"}), flush=True)
            dump()
    res["wall_s"] = time.perf_counter() - t0
    res["static_solves"], res["fe_solves"] = planner.static_solves, planner.solves
    dump()
    print(f"done in {res['wall_s']:.0f} s ({planner.static_solves} static solves, {planner.solves} FE solves)")


if __name__ == "__main__":
    main()
