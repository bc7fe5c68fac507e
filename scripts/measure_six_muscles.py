"""Measurements of the six-muscle eye (docs/obliques.md): the rest (tensions, torsion), the
cyclotorsion stiffness at primary gaze (Simonsz 1984), forced duction (Collins 1981) and static
holds on a few gaze points: with the obliques held at rest (the torsion that leaves) and with all
six solved for Listing's torsion. Writes a JSON file.

    PYTHONPATH=. .venv/bin/python scripts/measure_six_muscles.py --model coarse6 --out six.json
"""
import argparse
import json
import time

import numpy as np

from eye_orbit_core import equilibrium
from eye_orbit_core.experiments import forced_duction
from eye_orbit_core.gaze import fick_angles, fick_matrix
from eye_orbit_core.integrators import NewtonSettings, StaticSolver
from eye_orbit_core.rigid import exp_so3, log_so3
from eye_orbit_core.simulation import Simulation, build_model

GF_CM = 9.80665e-3 * 1e-2  # N*m per gf*cm


def listing_rotation(yaw_deg, pitch_deg):
    """The rotation that obeys Listing's law (axis in the plane normal to the primary line of
    sight x) and points the line of sight where Fick yaw and pitch do."""
    los = fick_matrix(np.radians(yaw_deg), np.radians(pitch_deg), 0.0)[:, 0]
    axis = np.cross([1.0, 0.0, 0.0], los)
    s = np.linalg.norm(axis)
    return np.eye(3) if s == 0 else exp_so3(axis / s * np.arccos(np.clip(los[0], -1, 1)))


def torsion_report(R):
    """Fick roll and the torsional (x) component of the rotation vector, deg (0 under Listing)."""
    return {"fick_deg": np.degrees(fick_angles(R)).tolist(), "listing_torsion_deg": float(np.degrees(log_so3(R)[0]))}


def cyclotorsion(sim, torque=1.2e-4, arm=0.01):
    """Torsional stiffness at primary with the resting activations held: a couple of two dead
    forces (+-z at +-arm along y of the globe's centre) of moment +-torque about the line of
    sight; stiffness = change of torque / change of Fick roll between the two, gf*cm/deg."""
    m, pb = sim.model, sim.model.problem
    rest = sim.rest_state
    c0 = m.globe.centre
    F = torque / (2 * arm)
    out = {}
    for sign in (1.0, -1.0):
        loads = [pb.add_body_force(0, lambda t, f=f: f * min(max(t, 0.0), 1.0), point=c0 + p)
                 for p, f in (([0, arm, 0], np.array([0, 0, sign * F])), ([0, -arm, 0], np.array([0, 0, -sign * F])))]
        try:
            s = rest.copy()
            s.t = 0.0
            with m.driven_by(lambda t: sim.rest_activations):
                s = StaticSolver(pb, NewtonSettings(max_iterations=40)).solve(s, 1.0, steps=2)
        finally:
            for ld in loads:
                pb.remove_body_force(ld)
        R = s.bodies[0].R
        tq = sum(np.cross(R @ p, f) for p, f in (([0, arm, 0], [0, 0, sign * F]), ([0, -arm, 0], [0, 0, -sign * F])))
        out[sign] = (float(tq[0]), float(np.degrees(fick_angles(R))[2]), np.degrees(fick_angles(R)).tolist())
    k = (out[1.0][0] - out[-1.0][0]) / (out[1.0][1] - out[-1.0][1])
    return {"torque_Nm": [out[1.0][0], out[-1.0][0]], "gaze_deg": [out[1.0][2], out[-1.0][2]],
            "stiffness_Nm_per_deg": k, "stiffness_gf_cm_per_deg": k / GF_CM, "simonsz_1984_gf_cm_per_deg": [0.45, 0.75]}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="coarse6")
    ap.add_argument("--parameter-set", default="calibrated")
    ap.add_argument("--out", required=True)
    ap.add_argument("--grid", default="10:0,0:10,-10:0,0:-10,10:10", help="yaw:pitch points, deg")
    ap.add_argument("--skip", default="", help="comma-separated parts to skip: cyclo,duction,listing,recti")
    a = ap.parse_args()
    skip = set(filter(None, a.skip.split(",")))
    res = {"model": a.model, "parameter_set": a.parameter_set}

    def dump():
        with open(a.out, "w") as f:
            json.dump(res, f, indent=1)

    t0 = time.perf_counter()
    sim = Simulation(a.model, a.parameter_set)
    s = sim.rest_state
    res["rest"] = {"activations": sim.rest_activations, "tension_mN": {k: v * 1e3 for k, v in
                                                                     sim.model.muscle_tensions(s).items()},
                   "gaze_deg": sim.model.gaze_deg(s).tolist(), **torsion_report(s.bodies[0].R),
                   "centre_mm": (s.bodies[0].c * 1e3).tolist(), "wall_s": time.perf_counter() - t0}
    print("rest", res["rest"], flush=True)
    dump()
    if "cyclo" not in skip:
        res["cyclotorsion"] = cyclotorsion(sim)
        print("cyclotorsion", res["cyclotorsion"], flush=True)
        dump()
    if "recti" not in skip and sim.model.cables:  # the four-recti model for comparison
        sim4 = Simulation(a.model.rstrip("6"), a.parameter_set)
        res["cyclotorsion_four_recti"] = cyclotorsion(sim4)
        print("cyclotorsion four recti", res["cyclotorsion_four_recti"], flush=True)
        dump()
    if "duction" not in skip:
        _, _, model = build_model(a.model, a.parameter_set)
        res["forced_duction"] = {side: forced_duction.run(model, side) for side in ("nasal", "temporal")}
        res["forced_duction"]["collins_1981_Nmm_per_deg"] = {"nasal": [0.090, 0.192], "temporal": [0.087, 0.135]}
        print("forced duction", {k: v["stiffness_Nmm_per_deg"] for k, v in res["forced_duction"].items()
                                 if k != "collins_1981_Nmm_per_deg"}, flush=True)
        dump()
    if "listing" not in skip and sim.model.cables:
        res["holds"] = []
        start = (sim.rest_activations, sim.rest_state)
        obliques_at_rest = {k: sim.rest_activations[k] for k in sim.model.cables}
        for point in a.grid.split(","):
            yaw, pitch = (float(v) for v in point.split(":"))
            target = np.degrees(fick_angles(listing_rotation(yaw, pitch)))
            for kind, held, goal in (("obliques held at rest", obliques_at_rest, [yaw, pitch, 0.0]),
                                     ("six solved, Listing torsion", None, target.tolist())):
                h = equilibrium.hold(sim.model, goal, start, held=held)
                rec = {"target_yaw_pitch_deg": [yaw, pitch], "kind": kind, "listing_fick_roll_deg": float(target[2]),
                       **torsion_report(h.state.bodies[0].R), "activations": h.activations,
                       "tension_mN": {k: v * 1e3 for k, v in sim.model.muscle_tensions(h.state, h.activations).items()},
                       "static_solves": h.static_solves, "wall_s": h.wall_time_s}
                res["holds"].append(rec)
                print("hold", json.dumps(rec), flush=True)
                dump()
    res["wall_s"] = time.perf_counter() - t0
    dump()


if __name__ == "__main__":
    main()
