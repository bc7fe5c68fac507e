"""Rotational damping of the orbit: a torque step on the globe at rest (muscles at their resting
activations) and the creep rate it starts. c = (T - k theta) / omega, with k the forced-duction
stiffness, at the first few ms after the inertial transient. This is how the calibrated fat and
contact viscosities were set (config/calibrated.yaml: to the Delft pig-orbit 0.64e-3 N m s/rad).

    .venv/bin/python scripts/measure_damping.py [--scale 1.0] [--model coarse]
"""
import argparse

import numpy as np

from eye_orbit_core import config
from eye_orbit_core.simulation import Simulation

K_PASSIVE = 0.115e-3 * 180 / np.pi  # N m/rad, the calibrated forced-duction stiffness (docs/model.md)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", type=float, default=1.0, help="factor on the fat and contact viscosities")
    ap.add_argument("--model", default="coarse", choices=["coarse", "paper"])
    ap.add_argument("--torque", type=float, default=2.0, help="N mm about the vertical axis")
    args = ap.parse_args()
    cfg = config.load("calibrated")
    for k in ("intraconal", "extraconal"):
        cfg["fat"][k]["viscosity"] *= args.scale
    cfg["contact"]["viscosity"] *= args.scale
    sim = Simulation(args.model, cfg, dt=0.5e-3)
    T = args.torque * 1e-3
    sim.model.problem.add_body_torque("globe", [0.0, 0.0, T])
    sim.reset()
    prev = 0.0
    for k in range(24):
        sim.step()
        yaw = sim.outputs()["fick"][0]
        w = (yaw - prev) / sim.dt
        prev = yaw
        if k % 4 == 3:
            c = (T - K_PASSIVE * yaw) / w
            print(f"t {sim.t * 1e3:5.1f} ms  yaw {np.degrees(yaw):6.3f} deg  omega {w:6.3f} rad/s  "
                  f"c {c * 1e3:.3f} N mm s/rad", flush=True)


if __name__ == "__main__":
    main()
