"""One case of the torsion calibration study (docs/obliques.md, issue 13): the calibrated set
with the contact shell's and the fat's Young's moduli (and optionally the muscle mu) scaled
(viscosities kept: they were calibrated to the orbit's rotational damping), on the six-muscle
model: the rest, the cyclotorsion stiffness at primary gaze (Simonsz 1984) and forced duction
(Collins 1981). Writes the derived parameter set next to --out and a JSON file of the figures.

    PYTHONPATH=. .venv/bin/python scripts/torsion_calibration_study.py --contact-scale 0.25 \\
        --fat-scale 1 --out build/torsion/c0.25_f1.json
"""
import argparse
import json
import sys
import time
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from measure_six_muscles import cyclotorsion, torsion_report  # noqa: E402

from eye_orbit_core import config as config_mod  # noqa: E402
from eye_orbit_core.experiments import forced_duction  # noqa: E402
from eye_orbit_core.simulation import Simulation, build_model  # noqa: E402

SIMONSZ_1984 = (0.45, 0.75)  # gf*cm/deg
COLLINS_1981 = {"nasal": (0.090, 0.192), "temporal": (0.087, 0.135)}  # N*mm/deg
REST_TORSION_LIMIT_DEG = 0.2


def scaled_modulus(text, scale):
    """'54.5 Pa' x 0.25 -> '13.625 Pa' (the unit kept, so the config's unit parser reads it)."""
    value, unit = str(text).split()
    return f"{float(value) * scale:.6g} {unit}"


def derived_parameter_set(contact_scale, fat_scale, mu_scale, path, pretension_scale=1.0):
    """A copy of config/calibrated.yaml with contact E, both fat E and the muscle mu scaled,
    under a new name. pretension_scale (all six muscles) is a diagnostic of what carries the
    torsion, not a candidate: the 80 mN of the recti are measured (Simonsz & Spekreijse 1996)."""
    data = yaml.safe_load((config_mod.CONFIG_DIR / "calibrated.yaml").read_text())
    name = f"calibrated_contact{contact_scale:g}_fat{fat_scale:g}" + (f"_mu{mu_scale:g}" if mu_scale != 1 else "")
    data["parameter_set"] = name
    data["description"] = (f"calibrated with contact E x{contact_scale:g}, fat E x{fat_scale:g}, muscle mu "
                           f"x{mu_scale:g} (torsion calibration study; viscosities unchanged)")
    data["contact"]["E"] = scaled_modulus(data["contact"]["E"], contact_scale)
    data["muscle"]["mu"] = scaled_modulus(data["muscle"]["mu"], mu_scale)
    if pretension_scale != 1:
        data["parameter_set"] += f"_pretension{pretension_scale:g}"
        data["description"] += f", pretensions x{pretension_scale:g} (diagnostic)"
        for section in (data["muscle"], data["obliques"]):
            section["pretension"] = {k: scaled_modulus(v, pretension_scale) for k, v in section["pretension"].items()}
    for region in ("intraconal", "extraconal"):
        data["fat"][region]["E"] = scaled_modulus(data["fat"][region]["E"], fat_scale)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="coarse6")
    ap.add_argument("--contact-scale", type=float, default=1.0)
    ap.add_argument("--fat-scale", type=float, default=1.0)
    ap.add_argument("--mu-scale", type=float, default=1.0, help="muscle mu (recti and oblique cables)")
    ap.add_argument("--pretension-scale", type=float, default=1.0,
                    help="all six resting tensions (a diagnostic: the recti's 80 mN are measured)")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    out = Path(a.out)
    yaml_path = derived_parameter_set(a.contact_scale, a.fat_scale, a.mu_scale, out.with_suffix(".yaml"),
                                      a.pretension_scale)
    res = {"model": a.model, "contact_scale": a.contact_scale, "fat_scale": a.fat_scale, "mu_scale": a.mu_scale,
           "pretension_scale": a.pretension_scale,
           "parameter_set_file": str(yaml_path)}

    def dump():
        out.write_text(json.dumps(res, indent=1))

    t0 = time.perf_counter()
    sim = Simulation(a.model, parameter_set=str(yaml_path))
    res["moduli_Pa"] = {"contact": sim.cfg["contact"]["E"], "fat_intraconal": sim.cfg["fat"]["intraconal"]["E"],
                        "fat_extraconal": sim.cfg["fat"]["extraconal"]["E"], "muscle_mu": sim.cfg["muscle"]["mu"]}
    s = sim.rest_state
    rest = {"activations": sim.rest_activations,
            "tension_mN": {k: v * 1e3 for k, v in sim.model.muscle_tensions(s).items()},
            "gaze_deg": sim.model.gaze_deg(s).tolist(), **torsion_report(s.bodies[0].R),
            "wall_s": time.perf_counter() - t0}
    rest["torsion_within_limit"] = abs(rest["fick_deg"][2]) <= REST_TORSION_LIMIT_DEG
    res["rest"] = rest
    print("moduli", res["moduli_Pa"], flush=True)
    print("rest", rest, flush=True)
    dump()

    t1 = time.perf_counter()
    cyc = cyclotorsion(sim)
    cyc["wall_s"] = time.perf_counter() - t1
    cyc["inside_simonsz"] = SIMONSZ_1984[0] <= cyc["stiffness_gf_cm_per_deg"] <= SIMONSZ_1984[1]
    res["cyclotorsion"] = cyc
    print("cyclotorsion", cyc, flush=True)
    dump()

    t1 = time.perf_counter()
    _, _, model = build_model(a.model, sim.cfg)
    duction = {}
    for side in ("nasal", "temporal"):
        r = forced_duction.run(model, side)
        lo, hi = COLLINS_1981[side]
        duction[side] = {"stiffness_Nmm_per_deg": r["stiffness_Nmm_per_deg"], "rotation_deg": r["rotation_deg"],
                         "inside_collins": lo <= r["stiffness_Nmm_per_deg"] <= hi, "wall_s": r["wall_time_s"]}
    res["forced_duction"] = duction
    print("forced duction", duction, flush=True)
    res["wall_s"] = time.perf_counter() - t0
    dump()
    print(f"contact x{a.contact_scale:g} fat x{a.fat_scale:g} mu x{a.mu_scale:g} pretension x{a.pretension_scale:g}: "
          f"cyclotorsion {cyc['stiffness_gf_cm_per_deg']:.3f} gf*cm/deg, "
          f"duction nasal {duction['nasal']['stiffness_Nmm_per_deg']:.4f} "
          f"temporal {duction['temporal']['stiffness_Nmm_per_deg']:.4f} N*mm/deg, "
          f"rest torsion {rest['fick_deg'][2]:.2e} deg, wall {res['wall_s']:.0f} s", flush=True)


if __name__ == "__main__":
    main()
