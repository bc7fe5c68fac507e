"""Internal force + tangent assembly on a ~31k-tet mesh (goal: under 15 ms on 2 cores).

Prints, per material law and volumetric integration, the median wall time of
Assembler.assemble with and without the tangent, after a warm-up (JIT) call,
at a non-trivial deformation (a smooth displacement field of a few percent strain).
Run: .venv/bin/python benchmarks/bench_assembly.py [repeats]
"""
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from support.machine import machine, median_time, peak_rss_mb, test_mesh  # noqa: E402
from eye_orbit_core.assembly import Assembler  # noqa: E402
from eye_orbit_core.materials import muscle_from_set, neo_hooke_from_E_nu  # noqa: E402

GOAL_MS = 15.0


def deformation(mesh):
    """Smooth displacement with a few percent strain, so no law is at its reference state."""
    x = mesh.nodes
    L = np.ptp(x, axis=0)
    u = np.empty_like(x)
    u[:, 0] = 0.03 * x[:, 0] + 0.01 * L[0] * np.sin(np.pi * x[:, 2] / L[2])
    u[:, 1] = -0.015 * x[:, 1] + 0.005 * x[:, 2]
    u[:, 2] = -0.015 * x[:, 2] + 0.004 * L[2] * np.sin(np.pi * x[:, 0] / L[0])
    return u


def main(repeats=15):
    for line in machine():
        print(line)
    mesh = test_mesh()
    mesh.fibres[:] = [1.0, 0.0, 0.0]
    print(f"mesh: {mesh.n_elements} tets, {mesh.n_nodes} nodes; median of {repeats} after a warm-up call")
    cases = [("muscle (seed), element volumetric", muscle_from_set("seed", volumetric="element")),
             ("neo-Hooke, element volumetric", neo_hooke_from_E_nu(1000.0, 0.49, volumetric="element")),
             ("neo-Hooke, nodal volumetric", neo_hooke_from_E_nu(1000.0, 0.49, volumetric="nodal"))]
    u = deformation(mesh)
    zero = np.zeros_like(u)
    print(f"{'case':36s} {'blocks':>8s} {'force+tangent ms':>17s} {'force only ms':>14s}  goal <{GOAL_MS:g} ms")
    for name, mat in cases:
        asm = Assembler(mesh, {"all": mat})
        asm.activation[:] = 0.2
        t_k = median_time(lambda: asm.assemble(u, zero, zero, 0.0, 0.0, True), repeats)
        t_f = median_time(lambda: asm.assemble(u, zero, zero, 0.0, 0.0, False), repeats)
        ok = "met" if 1e3 * t_k < GOAL_MS else "NOT met"
        print(f"{name:36s} {asm.n_blocks:8d} {1e3 * t_k:17.2f} {1e3 * t_f:14.2f}  {ok}")
    print(f"peak RSS of this process: {peak_rss_mb():.0f} MB")


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:2]))
