"""Generalized-alpha's predictor: Newton's first guess of each step, velocity against acceleration.

Two activation sequences, each stepped with both predictors on the reduced model (the shipped
file of the model) and on the FE model, all in one run:
* bursts: a 20 ms full LR burst, a hold, a 15 ms MR + SR burst, a hold (rest activations
  elsewhere);
* saccade: the reduced model's plan of a 10 deg saccade to the right (SaccadePlanner,
  landings 0: pulse, slide, step), then its hold.
The predictors: constant velocity (dq = v_n; the FE's default since 2026-12-25) and constant
pseudo-acceleration (the textbook form; the reduced model's default). Printed per run: CPU time
(time.process_time, one thread; the least of --rom-repeats runs for the reduced model, whose runs
take a second or two), Newton iterations, line-search cuts and residual evaluations (with or
without tangent) per step, failed Newton starts (retried from another start), and the gaze
difference between the two predictors (both converge to the same tolerance, so it is the
tolerance's footprint, not an error).

Run: .venv/bin/python benchmarks/bench_predictor.py [--model coarse] [--rom-steps 120,300] [--fe-steps 40,60]
"""
import argparse
import os
import sys
import time

# one thread for numba, OpenMP and BLAS from the start (CPU time is then one core's work; limiting
# them after numba has started its pool still left idle threads counted in process_time)
for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_name] = "1"

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from support.machine import machine  # noqa: E402


def bursts(rest, k):
    """Activations of step k (1 ms steps) of the burst sequence."""
    if k < 20:
        return dict(rest, MR=0.0, LR=1.0)
    if k < 60:
        return dict(rest, MR=0.02, LR=0.3)
    if k < 75:
        return dict(rest, MR=0.9, LR=0.0, SR=0.5)
    return dict(rest, MR=0.2, LR=0.05)


def run(sim, predictor, steps, command):
    """Step sim through `steps` commands (command(rest activations, step index) -> activations)
    with the given predictor; returns the figures and the gaze."""
    import numpy as np

    from eye_orbit_core import integrators

    sim.integrator.predictor = predictor
    calls = {"evaluations": 0, "starts": 0, "failed": 0}
    evaluate, newton = sim.problem.evaluate, integrators.newton

    def counted_evaluate(*args, **kwargs):
        calls["evaluations"] += 1
        return evaluate(*args, **kwargs)

    def counted_newton(*args, **kwargs):
        calls["starts"] += 1
        try:
            return newton(*args, **kwargs)
        except integrators.ConvergenceError:
            calls["failed"] += 1
            raise

    sim.problem.evaluate, integrators.newton = counted_evaluate, counted_newton
    rest = dict(sim.rest_activations)
    iterations = cuts = 0
    gaze = []
    try:
        t0 = time.process_time()
        for k in range(steps):
            sim.set_activations(command(rest, k))
            sim.step()
            for _, stats in sim.integrator.last_stats:
                iterations += stats.iterations
                cuts += stats.line_search_cuts
            gaze.append(np.degrees(sim.outputs()["fick"][:2]))
        cpu = time.process_time() - t0
    finally:
        sim.problem.evaluate, integrators.newton = evaluate, newton
    return dict(cpu=cpu, iterations=iterations, cuts=cuts, **calls), np.array(gaze)


def steps_pair(text):
    """"N,M" -> (N, M): steps of the burst and the saccade sequence."""
    try:
        pair = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not N,M (integers)") from None
    if len(pair) != 2 or min(pair) < 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not N,M with N, M >= 0")
    return pair


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="coarse", help="four-recti model (default coarse)")
    ap.add_argument("--rom-steps", type=steps_pair, default=(120, 300),
                    help="1 ms steps of the reduced model: bursts,saccade (default 120,300; 0 skips one)")
    ap.add_argument("--fe-steps", type=steps_pair, default=(40, 60),
                    help="1 ms steps of the FE model: bursts,saccade (default 40,60; 0,0 skips the FE)")
    ap.add_argument("--rom-repeats", type=int, default=3,
                    help="runs of each reduced-model case; the least CPU is printed (default 3)")
    args = ap.parse_args()
    if args.rom_repeats < 1:
        ap.error("--rom-repeats must be >= 1")
    import numpy as np

    from eye_orbit_core.saccade import SaccadePlanner
    from eye_orbit_core.simulation import Simulation

    for line in machine():
        print(line)
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}", flush=True)
    print(f"planning the 10 deg saccade on the reduced {args.model} model ...", flush=True)
    plan = SaccadePlanner(Simulation(args.model, "calibrated", backend="rom", dt=1e-3), landings=0).plan(10, "right")
    sequences = {"bursts": bursts, "saccade": lambda rest, k: plan(1e-3 * k)}
    for backend, counts in (("rom", args.rom_steps), ("fe", args.fe_steps)):
        if not any(counts):
            continue
        print(f"{backend}: building {args.model} ...", flush=True)
        sim = Simulation(args.model, "calibrated", backend=backend, dt=1e-3)
        sim.set_activations(dict(sim.rest_activations))
        sim.step()  # compiles (or loads) the kernels outside the timed runs
        sim.outputs()
        for (name, command), steps in zip(sequences.items(), counts):
            if not steps:
                continue
            gazes = {}
            for predictor in ("velocity", "acceleration"):
                repeats = args.rom_repeats if backend == "rom" else 1
                print(f"{backend} {name} {predictor}: {steps} steps x {repeats} ...", flush=True)
                runs = []
                for _ in range(repeats):
                    sim.reset()  # a fresh integrator: every repeat is the same run
                    runs.append(run(sim, predictor, steps, command))
                fig, gazes[predictor] = min(runs, key=lambda r: r[0]["cpu"])
                print(f"{backend:3s} {name:7s} {predictor:12s}: CPU {fig['cpu']:7.2f} s "
                      f"({1e3 * fig['cpu'] / steps:6.1f} ms/step) | Newton iterations {fig['iterations'] / steps:5.2f}, "
                      f"line-search cuts {fig['cuts'] / steps:4.2f}, evaluations {fig['evaluations'] / steps:5.2f} "
                      f"per step, failed starts {fig['failed']} | final gaze ({gazes[predictor][-1][0]:+.4f}, "
                      f"{gazes[predictor][-1][1]:+.4f}) deg", flush=True)
            diff = np.max(np.abs(gazes["velocity"] - gazes["acceleration"]))
            print(f"{backend:3s} {name:7s}: largest gaze difference between the predictors {diff:.2e} deg "
                  f"(yaw range {np.ptp(gazes['velocity'][:, 0]):.2f} deg)", flush=True)
    print(f"load average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
