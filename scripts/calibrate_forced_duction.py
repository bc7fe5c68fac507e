"""Calibrate the passive stiffness of the `calibrated` set against Collins et al. 1981.

One factor s scales the muscle's mu and the contact layer's E together (the fat keeps its
measured modulus); s is found by the secant method so that the nasal forced-duction stiffness
on the given mesh preset equals TARGET (N*mm/deg). Prints the iterations and the values to
write into config/calibrated.yaml.

    .venv/bin/python scripts/calibrate_forced_duction.py [paper|coarse]
"""
import copy
import sys
import time

from eye_orbit_core import config, mesh_io
from eye_orbit_core.experiments import forced_duction
from eye_orbit_core.model import EyeModel

TARGET = 0.115  # N*mm/deg: inside both Collins ranges (nasal 0.090-0.192, temporal 0.087-0.135)


def stiffness(mesh, base, s, side="nasal"):
    c = copy.deepcopy(base)
    c["muscle"]["mu"] *= s
    c["contact"]["E"] *= s
    model = EyeModel(mesh, c)
    r = forced_duction.run(model, side, steps=10)
    return r["stiffness_Nmm_per_deg"]


def main(preset="paper"):
    mesh = mesh_io.load(preset)
    base = config.load("calibrated")
    print(f"base: mu = {base['muscle']['mu']:g} Pa, contact E = {base['contact']['E']:g} Pa, "
          f"fat E = {base['fat']['intraconal']['E']:g} / {base['fat']['extraconal']['E']:g} Pa")
    s0, s1 = 1.0, 0.8  # secant start: the set as it is, and 20 % softer
    k0 = stiffness(mesh, base, s0)
    print(f"s = {s0:.4f}: nasal stiffness {k0:.4f} N*mm/deg", flush=True)
    for _ in range(8):
        t = time.perf_counter()
        k1 = stiffness(mesh, base, s1)
        print(f"s = {s1:.4f}: nasal stiffness {k1:.4f} N*mm/deg ({time.perf_counter() - t:.0f} s)", flush=True)
        if abs(k1 / TARGET - 1) < 0.01:
            break
        s0, s1, k0 = s1, s1 + (TARGET - k1) * (s1 - s0) / (k1 - k0), k1
        s1 = max(s1, 0.05)
    print(f"result: s = {s1:.4f} -> mu = {base['muscle']['mu'] * s1:.4g} Pa, "
          f"contact E = {base['contact']['E'] * s1:.4g} Pa (nasal stiffness {k1:.4f})")


if __name__ == "__main__":
    main(*sys.argv[1:2])
