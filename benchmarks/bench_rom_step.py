"""One reduced (ROM) time step of the coarse eye against the FE step, side by side on the same
activation sequence (goal of the real-time node: well under 0.5 ms per 1 ms step, outputs
included).

Per 1 ms step: median and p99 of CPU time (time.process_time) and wall time, Newton iterations,
and the ROM's split into evaluation (ReducedProblem.evaluate), linear solve (factor + resolve),
the rest of the step (integrator and Newton bookkeeping) and outputs (gaze, angular velocity,
the four rectus tensions from SectionForce, the path lengths from StretchWeights). The FE step
includes its outputs too (Simulation.outputs). Gaze error: RMS and max over the steps of the
(yaw, pitch) difference from the FE run.

The ROM is the one given with --rom (a .npz of ReducedModel.save), else trained here from two
cached FE trajectories (A and B, the schedules below; computed once per FE model hash and kept
in the cache dir), with --energy-tol / --ecsw-tol. Sequence A is in that training set, C is not;
H holds rest (no command).
numba and BLAS run one thread, as in the integrator.

Run: .venv/bin/python benchmarks/bench_rom_step.py [--sequence A|B|C|H] [--steps N] [--rom PATH]
     [--energy-tol 1e-6] [--ecsw-tol 1e-3] [--variants realtime,simulation,full,rtol1e-5,tight] [--components] [--profile]
     [--rom-only]
"""
import argparse
import os
import pickle
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from support.machine import machine, median_time  # noqa: E402

SEQUENCES = {  # step k (1 ms each) -> activations changed from the resting ones
    "A": (50, lambda k: {"MR": 0.6, "LR": 0.0} if k < 25 else {"MR": 0.3, "LR": 0.1}),
    "B": (35, lambda k: {"LR": 0.5, "MR": 0.0, "SR": 0.3} if k < 20 else {"LR": 0.25, "MR": 0.08, "SR": 0.15}),
    "C": (45, lambda k: {"SR": 0.5, "IR": 0.0} if k < 20 else {"SR": 0.0, "IR": 0.4} if k < 35
          else {"SR": 0.1, "IR": 0.2}),
    "H": (40, lambda k: {}),  # holding the resting activations: what an eye waiting for its first command steps
}
TRAINING = ("A", "B")


class Timers:
    """CPU time accumulated by wrapped callables."""

    def __init__(self):
        self.t = {}

    def wrap(self, key, fn):
        def timed(*args, **kwargs):
            t0 = time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                self.t[key] = self.t.get(key, 0.0) + time.process_time() - t0
        return timed

    def take(self):
        out, self.t = self.t, {}
        return out


def activations(sim, name, k):
    a = dict(sim.rest_activations)
    a.update(SEQUENCES[name][1](k))
    return a


def fe_run(sim, name, steps, timed=False):
    """FE states (rest first) of a sequence; with timed, also the per-step costs."""
    sim.reset()
    states, cpu, wall, its, gaze = [sim.state.copy()], [], [], [], []
    for k in range(steps):
        sim.set_activations(activations(sim, name, k))
        c0, w0 = time.process_time(), time.perf_counter()
        rep = sim.step()
        out = sim.outputs()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
        its.append(rep.iterations)
        gaze.append(out["fick"][:2])
        states.append(sim.state.copy())
    return states, dict(cpu=cpu, wall=wall, iterations=its, gaze=np.array(gaze))


def training_states(sim):
    from eye_orbit_core.simulation import cache_dir
    path = cache_dir() / f"bench-rom-{sim.model_hash}.pkl"
    if path.is_file():
        with open(path, "rb") as fh:
            runs = pickle.load(fh)
    else:
        runs = {}
        for name in TRAINING:
            print(f"FE training run {name} ({SEQUENCES[name][0]} steps, cached in {path})", flush=True)
            runs[name] = fe_run(sim, name, SEQUENCES[name][0])[0]
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb") as fh:
            pickle.dump(runs, fh)
    states = []
    for name in TRAINING:
        states += runs[name] if not states else runs[name][1:]
    return states


def load_or_train(sim, args):
    from eye_orbit_core import reduced
    from eye_orbit_core.reduced.train import train
    if args.rom:
        rom = reduced.ReducedModel.load(args.rom)
        h = rom.metadata.get("model_hash")
        mine = h.get(sim.eye) if isinstance(h, dict) else h
        if mine != sim.model_hash:
            raise SystemExit(f"{args.rom} was trained for FE model {mine}, this is {sim.model_hash}")
        return rom, f"file {args.rom}"
    states = training_states(sim)
    t0 = time.perf_counter()
    rom = train(sim.model.problem, states, sim.rest_state, energy_tol=args.energy_tol, ecsw_tol=args.ecsw_tol,
                ecsw_every=2, stretch_regions=sim.muscles, metadata={"model_hash": sim.model_hash})
    return rom, (f"trained here on {'+'.join(TRAINING)} ({len(states)} states, every 2nd for ECSW) in "
                 f"{time.perf_counter() - t0:.0f} s, energy tol {args.energy_tol:g}, ECSW tol {args.ecsw_tol:g}")


def rom_run(sim, rom, name, steps, settings, profile=False, exact_tangent=False):
    from eye_orbit_core import reduced
    from eye_orbit_core.gaze import fick_angles
    from eye_orbit_core.reduced.outputs import region_elements
    pb, model = sim.model.problem, sim.model
    rp = rom.problem_for(pb)
    rp.volume_hessian = exact_tangent
    ga = reduced.ReducedGeneralizedAlpha(rp, sim.rho_inf, settings, max_cuts=sim.max_cuts)
    section = {m: rom.section_for(rp, m, region_elements(pb, m), model._distal[m]) for m in sim.muscles}
    stretch = {m: rom.stretch_for(rp, m) for m in sim.muscles}
    timers = Timers()
    force_only, with_tangent = timers.wrap("evaluate", rp.evaluate), timers.wrap("tangent", rp.evaluate)
    n_eval = {"evaluate": 0, "tangent": 0}

    def evaluate(*a, **k):
        key = "tangent" if k.get("want_K", True) else "evaluate"
        n_eval[key] += 1
        return (with_tangent if key == "tangent" else force_only)(*a, **k)
    rp.evaluate = evaluate
    ga.solver.solve = timers.wrap("solve", ga.solver.solve)
    ga.solver.resolve = timers.wrap("solve", ga.solver.resolve)

    def outputs(s):
        R = s.bodies[0].R
        d = rp.body_dof0[0]
        omega = R @ s.v[d + 3:d + 6]
        tension = {m: float(np.linalg.norm(section[m](s, model.w_a(m)))) for m in sim.muscles}
        length = {m: model.path_length0[m] * stretch[m](s) for m in sim.muscles}
        return np.array(fick_angles(R)), omega, tension, length

    sim.reset()  # the FE problem's activations drive the sampled elements
    # as Simulation(backend="rom") does: the rest made exact, Newton's force scale the FE's at rest
    rp.set_rest_equilibrium(rom.rest_state())
    s = rom.rest_state()
    rec = dict(cpu=[], wall=[], iterations=[], evaluations=[], tangents=[], gaze=[], split=[])
    prof = None
    if profile:
        import cProfile
        prof = cProfile.Profile()
    for k in range(steps):
        model.set_activations(activations(sim, name, k))
        n_eval.update(evaluate=0, tangent=0)
        if prof:
            prof.enable()
        c0, w0 = time.process_time(), time.perf_counter()
        s = ga.advance(s, sim.dt)
        c1 = time.process_time()
        fick, _, _, _ = outputs(s)
        c2 = time.process_time()
        rec["wall"].append(time.perf_counter() - w0)
        if prof:
            prof.disable()
        rec["cpu"].append(c2 - c0)
        split = timers.take()
        split["outputs"] = c2 - c1
        split["rest"] = (c1 - c0) - sum(split.get(k, 0.0) for k in ("evaluate", "tangent", "solve"))
        rec["split"].append(split)
        rec["iterations"].append(sum(st.iterations for _, st in ga.last_stats))
        rec["evaluations"].append(n_eval["evaluate"])
        rec["tangents"].append(n_eval["tangent"])
        rec["gaze"].append(fick[:2])
    rec["gaze"] = np.array(rec["gaze"])
    rec["last_state"] = s
    rec["units"] = (len(rp.el_sel), len(rp.g_sel), len(rp.local_elements))
    rec["outputs_elements"] = sum(sec.n_elements for sec in section.values()) + sum(
        len(sw.elements) for sw in stretch.values())
    if prof:
        import pstats
        pstats.Stats(prof).sort_stats("tottime").print_stats(25)
    return rec


def ms(x):
    return 1e3 * x


def components(sim, rom, state, repeats=100):
    """CPU time of the parts of one evaluation at a state of the run (median of repeats)."""
    from eye_orbit_core.reduced import kernels
    from eye_orbit_core.reduced.outputs import region_elements
    from eye_orbit_core.reduced.reduced_problem import Lift
    pb, model = sim.model.problem, sim.model
    rp = rom.problem_for(pb)
    r = rp.r

    def cpu(fn, n=repeats):
        return ms(median_time(fn, n, time.process_time))
    s = state
    bc, bR, bv = Lift.bodies_of(s, r)
    act = rp.activation_at(s.t)
    u, v, fnode = rp._u, rp._v, rp._fnode
    ne = len(rp.el_sel)
    K = np.zeros((rp.n_dofs, rp.n_dofs))
    out = {}
    with rp.holding_time(s.t):
        out["residual evaluation (ReducedProblem.evaluate)"] = cpu(lambda: rp.evaluate(s, 3e5, 600.0, want_K=False))
        rp.volume_hessian = False
        out["tangent evaluation, without volume Hessians"] = cpu(lambda: rp.evaluate(s, 3e5, 600.0), repeats // 4)
        rp.volume_hessian = True
        out["tangent evaluation, exact"] = cpu(lambda: rp.evaluate(s, 3e5, 600.0), repeats // 4)
    out["  fused kernel (kernels.reduced_internal: lift, units, projection)"] = cpu(lambda: kernels.reduced_internal(
        s.q, s.v[:r], bc, bR, bv, rp._Vloc, rp._u0, rp._node_body, rp._X, rp.body_dof0, True, rp.tets, rp.dN, rp.V0,
        rp.code, rp.params, rp.fibre, act, rp.nodal_vol, rp.eta, 600.0, rp.el_sel, rp.el_w, rp.g_ptr, rp.g_el, rp.gV,
        rp.gcode, rp.gparams, rp.g_w, rp.g_pel, False, False, u, v, fnode, rp.W, rp._KB, rp._WB, K, np.zeros(rp.n_dofs),
        np.zeros((rp.nb, 3, 3))))
    out["    lift of the local nodes"] = cpu(lambda: kernels.lift_nodes(
        s.q, s.v[:r], bc, bR, bv, rp._Vloc, rp._u0, rp._node_body, rp._X, True, u, v))
    out[f"    {ne} sampled elements, forces"] = cpu(lambda: kernels.element_family(
        u, v, rp.tets, rp.dN, rp.V0, rp.code, rp.params, rp.fibre, act, rp.nodal_vol, rp.eta, 600.0, False,
        rp.el_sel, rp.el_w, rp.W, rp._KB[:ne], rp._WB[:ne], fnode))
    out[f"    {len(rp.g_sel)} groups ({len(rp.g_pel)} patch elements), forces"] = cpu(lambda: kernels.group_family(
        u, rp.tets, rp.dN, rp.V0, rp.g_ptr, rp.g_el, rp.gV, rp.gcode, rp.gparams, False, False, rp.g_w, rp.W,
        rp.g_pel, K, rp._KB[ne:], rp._WB[ne:], fnode))
    out["    projection of the node forces"] = cpu(lambda: kernels._project_nodes(
        fnode, rp._Vloc, rp._node_body, rp._X, bR, rp.body_dof0, np.zeros(rp.n_dofs), np.zeros((rp.nb, 3, 3))))
    out["  sampled elements, forces and staged tangents"] = cpu(lambda: kernels.element_family(
        u, v, rp.tets, rp.dN, rp.V0, rp.code, rp.params, rp.fibre, act, rp.nodal_vol, rp.eta, 600.0, True,
        rp.el_sel, rp.el_w, rp.W, rp._KB[:ne], rp._WB[:ne], fnode), repeats // 4)
    for m in sim.muscles:
        sec = rom.section_for(rp, m, region_elements(pb, m), model._distal[m])
        kind = "trained" if m in rom.sections else "straddling"
        out[f"section force {m} ({len(sec.cut)} {kind} elements, {sec.n_elements} local)"] = cpu(
            lambda: sec(s, model.w_a(m)))  # noqa: B023
        sw = rom.stretch_for(rp, m)
        out[f"stretch mean {m} ({len(sw.elements)} elements)"] = cpu(lambda: sw(s))  # noqa: B023
    return out


def summary(label, rec, skip):
    cpu, wall = np.array(rec["cpu"][skip:]), np.array(rec["wall"][skip:])
    its = rec["iterations"][skip:]
    return (f"{label:4s} CPU median {ms(np.median(cpu)):8.3f} ms  p99 {ms(np.percentile(cpu, 99)):8.3f} ms | "
            f"wall median {ms(np.median(wall)):8.3f} ms  p99 {ms(np.percentile(wall, 99)):8.3f} ms | "
            f"Newton iterations median {statistics.median(its):.0f} (mean {np.mean(its):.1f}, max {max(its)})")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sequence", default="A", choices=sorted(SEQUENCES))
    ap.add_argument("--steps", type=int, default=None, help="default: the sequence's length")
    ap.add_argument("--rom", default=None)
    ap.add_argument("--energy-tol", type=float, default=1e-6)
    ap.add_argument("--ecsw-tol", type=float, default=1e-3)
    ap.add_argument("--variants", default="realtime,simulation",
                    help="comma-separated ROM configurations, each stepped on the sequence: realtime "
                         "(reduced.integrator.REALTIME_NEWTON, tangent without the groups' volume Hessians), "
                         "simulation (the FE Simulation's Newton settings, exact tangent), full (simulation "
                         "without tangent reuse), rtol1e-5 (realtime with its tolerances before 2026-12-22), "
                         "tight (realtime solved to rtol 1e-10)")
    ap.add_argument("--profile", action="store_true", help="cProfile of the ROM steps")
    ap.add_argument("--rom-only", action="store_true", help="skip the FE run (development; no comparison)")
    ap.add_argument("--components", action="store_true",
                    help="also time the parts of one evaluation and the outputs at the last state of the run")
    ap.add_argument("--skip", type=int, default=2, help="first steps left out of the statistics (JIT)")
    args = ap.parse_args()

    import numba
    from threadpoolctl import threadpool_limits
    numba.set_num_threads(1)
    threadpool_limits(1)
    from eye_orbit_core.simulation import Simulation
    for line in machine():
        print(line)
    print("load average at start: %.2f %.2f %.2f" % os.getloadavg())
    sim = Simulation("coarse")
    rom, origin = load_or_train(sim, args)
    steps = args.steps or SEQUENCES[args.sequence][0]
    from dataclasses import replace
    from eye_orbit_core.reduced.integrator import REALTIME_NEWTON
    configs = {"realtime": (REALTIME_NEWTON, False), "simulation": (sim._newton, True),
               "full": (replace(sim._newton, reuse_tangent=False), True),
               # REALTIME_NEWTON's tolerances before 2026-12-22, and a solve to round-off
               "rtol1e-5": (replace(REALTIME_NEWTON, rtol=1e-5, increment_tol=1e-3), False),
               "tight": (replace(REALTIME_NEWTON, rtol=1e-10, increment_tol=1e-8, max_iterations=80), False)}
    variants = args.variants.split(",")
    for v in variants:
        if v not in configs:
            raise SystemExit(f"unknown variant {v!r}; choose from {sorted(configs)}")
    print(f"ROM: {rom.r} modes, {origin}")
    print(f"FE Newton (Simulation's): {sim._newton}")
    print(f"sequence {args.sequence}, {steps} steps of {sim.dt * 1e3:g} ms", flush=True)
    recs = {}
    for v in variants:
        settings, exact = configs[v]
        recs[v] = rom_run(sim, rom, args.sequence, steps, settings, args.profile, exact)
    if args.components:
        parts = components(sim, rom, recs[variants[0]]["last_state"])
    fe_rec = None if args.rom_only else fe_run(sim, args.sequence, steps, timed=True)[1]
    ne, ng, nl = recs[variants[0]]["units"]
    print(f"ROM sampled units: {ne} elements + {ng} nodal-volume groups ({nl} local elements); outputs read "
          f"{recs[variants[0]]['outputs_elements']} elements")
    print(f"statistics over steps {args.skip}..{steps - 1}; load average at end: %.2f %.2f %.2f" % os.getloadavg())
    if fe_rec:
        print(summary("FE", fe_rec, args.skip))
    for v in variants:
        settings, exact = configs[v]
        rom_rec = recs[v]
        print(f"ROM {v}: {settings}, {'exact tangent' if exact else 'tangent without the groups volume Hessians'}")
        print(summary("ROM", rom_rec, args.skip))
        split = rom_rec["split"][args.skip:]
        keys = ("evaluate", "tangent", "solve", "rest", "outputs")
        print("    CPU split, mean per step: " + ", ".join(
            f"{k} {ms(np.mean([s.get(k, 0.0) for s in split])):.3f} ms" for k in keys)
            + " (evaluate: residual only; tangent: residual and tangent)")
        print(f"    evaluations per step: residual only mean {np.mean(rom_rec['evaluations'][args.skip:]):.2f}, "
              f"with tangent mean {np.mean(rom_rec['tangents'][args.skip:]):.2f}")
        if fe_rec:
            err = np.degrees(np.linalg.norm(rom_rec["gaze"] - fe_rec["gaze"], axis=1))
            speedup = np.median(fe_rec["cpu"][args.skip:]) / np.median(rom_rec["cpu"][args.skip:])
            print(f"    gaze error against the FE: RMS {np.sqrt(np.mean(err ** 2)):.4f} deg, max {err.max():.4f} deg; "
                  f"speed-up (CPU median) {speedup:.0f}x")
    if args.components:
        print("CPU time (median) of the parts at the last state of the run, load %.2f:" % os.getloadavg()[0])
        for k, t in parts.items():
            print(f"  {k}: {t:.3f} ms")
    if len(variants) > 1:
        g0 = recs[variants[0]]["gaze"]
        for v in variants[1:]:
            print(f"gaze difference {variants[0]} - {v}: max {np.degrees(np.abs(g0 - recs[v]['gaze']).max()):.2e} deg")
    if fe_rec:
        span = np.degrees(np.ptp(fe_rec["gaze"], axis=0))
        print(f"FE yaw range {span[0]:.2f} deg, pitch range {span[1]:.2f} deg")


if __name__ == "__main__":
    main()
