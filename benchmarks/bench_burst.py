"""Steps of the eye during a saccadic burst, where the time goes in the experiments and the
node: the agonist's tangent is indefinite and factored shifted, so the solver's settings
matter more than the assembly (linear.py, Simulation's NewtonSettings).

Model: the coarse eye, calibrated set, from its resting equilibrium; the MR bursts to 0.65 for
30 ms and slides to 0.16 (tau 40 ms), the LR is silenced (about a 14 deg saccade's pulse).
Prints wall time per step, Newton iterations, factorizations tried (refused shifts included),
step cuts, for the reuse ratio Simulation uses and for the default 0.25.
Run: .venv/bin/python benchmarks/bench_burst.py [steps]
"""
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from support.machine import machine  # noqa: E402
from eye_orbit_core.integrators import NewtonSettings  # noqa: E402
from eye_orbit_core.saccade import ActivationProfile, PulseStep  # noqa: E402
from eye_orbit_core.simulation import Simulation  # noqa: E402


def burst(sim):
    ra = sim.rest_activations
    segs = {m: PulseStep(ra[m]) for m in sim.muscles}
    segs["MR"] = PulseStep(ra["MR"], 0.002, 0.65, 0.032, 0.16, 0.04)
    segs["LR"] = PulseStep(ra["LR"], 0.002, 0.0, 0.032, 0.05, 0.04)
    return ActivationProfile(segs)


def run(steps, reuse_ratio):
    newton = None if reuse_ratio is None else NewtonSettings(
        reuse_tangent=True, reuse_ratio=reuse_ratio, rtol=1e-7, shift_indefinite=True, max_iterations=40)
    sim = Simulation("coarse", "calibrated", newton=newton)
    prof = burst(sim)
    its = cuts = 0
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.set_activations(prof(sim.t))
        r = sim.step()
        its += r.iterations
        cuts += len(sim.integrator.last_stats) > 1
    wall = time.perf_counter() - t0
    return {"ms_per_step": 1e3 * wall / steps, "iterations_per_step": its / steps,
            "factorizations_per_step": sim.integrator.solver.factorizations / steps, "cut_steps": cuts,
            "yaw_deg": float(sim.outputs()["fick"][0] * 57.29577951308232)}


def main():
    steps = int(sys.argv[1]) if len(sys.argv) > 1 else 60
    for line in machine():
        print(line)
    print(f"coarse eye, calibrated set, {steps} steps of 1 ms from the burst's onset")
    for label, rr in (("Simulation's default (reuse ratio 0.5)", None), ("reuse ratio 0.25", 0.25)):
        r = run(steps, rr)
        print(f"  {label}: {r['ms_per_step']:.0f} ms/step, {r['iterations_per_step']:.1f} iterations, "
              f"{r['factorizations_per_step']:.1f} factorizations, {r['cut_steps']} cut steps; "
              f"yaw {r['yaw_deg']:.4f} deg")


if __name__ == "__main__":
    main()
