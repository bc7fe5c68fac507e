"""Saccade plans on the reduced model: CPU per plan, and what the landing search did.

For each saccade of a set (4 directions, 2-20 deg, from rest and from held positions, and one
30 deg that the recti cannot land), a fresh SaccadePlanner on one Simulation(backend="rom")
plans it `--repeats` times; printed: the least CPU time (time.process_time; BLAS and OpenMP one
thread; numba keeps the machine's threads, which only the FE's parallel assembly uses: the
reduced kernels are serial), static solves, time steps of the search, landing trials (pulse ms: landing error deg,
in the order tried), burst trials, and where the search lands. The FE model plans one saccade
side by side (`--fe`, minutes), as the reference whose cost the reduced model replaces.
A six-muscle model (`--model coarse6`) is planned by the ListingPlanner, gaze shifts in (yaw,
pitch) deg (+left, +down) from rest or a held start (`--shifts`); its trials print as pulse ms:
(yaw, pitch) landing error deg.

With `--landings 0` the four-recti planner aims each pulse by its probe alone where that pulse
is long enough (SaccadePlanner(landings=0), a live generator's quick plan; shorter ones are
searched as usual); with `--check` each plan is run from its start and the gaze error printed
where the eye first stops and 350 ms after the saccade's start.

With `--sequence G0,G1,...` one planner plans the horizontal saccades between consecutive gazes
in turn, as a live generator does: its static steps and held starts carry over from plan to plan.

Run: .venv/bin/python benchmarks/bench_planner.py [--repeats 2] [--fe] [--saccades 10:right,5:left:0]
     [--landings 0] [--check]
     .venv/bin/python benchmarks/bench_planner.py --sequence 0,10,0,-10,0,15,-5,20,0,-20,5 [--landings 0]
     .venv/bin/python benchmarks/bench_planner.py --model coarse6 [--shifts 10:0,14:14,0:0>0:-15]
"""
import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from support.machine import machine  # noqa: E402

# amplitude deg, direction, start deg (along the direction's axis: +left / +down)
SACCADES = [(10, "right", 0), (10, "left", 0), (10, "down", 0), (15, "up", 0), (15, "down", 0),
            (20, "left", 0), (20, "right", 0), (10, "right", -10), (10, "left", 10),
            (5, "left", 0), (5, "right", 0), (2, "left", 0), (30, "left", 0)]
# six muscles: (start, target), (yaw, pitch) deg, +left / +down
SHIFTS = [((0, 0), (10, 0)), ((0, 0), (-10, 0)), ((0, 0), (0, 10)), ((0, 0), (0, -15)), ((0, 0), (10, -10)),
          ((0, 0), (-10, 10)), ((0, 0), (14, 14)), ((0, 0), (20, 0)), ((0, 0), (0, 5)), ((0, 0), (5, 0))]


def parse_shifts(text):
    """[YAW:PITCH>]YAW:PITCH,... -> [((yaw, pitch) start, (yaw, pitch) target)], start (0, 0) if not given."""
    def gaze(item, part):
        try:
            yaw, pitch = (float(v) for v in part.split(":"))
        except ValueError:
            raise argparse.ArgumentTypeError(f"{item!r}: {part!r} is not YAW:PITCH (deg)") from None
        return yaw, pitch

    out = []
    for item in text.split(","):
        parts = item.split(">")
        if len(parts) > 2:
            raise argparse.ArgumentTypeError(f"{item!r} is not [YAW:PITCH>]YAW:PITCH")
        start, target = (gaze(item, parts[0]) if len(parts) == 2 else (0.0, 0.0)), gaze(item, parts[-1])
        if start == target:
            raise argparse.ArgumentTypeError(f"{item!r}: the start and the target are the same gaze")
        out.append((start, target))
    return out


def parse_saccades(text):
    """AMPLITUDE:DIRECTION[:START],... -> [(amplitude, direction, start)]."""
    out = []
    for item in text.split(","):
        parts = item.split(":")
        if len(parts) not in (2, 3):
            raise argparse.ArgumentTypeError(f"{item!r} is not AMPLITUDE:DIRECTION[:START]")
        try:
            amplitude, start = float(parts[0]), float(parts[2]) if len(parts) == 3 else 0.0
        except ValueError:
            raise argparse.ArgumentTypeError(f"{item!r} has a non-numeric amplitude or start") from None
        if not amplitude > 0:
            raise argparse.ArgumentTypeError(f"{item!r}: the amplitude must be > 0 deg")
        if parts[1] not in ("left", "right", "up", "down"):
            raise argparse.ArgumentTypeError(f"{item!r}: direction {parts[1]!r} is not left, right, up or down")
        out.append((amplitude, parts[1], start))
    return out


def plan_once(sim, amplitude, direction, start, progress=None, landings=None):
    from eye_orbit_core.saccade import SaccadePlanner
    planner = SaccadePlanner(sim, progress=progress, **({} if landings is None else {"landings": landings}))
    t0 = time.process_time()
    prof = planner.plan(amplitude, direction, start_deg=start)
    return time.process_time() - t0, planner, prof


def shift_once(sim, start, target, progress=None):
    from eye_orbit_core.planner3d import ListingPlanner
    planner = ListingPlanner(sim, progress=progress)
    t0 = time.process_time()
    prof = planner.plan_shift(start, target)
    return time.process_time() - t0, planner, prof


def check(sim, planner, prof, amplitude, direction, start):
    """The plan run from its held start: the gaze error (deg, along the direction) where the eye
    first stops (speed below STOP_FRACTION of its peak, as the search measures it) and at 350 ms."""
    import numpy as np
    from eye_orbit_core.saccade import STOP_FRACTION
    axis = 0 if direction in ("left", "right") else 1
    sign = 1.0 if direction in ("left", "down") else -1.0
    held = planner._held[(direction in ("left", "right"), round(float(start), 4))]
    planner._start_held(None if held is None else (held, planner.step_activations(start, direction)))
    g = []
    while sim.t < 0.35 - 1e-9:
        sim.set_activations(prof(sim.t))
        sim.step()
        g.append(sign * (np.degrees(sim.model.gaze(sim.state)["fick_rad"][axis]) - prof.info["target_deg"]))
    speed = np.abs(np.diff(g))
    peak = int(speed.argmax())
    stop = next((i + 1 for i in range(peak, len(speed)) if speed[i] < STOP_FRACTION * speed[peak]), len(g) - 1)
    sim.reset()
    return f"run: {g[stop]:+.2f} deg where it stops ({stop + 1} ms), {g[-1]:+.2f} deg at 350 ms"


def parse_gazes(text):
    """G0,G1,... (horizontal gaze deg, +left) -> [floats], at least two, consecutive ones different."""
    try:
        gazes = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of gaze angles (deg)") from None
    if len(gazes) < 2 or any(a == b for a, b in zip(gazes, gazes[1:])):
        raise argparse.ArgumentTypeError(f"{text!r}: at least two gazes, each different from the one before")
    return gazes


def plan_sequence(sim, gazes, landings=None):
    """One planner plans the saccades between consecutive horizontal gazes, as a live generator
    does (its static steps and held starts are kept from plan to plan): [(label, CPU s, statics)]."""
    from eye_orbit_core.saccade import SaccadePlanner
    planner = SaccadePlanner(sim, **({} if landings is None else {"landings": landings}))
    out = []
    for a, b in zip(gazes, gazes[1:]):
        n, t0 = planner.static_solves, time.process_time()
        planner.plan(abs(b - a), "left" if b > a else "right", start_deg=a)
        out.append((f"{a:g} -> {b:g}", time.process_time() - t0, planner.static_solves - n))
    return out


def row(label, cpu, planner, prof):
    s = prof.info["search"]
    landed = s.get("landing_error_deg")
    if s.get("aimed_by_probe"):
        trials, lands = "", f"aimed by the probe, pulse {prof.info['pulse_s'] * 1e3:.0f} ms"
    elif isinstance(landed, list):  # six muscles: (yaw, pitch) errors
        trials = ", ".join(f"{t[0] * 1e3:.0f}: ({t[1]:+.2f}, {t[2]:+.2f})" for t in s["trials"])
        lands = f"{s['probes']} probes  lands ({landed[0]:+.2f}, {landed[1]:+.2f}) deg"
    else:
        trials = ", ".join(f"{p * 1e3:.0f}: {e:+.2f}" for p, e in s["trials"])
        lands = f"lands {landed:+.2f} deg"
    bursts = ", ".join(f"{b:.2f}: {e:+.2f}" for b, e in s.get("burst_trials", []))
    print(f"  {label:<22} {cpu:6.2f} s  {planner.static_solves:2d} statics  {s['steps']:4d} steps  {lands}"
          f"{'' if s['converged'] in (True, None) else ' (not converged)'}  trials [{trials}]"
          + (f"  bursts [{bursts}]" if bursts else ""), flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="coarse")
    ap.add_argument("--rom", default=None, help="ROM file (default: the shipped one for the model)")
    ap.add_argument("--repeats", type=int, default=2, help="plans per saccade; the least CPU is printed")
    ap.add_argument("--saccades", type=parse_saccades, default=SACCADES,
                    help="AMPLITUDE:DIRECTION[:START],... (default: the set in the docstring)")
    ap.add_argument("--shifts", type=parse_shifts, default=SHIFTS,
                    help="six-muscle models: [YAW:PITCH>]YAW:PITCH,... deg, +left/+down (default: the set above)")
    ap.add_argument("--fe", action="store_true", help="also plan the first saccade or shift on the FE (minutes)")
    ap.add_argument("--landings", type=int, default=None, help="landings the 1-D search may simulate (default: "
                    "the planner's); 0: aimed by the probe alone where its pulse is long enough")
    ap.add_argument("--check", action="store_true", help="run each plan from its start and print its gaze error "
                    "where the eye stops and at 350 ms")
    ap.add_argument("--sequence", type=parse_gazes, default=None,
                    help="G0,G1,... horizontal gazes (deg, +left): one planner plans the saccades between "
                    "them in turn, as a live generator does (instead of the --saccades set)")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error(f"--repeats must be >= 1, got {args.repeats}")
    from threadpoolctl import threadpool_limits

    from eye_orbit_core.simulation import Simulation
    print("\n".join(machine()))
    print(f"load average at start: {os.getloadavg()[0]:.2f}")
    with threadpool_limits(limits=1):
        t0 = time.process_time()
        sim = Simulation(args.model, backend="rom", rom=args.rom)
        six = "SO" in sim.muscles  # the obliques: the ListingPlanner and (yaw, pitch) shifts
        if six:
            shift_once(sim, (0.0, 0.0), (10.0, 0.0))  # loads the compiled kernels
            cases = [(f"({t[0]:g}, {t[1]:g}) from ({s[0]:g}, {s[1]:g})", shift_once, (sim, s, t), {})
                     for s, t in args.shifts]
        else:
            plan_once(sim, 10.0, "right", 0.0)  # loads the compiled kernels
            cases = [(f"{a:g} {d} from {s:g}", plan_once, (sim, a, d, s), {"landings": args.landings})
                     for a, d, s in args.saccades]
        print(f"reduced model {args.model}: set-up and a first plan {time.process_time() - t0:.1f} s CPU")
        if args.sequence and not six:
            runs = [plan_sequence(sim, args.sequence, args.landings) for _ in range(args.repeats)]
            best = min(runs, key=lambda r: sum(c for _, c, _ in r))
            print(f"  one planner through {args.sequence} (deg, +left), the run of least CPU of {args.repeats}:")
            for label, cpu, statics in best:
                print(f"  {label:<22} {cpu:6.2f} s  {statics:2d} statics", flush=True)
            print(f"  sum {sum(c for _, c, _ in best):.2f} s, {sum(n for _, _, n in best)} static solves over "
                  f"{len(best)} plans; {sum(c < 1.0 for _, c, _ in best)} of them under 1 s")
            return
        print(f"  {'saccade (deg, from)':<22} {'CPU':>8}")
        total = []
        for label, plan, plan_args, options in cases:
            try:
                runs = [plan(*plan_args, **options) for _ in range(args.repeats)]
            except ValueError as exc:  # saccade.OutOfRange: a target the model cannot hold
                print(f"  {label}: not planned: {exc}", flush=True)
                continue
            cpu = min(r[0] for r in runs)
            total.append(cpu)
            row(label, cpu, *runs[0][1:])
            if args.check and not six:
                print("  " + " " * 22 + check(sim, *runs[0][1:], *plan_args[1:4]), flush=True)
        print(f"  sum of the least CPU per plan: {sum(total):.2f} s over {len(total)} plans; "
              f"{sum(c < 1.0 for c in total)} of them under 1 s")
        if args.fe:
            label, plan, plan_args, options = cases[0]
            print(f"  FE model {args.model}: building it and planning {label} (minutes)", flush=True)
            fe = Simulation(args.model)
            wall = [time.monotonic()]

            def progress(k):  # a line every 10 s: an FE plan takes minutes
                if time.monotonic() - wall[0] > 10.0:
                    wall[0] = time.monotonic()
                    print(f"    FE plan: {k} solves (statics and time steps) so far", flush=True)

            row(f"FE: {label}", *plan(fe, *plan_args[1:], progress=progress, **options))


if __name__ == "__main__":
    main()
