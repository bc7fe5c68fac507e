"""One implicit generalized-alpha step of a ~31k-tet soft block with a rigid plate
(goal: under 150 ms on 2 cores), split into assembly / reduction / linear solve, and
peak memory.

Model: box 40 x 40 x 20 mm, 31944 tets, nearly incompressible neo-Hooke (E = 1 kPa,
nu = 0.49), bottom fixed, the top-face nodes carried by a rigid plate (1 g) loaded by a
torque about z and a lateral force, h = 1 ms, rho_inf = 0.8. Per volumetric
integration (element / averaged nodal), one warm-up step (JIT, CHOLMOD analysis),
then the median of timed steps. The numeric factorization and the triangular solves
are timed again on the last tangent, with 1 and 2 BLAS threads.
Run: .venv/bin/python benchmarks/bench_step.py [steps]
"""
import os
import statistics
import sys
import time
import tracemalloc

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from support.machine import machine, peak_rss_mb, test_mesh  # noqa: E402
from eye_orbit_core import assembly_kernels as ak  # noqa: E402
from eye_orbit_core.integrators import GeneralizedAlpha, NewtonSettings  # noqa: E402
from eye_orbit_core.materials import neo_hooke_from_E_nu  # noqa: E402
from eye_orbit_core.problem import Problem  # noqa: E402
from eye_orbit_core.rigid import RigidBody  # noqa: E402

GOAL_MS = 150.0


class Timers:
    """Wall time accumulated by wrapped callables."""

    def __init__(self):
        self.t = {}

    def wrap(self, key, fn):
        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.t[key] = self.t.get(key, 0.0) + time.perf_counter() - t0
        return timed


def build(volumetric):
    mesh = test_mesh()
    pb = Problem(mesh, {"all": neo_hooke_from_E_nu(1000.0, 0.49, volumetric=volumetric)})
    pb.fix(mesh.node_sets["zmin"])
    top = mesh.node_sets["zmax"]
    pb.add_rigid_body(RigidBody("plate", top, 1e-3, 1e-8 * np.eye(3), mesh.nodes[top].mean(axis=0)))
    pb.add_body_torque("plate", lambda t: [0.0, 0.0, 2e-5 * min(t / 0.005, 1.0)])
    pb.add_body_force("plate", lambda t: [1e-4 * min(t / 0.005, 1.0), 0.0, 0.0])
    return pb


def run_case(volumetric, steps, reuse):
    """reuse: modified Newton (NewtonSettings.reuse_tangent), else a fresh factorization
    every iteration."""
    pb = build(volumetric)
    t0 = time.perf_counter()
    pb.finalize()
    setup = time.perf_counter() - t0
    ga = GeneralizedAlpha(pb, rho_inf=0.8, settings=NewtonSettings(reuse_tangent=reuse))
    h = 1e-3
    state = pb.initial_state()
    t0 = time.perf_counter()
    state = ga.advance(state, h)  # warm-up: JIT compilation (cached on disk) and CHOLMOD analysis
    first = time.perf_counter() - t0
    timers = Timers()
    asm = pb.assembler
    orig = (asm.assemble, ak.reduce_free, ak.reduce_slaved, pb.evaluate, ga.solver.solve, ga.solver.resolve)
    asm.assemble = timers.wrap("assembly", orig[0])
    ak.reduce_free = timers.wrap("reduction", orig[1])
    ak.reduce_slaved = timers.wrap("reduction", orig[2])
    pb.evaluate = timers.wrap("evaluate", orig[3])
    ga.solver.solve = timers.wrap("linear solve", orig[4])
    ga.solver.resolve = timers.wrap("linear solve", orig[5])
    times, iters, facts = [], [], []
    try:
        for _ in range(steps):
            t0 = time.perf_counter()
            state = ga.advance(state, h)
            times.append(time.perf_counter() - t0)
            iters.append(sum(s.iterations for _, s in ga.last_stats))
            facts.append(sum(s.factorizations for _, s in ga.last_stats))
    finally:
        asm.assemble, ak.reduce_free, ak.reduce_slaved, pb.evaluate, ga.solver.solve, ga.solver.resolve = orig
    n_eval = sum(s.iterations + 1 + s.line_search_cuts for _, s in ga.last_stats)  # of the last step
    # factorization / solve split on the last tangent
    r, data, _ = pb.evaluate(state, *ga_coeffs(ga, h), dynamic=True)
    A = pb.matrix(data).T
    fac = ga.solver._factor
    split = {}
    if fac is not None:
        from threadpoolctl import ThreadpoolController
        ctl = ThreadpoolController()
        for nthreads in (1, 2):
            with ctl.limit(limits=nthreads, user_api="blas"):
                fac.cholesky_inplace(A)
                tf = []
                for _ in range(3):
                    t0 = time.perf_counter()
                    fac.cholesky_inplace(A)
                    tf.append(time.perf_counter() - t0)
                ts = []
                for _ in range(3):
                    t0 = time.perf_counter()
                    fac(r)
                    ts.append(time.perf_counter() - t0)
            split[nthreads] = (statistics.median(tf), statistics.median(ts))
    # memory of one more step: Python/numpy allocations (tracemalloc; numba and CHOLMOD
    # buffers are not traced) and the process peak RSS
    tracemalloc.start()
    state = ga.advance(state, h)
    traced_peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    total = sum(times)
    nit = sum(iters)
    mode = "modified Newton (tangent reuse)" if reuse else "full Newton"
    print(f"\n[{volumetric} volumetric, {mode}] {pb.mesh.n_elements} tets, {pb.n_dofs} DOFs, "
          f"{asm.n_blocks} node blocks, {len(pb.indices)} nonzeros; setup {setup:.2f} s, "
          f"first step (JIT + analysis) {first:.2f} s")
    print(f"  step: median {1e3 * statistics.median(times):.0f} ms over {steps} steps "
          f"({nit / steps:.1f} Newton iterations and {sum(facts) / steps:.1f} factorizations per step, "
          f"{1e3 * total / nit:.0f} ms per iteration)"
          f"   goal <{GOAL_MS:g} ms: {'met' if 1e3 * statistics.median(times) < GOAL_MS else 'NOT met'}")
    per = {k: 1e3 * v / steps for k, v in timers.t.items()}
    other_eval = per.get("evaluate", 0.0) - per.get("assembly", 0.0) - per.get("reduction", 0.0)
    rest = 1e3 * total / steps - per.get("evaluate", 0.0) - per.get("linear solve", 0.0)
    print(f"  per step: assembly {per.get('assembly', 0):.0f} ms, reduction {per.get('reduction', 0):.0f} ms, "
          f"rest of evaluate {other_eval:.0f} ms, linear solve {per.get('linear solve', 0):.0f} ms, "
          f"integrator/other {rest:.0f} ms  (evaluations in the last step: {n_eval})")
    for nthreads, (tf, ts) in split.items():
        print(f"  CHOLMOD on the last tangent, {nthreads} BLAS thread(s): numeric factorization "
              f"{1e3 * tf:.0f} ms, solve {1e3 * ts:.1f} ms")
    print(f"  peak traced Python/numpy allocation during a step: {traced_peak / 2**20:.0f} MB")


def ga_coeffs(ga, h):
    """(cM, cV) the integrator passes to Problem.evaluate for step size h."""
    am, af, g, b = ga.alpha_m, ga.alpha_f, ga.gamma, ga.beta
    return (1 - am) / ((1 - af) * b * h * h), g / (b * h)


def main(steps=8):
    for line in machine():
        print(line)
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for vol in ("element", "nodal"):
        for reuse in (False, True):
            run_case(vol, steps, reuse)
    print(f"\npeak RSS of this process: {peak_rss_mb():.0f} MB")


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:2]))
