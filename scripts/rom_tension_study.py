"""Where a reduced model's tensions go wrong: the basis or its own trajectory.

The FE model and the reduced one run the same activations side by side (a burst and a hold,
down-right by default: LR and IR burst, SR and MR silenced). At every few steps it prints, per
muscle, the FE tension, the section force of the FE state projected onto the reduced basis
(what the basis can represent at all: no reduced dynamics in it), and the reduced model's own
tension (its dynamics on top), with both gazes. docs/rom.md ("What limits the tensions") has
the shipped model's figures.

    .venv/bin/python scripts/rom_tension_study.py [--model coarse] [--rom FILE] [--burst 40] [--hold 40]
"""
import argparse
import time

import numpy as np

from eye_orbit_core.simulation import Simulation

SEQUENCES = {  # (burst activations, hold activations) above the rest of the others
    "down-right": ({"LR": 0.6, "MR": 0.0, "IR": 0.6, "SR": 0.0}, {"LR": 0.25, "MR": 0.02, "IR": 0.25, "SR": 0.02}),
    "right": ({"MR": 0.6, "LR": 0.0}, {"MR": 0.25, "LR": 0.02}),
}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="coarse")
    ap.add_argument("--rom", default=None, help="reduced-model file (default: the shipped one)")
    ap.add_argument("--sequence", default="down-right", choices=sorted(SEQUENCES))
    ap.add_argument("--burst", type=int, default=40, help="steps of 1 ms of the burst")
    ap.add_argument("--hold", type=int, default=40, help="steps of 1 ms of the hold")
    ap.add_argument("--every", type=int, default=5, help="print every Nth step")
    args = ap.parse_args()
    if args.burst < 0 or args.hold < 0 or args.burst + args.hold < 1 or args.every < 1:
        ap.error("--burst and --hold must be >= 0 with at least one step, --every >= 1")
    print(f"building {args.model} (FE and reduced)", flush=True)
    fe = Simulation(args.model, "calibrated")
    rom = Simulation(args.model, "calibrated", backend="rom", rom=args.rom)
    eye, rp = rom._eye, rom.problem
    burst, hold = SEQUENCES[args.sequence]
    rest = dict(fe.rest_activations)
    seq = [dict(rest, **burst)] * args.burst + [dict(rest, **hold)] * args.hold
    muscles = eye._meshed
    worst = {m: [0.0, 0.0] for m in muscles}  # largest |projected - FE|, |reduced - FE| (N)
    t0 = time.perf_counter()
    for k, a in enumerate(seq, start=1):
        for sim in (fe, rom):
            sim.set_activations(a)
            sim.step()
        if k % args.every and k != len(seq):
            continue
        t_fe, t_rom = fe.outputs()["muscle_tension"], rom.outputs()["muscle_tension"]
        projected = rp.reduce(fe.state)
        t_proj = {m: float(np.linalg.norm(eye.section[m](projected, fe.model.w_a(m)))) for m in muscles}
        for m in muscles:
            worst[m][0] = max(worst[m][0], abs(t_proj[m] - t_fe[m]))
            worst[m][1] = max(worst[m][1], abs(t_rom[m] - t_fe[m]))
        gaze = {name: np.degrees(s.outputs()["fick"][:2]) for name, s in (("FE", fe), ("ROM", rom))}
        cells = " | ".join(f"{m} {t_fe[m]:.3f} / {t_proj[m]:.3f} / {t_rom[m]:.3f}" for m in muscles)
        print(f"step {k:3d} ({time.perf_counter() - t0:4.0f} s): yaw, pitch FE ({gaze['FE'][0]:+.2f}, "
              f"{gaze['FE'][1]:+.2f}) ROM ({gaze['ROM'][0]:+.2f}, {gaze['ROM'][1]:+.2f}) deg; tensions N "
              f"(FE / projected / reduced): {cells}", flush=True)
    print("largest error against the FE tension (N), projected / reduced: "
          + ", ".join(f"{m} {p:.3f} / {r:.3f}" for m, (p, r) in worst.items()))


if __name__ == "__main__":
    main()
