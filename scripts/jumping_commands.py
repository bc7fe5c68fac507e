"""Commands that jump every step: does every stream run, on the FE model and on the reduced one?

Each seed is one stream: every muscle an independent activation every step, drawn uniform from
[low, high] and clipped to [0, 1] as the node's command intake clips (the default [-0.5, 1.5] is
the clipped output of fuzzed messages: a third of the values at 0 or 1). The seeds run as Dask
tasks (a local cluster, or --scheduler ADDRESS), each stored in --out as it finishes, so a killed
sweep resumes. It prints, per seed, where it stopped (if it did), the largest Newton iteration
count and step cuts of a step, the smallest element volume ratio J of the lifted field (the globe's
contact layer nears inversion in these streams) and the wall time.
docs/validation.md ("Commands that jump every step") has the figures.

    PYTHONPATH=. .venv/bin/python scripts/jumping_commands.py --backend rom --seeds 32 --out /tmp/jump
"""
import argparse
import json
import time
from pathlib import Path

import numpy as np


def run_stream(model, backend, seed, low, high, steps, dt):
    """One stream of `steps` steps: {"failed_at": step or None, "error", "max_iterations",
    "max_substeps", "min_J", "yaw_range_deg", "wall_s"}."""
    from eye_orbit_core.integrators import ConvergenceError
    from eye_orbit_core.simulation import Simulation
    sim = Simulation(model, backend=backend, dt=dt)
    pb = sim.model.problem
    mesh = pb.mesh
    V0 = mesh.volumes()
    rng = np.random.default_rng(seed)
    out = {"failed_at": None, "error": None, "max_iterations": 0, "max_substeps": 0, "min_J": np.inf}
    yaws, t0 = [], time.perf_counter()
    for k in range(steps):
        sim.set_activations(dict(zip(sim.muscles, np.clip(rng.uniform(low, high, len(sim.muscles)), 0.0, 1.0))))
        try:
            sim.step()
        except ConvergenceError as e:
            out["failed_at"], out["error"] = k + 1, str(e)
            break
        stats = sim.integrator.last_stats
        out["max_iterations"] = max(out["max_iterations"], max(s.iterations for _, s in stats))
        out["max_substeps"] = max(out["max_substeps"], len(stats))
        u = pb.node_fields(sim.full_state(), dynamic=False)[0]  # the bodies' nodes placed too
        out["min_J"] = min(out["min_J"], float((mesh.volumes(mesh.nodes + u) / V0).min()))
        yaws.append(float(np.degrees(sim.outputs()["fick"][0])))
    out["yaw_range_deg"] = [min(yaws), max(yaws)] if yaws else None
    out["wall_s"] = time.perf_counter() - t0
    return out


def main():
    from eye_orbit_core import progress, tasks
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="coarse")
    ap.add_argument("--backend", default="rom", choices=["rom", "fe"])
    ap.add_argument("--seeds", default="32", help="N (seeds 0 .. N-1), or a list of seeds: 2,5 (one: 7,)")
    ap.add_argument("--low", type=float, default=-0.5)
    ap.add_argument("--high", type=float, default=1.5)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--out", required=True, help="store directory (one file per seed; a re-run resumes)")
    ap.add_argument("--scheduler", default=None, help=f"Dask scheduler address (or ${tasks.SCHEDULER_ENV})")
    ap.add_argument("--workers", type=int, default=None, help="local cluster size (default: the cores)")
    args = ap.parse_args()
    try:
        seeds = [int(x) for x in args.seeds.split(",") if x.strip()]
    except ValueError:
        ap.error(f"--seeds must be a count or a comma-separated list of integers, got {args.seeds!r}")
    if "," not in args.seeds and seeds:
        seeds = list(range(seeds[0]))
    if not seeds or min(seeds) < 0 or args.steps < 1 or not args.dt > 0 or not args.low < args.high:
        ap.error("--seeds must name at least one seed >= 0, --steps >= 1, --dt > 0 and --low < --high")
    cases = {f"{args.model}-{args.backend}-{args.low:g}-{args.high:g}-{args.dt:g}-{args.steps}-seed{s}":
             dict(model=args.model, backend=args.backend, seed=s, low=args.low, high=args.high, steps=args.steps,
                  dt=args.dt) for s in seeds}
    bar = progress.bar(f"{len(cases)} streams on {args.model} ({args.backend})", len(cases))
    try:
        res = tasks.run_cases(run_stream, cases, Path(args.out), scheduler=args.scheduler, workers=args.workers,
                              progress=bar)
    finally:
        bar.close()
    for case, r in zip(cases.values(), res.values()):
        where = f"stopped at step {r['failed_at']}: {r['error']}" if r["failed_at"] else "runs"
        print(f"seed {case['seed']:3d}: {where}; max {r['max_iterations']} iterations, {r['max_substeps']} sub-steps "
              f"in a step; min J {r['min_J']:.4f}; {r['wall_s']:.1f} s")
    failed = [c["seed"] for c, r in zip(cases.values(), res.values()) if r["failed_at"]]
    summary = {"model": args.model, "backend": args.backend, "streams": len(cases), "failed_seeds": failed,
               "max_iterations": max(r["max_iterations"] for r in res.values()),
               "min_J": min(r["min_J"] for r in res.values())}
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
