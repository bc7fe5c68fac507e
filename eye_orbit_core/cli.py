"""The offline command line: `eye-orbit <command>`."""
import argparse
import json
import sys

import numpy as np


def _range(text):
    """'a:b:step' -> values from a to b inclusive."""
    try:
        a, b, step = (float(x) for x in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected START:STOP:STEP, got {text!r}")
    if step <= 0 or b < a:
        raise argparse.ArgumentTypeError(f"need STOP >= START and STEP > 0, got {text!r}")
    n = int(np.floor((b - a) / step + 1e-9)) + 1
    return a + step * np.arange(n)


def _material_curve(args):
    from .materials import muscle_from_set, MUSCLE_PARAMETER_SETS
    if args.parameter_set not in MUSCLE_PARAMETER_SETS:
        raise SystemExit(f"eye-orbit material-curve: unknown parameter set {args.parameter_set!r}; "
                         f"known: {', '.join(sorted(MUSCLE_PARAMETER_SETS))}")
    if not 0.0 <= args.activation:
        raise SystemExit(f"eye-orbit material-curve: --activation must be >= 0, got {args.activation}")
    mat = muscle_from_set(args.parameter_set)
    rows = [(float(lam), float(mat.uniaxial_nominal_stress(lam, args.activation))) for lam in args.stretch]
    print(f"# muscle law, parameter set {args.parameter_set}, activation w_a = {args.activation:g}")
    print(f"# {'stretch':>10} {'P_fibre_Pa':>16}")
    for lam, P in rows:
        print(f"{lam:12.6f} {P:16.8g}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"parameter_set": args.parameter_set, "activation": args.activation,
                       "stretch": [r[0] for r in rows], "nominal_stress_Pa": [r[1] for r in rows]}, f, indent=1)
    if args.plot:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(5, 3.5))
        ax.plot([r[0] for r in rows], [r[1] for r in rows], "o-")
        ax.set_xlabel("fibre stretch (-)")
        ax.set_ylabel("nominal fibre stress (Pa)")
        ax.set_title(f"{args.parameter_set}, w_a = {args.activation:g}")
        ax.grid(True, alpha=0.3)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
    return 0


def _demo(args):
    from .demo import muscle_block

    def progress(k, n):
        if k % max(1, n // 10) == 0 or k == n:
            print(f"  step {k}/{n}", file=sys.stderr, flush=True)

    print("eye-orbit demo: activated muscle block contracting against an 80 mN load "
          "(static rest, then generalized-alpha dynamics)", flush=True)
    s = muscle_block(duration=args.duration, dt=args.dt, progress=progress)
    keys = ["elements", "dofs", "load_N", "rest_stretch", "final_stretch", "shortening_mm",
            "peak_shortening_velocity_mm_s", "final_muscle_tension_N", "steps", "dt_s",
            "newton_iterations_mean", "newton_iterations_max", "static_solve_s", "wall_time_s",
            "wall_time_per_step_ms"]
    for k in keys:
        v = s[k]
        print(f"  {k:32s} {v:.6g}" if isinstance(v, float) else f"  {k:32s} {v}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(s, f, indent=1)
    return 0


def _mesh(args):
    import os
    from . import eye_geometry as eg
    out = args.out
    ext = os.path.splitext(out)[1].lower()
    if ext not in (".npz", ".vtu"):
        raise SystemExit(f"eye-orbit mesh: --out must end in .npz or .vtu, got {out!r}")
    outdir = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(outdir):
        raise SystemExit(f"eye-orbit mesh: output directory {outdir!r} does not exist")
    print(f"eye-orbit mesh: generating preset {args.preset!r}, {args.eye} eye (gmsh, deterministic)", flush=True)
    mesh = eg.generate(args.preset, eye=args.eye)
    if ext == ".vtu":
        eg.write_vtu(mesh, out)
    else:
        eg.save_npz(mesh, out)
    s = eg.summary(mesh)
    print(f"  nodes {s['nodes']}, elements {s['elements']}")
    for name, n in s["elements_per_region"].items():
        print(f"  {name:16s} {n:7d} elements  {s['region_volume_ml'][name]:8.3f} ml")
    print(f"  radius ratio min {s['radius_ratio_min']:.4f}, mean {s['radius_ratio_mean']:.4f}")
    print(f"  orbit volume {s['orbit_volume_ml']:.2f} ml (tissue {s['tissue_volume_ml']:.2f} ml)")
    print(f"  generation time {s.get('generation_time_s', float('nan')):.1f} s; wrote {out}")
    return 0


def build_parser():
    p = argparse.ArgumentParser(prog="eye-orbit", description="Finite-element eye orbit: offline tools.")
    sub = p.add_subparsers(dest="command", required=True)
    mc = sub.add_parser("material-curve", help="uniaxial fibre stress of the muscle law")
    mc.add_argument("--parameter-set", default="seed")
    mc.add_argument("--activation", type=float, default=0.0, help="w_a (seed) or activation")
    mc.add_argument("--stretch", type=_range, default=_range("0.9:1.3:0.05"), help="START:STOP:STEP")
    mc.add_argument("--json", help="also write the curve to this JSON file")
    mc.add_argument("--plot", help="also plot the curve to this PNG file")
    mc.set_defaults(func=_material_curve)
    d = sub.add_parser("demo", help="run the muscle-block FE demo and print a summary")
    d.add_argument("--duration", type=float, default=0.1, help="simulated time, s")
    d.add_argument("--dt", type=float, default=1e-3, help="time step, s")
    d.add_argument("--json", help="write the summary and time series to this JSON file")
    d.set_defaults(func=_demo)
    me = sub.add_parser("mesh", help="generate the eye-orbit FE mesh (gmsh) and write it")
    me.add_argument("--preset", choices=["coarse", "paper"], default="coarse")
    me.add_argument("--eye", choices=["left", "right"], default="left")
    me.add_argument("--out", required=True, help="output file, .npz or .vtu")
    me.set_defaults(func=_mesh)
    return p


def main(argv=None):
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
