"""The offline command line: `eye-orbit <command>`."""
import argparse
import json
import os
import sys

import numpy as np


# the model presets (simulation.PRESETS, not imported here: the command line starts without numba)
MODELS = ["coarse", "paper", "coarse6", "paper6"]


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


def _amplitudes(text):
    """'5,10,20' -> (5.0, 10.0, 20.0), each in (0, 40] deg."""
    try:
        vals = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated degrees, got {text!r}")
    if not vals or not all(0 < v <= 40 for v in vals):
        raise argparse.ArgumentTypeError(f"amplitudes must be in (0, 40] deg, got {text!r}")
    return vals


def _material_curve(args):
    from .config import ConfigError, load
    from .materials import muscle_from_set
    from .model import activation_to_wa
    try:
        cfg = load(args.parameter_set)["muscle"]
    except ConfigError as e:
        raise SystemExit(f"eye-orbit material-curve: {e}")
    if not 0.0 <= args.activation <= 1.0:
        raise SystemExit(f"eye-orbit material-curve: --activation must be in [0, 1], got {args.activation}")
    mat = muscle_from_set(args.parameter_set)
    w_a = activation_to_wa(args.activation, cfg)
    rows = [(float(lam), float(mat.uniaxial_nominal_stress(lam, w_a))) for lam in args.stretch]
    print(f"# muscle law, parameter set {args.parameter_set}, activation {args.activation:g} (w_a = {w_a:.6g})")
    print(f"# {'stretch':>10} {'P_fibre_Pa':>16}")
    for lam, P in rows:
        print(f"{lam:12.6f} {P:16.8g}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"parameter_set": args.parameter_set, "activation": args.activation, "w_a": w_a,
                       "stretch": [r[0] for r in rows], "nominal_stress_Pa": [r[1] for r in rows]}, f, indent=1)
    if args.plot:
        from .experiments import plots
        plots.material_curve([r[0] for r in rows], [r[1] for r in rows], args.plot,
                             f"{args.parameter_set}, w_a = {args.activation:g}")
    return 0


def _demo(args):
    from .demo import muscle_block
    from .experiments.run_one import progress_bar
    print("eye-orbit demo: activated muscle block contracting against an 80 mN load "
          "(static rest, then generalized-alpha dynamics)", flush=True)
    with progress_bar("demo: time steps") as progress:
        s = muscle_block(duration=args.duration, dt=args.dt, progress=progress)
    keys = ["elements", "dofs", "load_N", "rest_stretch", "final_stretch", "shortening_mm",
            "peak_shortening_velocity_mm_s", "final_elastic_end_force_N", "steps", "dt_s",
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
    from . import eye_mesher, mesh_io
    out = args.out
    ext = os.path.splitext(out)[1].lower()
    if ext not in (".npz", ".vtu"):
        raise SystemExit(f"eye-orbit mesh: --out must end in .npz or .vtu, got {out!r}")
    outdir = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(outdir):
        raise SystemExit(f"eye-orbit mesh: output directory {outdir!r} does not exist")
    print(f"eye-orbit mesh: generating preset {args.preset!r}, {args.eye} eye (gmsh, deterministic)", flush=True)
    mesh = eye_mesher.generate(args.preset, eye=args.eye)
    if ext == ".vtu":
        mesh_io.write_vtu(mesh, out)
    else:
        mesh_io.save_npz(mesh, out)
    s = mesh_io.summary(mesh)
    print(f"  nodes {s['nodes']}, elements {s['elements']}")
    for name, n in s["elements_per_region"].items():
        print(f"  {name:16s} {n:7d} elements  {s['region_volume_ml'][name]:8.3f} ml")
    print(f"  radius ratio min {s['radius_ratio_min']:.4f}, mean {s['radius_ratio_mean']:.4f}")
    print(f"  orbit volume {s['orbit_volume_ml']:.2f} ml (tissue {s['tissue_volume_ml']:.2f} ml)")
    print(f"  generation time {s.get('generation_time_s', float('nan')):.1f} s; wrote {out}")
    return 0


def _experiment(args):
    """`experiment NAME|all|report` (experiments/run_one.py, run_all.py)."""
    from .experiments import run_all, run_one
    opts = run_one.Options(name=args.name, out=args.out, model=args.model, parameter_set=args.parameter_set,
                           amplitude=args.amplitude, direction=args.direction, amplitudes=args.amplitudes,
                           dt=args.dt, profile=args.profile, backend=args.backend, rom=args.rom,
                           scheduler=args.scheduler, workers=args.workers,
                           activation_dynamics=args.activation_dynamics)
    if args.workers is not None and args.workers < 1:
        raise SystemExit(f"eye-orbit experiment {args.name}: --workers must be at least 1, got {args.workers}")
    run = {"all": run_all.run_all, "report": run_all.rebuild_report}.get(args.name, run_one.run)
    try:
        if args.name == "all":
            run_one.check_backend(opts)  # before any experiment runs (run checks each one itself)
        return run(opts)
    except run_one.ExperimentError as e:
        raise SystemExit(str(e))


def _fit_passive(args):
    from .experiments.run_one import progress_bar
    from .fitting import fit_passive, plot_fit, read_length_tension
    try:
        lam, force = read_length_tension(args.data)
    except (OSError, ValueError) as e:
        raise SystemExit(f"eye-orbit fit-passive: {e}")
    if not args.area_mm2 > 0:
        raise SystemExit(f"eye-orbit fit-passive: --area-mm2 must be > 0, got {args.area_mm2}")
    fixed = {}
    for item in args.fix or []:
        try:
            k, v = item.split("=")
            fixed[k] = float(v)
        except ValueError:
            raise SystemExit(f"eye-orbit fit-passive: --fix takes NAME=VALUE, got {item!r}")
    try:
        with progress_bar("fit: model evaluations") as progress:
            fit = fit_passive(lam, force, args.area_mm2 * 1e-6, fixed=fixed, progress=progress)
    except ValueError as e:
        raise SystemExit(f"eye-orbit fit-passive: {e}")
    print(f"# passive fit of {len(lam)} points, reference cross-section {args.area_mm2:g} mm^2")
    for k, v in fit.params.items():
        print(f"  {k:6s} = {v:.6g} +- {fit.std_errors[k]:.2g}" + ("  (fixed)" if k in fixed else ""))
    print(f"  rms residual {fit.rms_residual_N * 1e3:.4g} mN")
    if args.plot:
        plot_fit(fit, args.plot)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"params": fit.params, "std_errors": fit.std_errors, "rms_residual_N": fit.rms_residual_N,
                       "area_m2": fit.area}, f, indent=1)
    return 0


def _identify_pretension(args):
    """`identify-pretension`: rectus pretensions from a recorded trajectory (identification.py)."""
    import os
    from . import identification as ident
    from .config import ConfigError, load
    from .experiments.run_one import progress_bar
    from .integrators import ConvergenceError
    name = "eye-orbit identify-pretension"
    try:
        muscles = ident.parse_muscles(args.muscles)
        initial = ident.parse_initial(args.initial, muscles) if args.initial else None
        load(args.parameter_set)  # fail before reading a long file or building the model
        traj = ident.read_trajectory(args.trajectory)
        if args.t_end is not None:
            if not args.t_end > 0:
                raise ValueError(f"--t-end must be > 0 ms, got {args.t_end:g}")
            traj = traj.window(traj.t[0] + args.t_end * 1e-3)
    except (ConfigError, ValueError) as e:
        raise SystemExit(f"{name}: {e}")
    if args.json and not os.path.isdir(os.path.dirname(os.path.abspath(args.json))):
        raise SystemExit(f"{name}: --json: directory {os.path.dirname(os.path.abspath(args.json))!r} does not exist")
    print(f"{name}: {', '.join(muscles)} from {args.trajectory} ({len(traj)} samples, "
          f"{traj.t[0] * 1e3:g}-{traj.t[-1] * 1e3:g} ms), model {args.model}, parameter set {args.parameter_set}",
          flush=True)
    try:
        with progress_bar("resting equilibrium of the parameter set: static solves", lazy=True) as rest_progress, \
                progress_bar("identification: simulations", lazy=True) as progress:
            res = ident.identify(traj, muscles, args.model, args.parameter_set, eye=args.eye, initial=initial,
                                 relative=args.relative, progress=progress, rest_progress=rest_progress)
    except (ConfigError, ValueError, FileNotFoundError, ConvergenceError) as e:
        raise SystemExit(f"{name}: {e}")
    for m in muscles:
        s = res.sensitivity_deg_per_mN[m]
        print(f"  {m}: {res.estimate_mN[m]:8.3f} mN (from {res.initial_mN[m]:.3f}), standard error "
              f"{res.std_error_mN[m]:.3g} mN, {res.std_error_per_noise_mN[m]:.3g} mN per 0.01 deg of noise; "
              f"sensitivity yaw/pitch/roll {s['yaw']:.2e}/{s['pitch']:.2e}/{s['roll']:.2e} deg/mN")
    print(f"  Jacobian condition (unit columns) {res.jacobian_condition:.3g}; residual RMS "
          f"{res.residual_rms_deg:.3g} deg (start {res.initial_residual_rms_deg:.3g} deg)")
    print(f"  {'converged' if res.converged else 'NOT converged'} ({res.message}) after {res.iterations} iteration(s), "
          f"{res.simulations} simulations, {res.rest_solves} rest solves, wall time {res.wall_time_s:.0f} s")
    if res.clipped_activation_samples:
        print(f"  warning: {res.clipped_activation_samples} activation value(s) clipped to [0, 1] at the estimate")
    if max(abs(v) for v in res.start_gaze_deg[:2]) > 0.5:
        print(f"  warning: the first sample looks at {res.start_gaze_deg[0]:.2f}/{res.start_gaze_deg[1]:.2f} deg "
              "(yaw/pitch), not primary: the formulation takes it as the rest")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"trajectory": str(args.trajectory), "model": args.model, "parameter_set": args.parameter_set,
                       "eye": args.eye, **res.to_dict()}, f, indent=1)
        print(f"  wrote {args.json}")
    return 0 if res.converged else 1


def _rom(args):
    """`rom train` / `rom check` (experiments/rom.py)."""
    from .config import ConfigError
    from .experiments import rom
    name = f"eye-orbit rom {args.rom_command}"
    if args.workers is not None and args.workers < 1:
        raise SystemExit(f"{name}: --workers must be at least 1, got {args.workers}")
    if args.store and os.path.exists(args.store) and not os.path.isdir(args.store):
        raise SystemExit(f"{name}: --store {args.store!r} is a file, not a directory")
    try:
        if args.rom_command == "train":
            outdir = os.path.dirname(os.path.abspath(args.out))
            if not os.path.isdir(outdir):
                raise SystemExit(f"{name}: --out: directory {outdir!r} does not exist")
            if not args.out.endswith(".npz"):
                raise SystemExit(f"{name}: --out must end in .npz, got {args.out!r}")
            for opt in ("energy_tol", "ecsw_tol", "section_tol"):
                if not 0 < getattr(args, opt) < 1:
                    raise SystemExit(f"{name}: --{opt.replace('_', '-')} must be in (0, 1), got {getattr(args, opt)}")
            if args.ecsw_every < 1 or args.max_modes < 1:
                raise SystemExit(f"{name}: --ecsw-every and --max-modes must be at least 1")
            from .reduced.training_set import Design, six_muscle_design
            from .simulation import model_spec
            six = model_spec(args.model)["obliques"]
            saccade_ms = args.saccade_ms if args.saccade_ms is not None else (100.0 if six else 120.0)
            random_ms = args.random_ms if args.random_ms is not None else (150.0 if six else 200.0)
            design = (six_muscle_design if six else Design)(saccade_s=saccade_ms * 1e-3,
                                                            random_sequences=args.random_sequences,
                                                            random_s=random_ms * 1e-3)
            rom.train(args.model, args.parameter_set, args.out, store=args.store, design=design,
                      scheduler=args.scheduler, workers=args.workers, energy_tol=args.energy_tol,
                      max_modes=args.max_modes, ecsw_tol=args.ecsw_tol, ecsw_every=args.ecsw_every,
                      command=" ".join(["eye-orbit"] + sys.argv[1:]), stored_only=args.stored_only,
                      section_tol=args.section_tol)
            return 0
        from .reduced.training_set import check_design
        statics = tuple(d for d in args.statics.split(",") if d)
        if not set(statics) <= {"left", "right", "up", "down"}:
            raise SystemExit(f"{name}: --statics takes directions among left,right,up,down, got {args.statics!r}")
        design = check_design(args.saccades, args.eccentric, args.random_sequences, args.saccade_ms * 1e-3,
                              args.random_ms * 1e-3)
        summary = rom.check(args.file, args.out, store=args.store, design=design, scheduler=args.scheduler,
                            workers=args.workers, statics=statics)
        return 0 if all(v for v in summary["pass"].values()) else 1
    except (rom.RomError, ConfigError, ValueError, ConnectionError) as e:
        raise SystemExit(f"{name}: {e}")


def build_parser():
    p = argparse.ArgumentParser(prog="eye-orbit", description="Finite-element eye orbit: offline tools.")
    sub = p.add_subparsers(dest="command", required=True)
    mc = sub.add_parser("material-curve", help="uniaxial fibre stress of the muscle law")
    mc.add_argument("--parameter-set", default="seed")
    mc.add_argument("--activation", type=float, default=0.0,
                    help="activation in [0, 1]: w_a itself for seed, mapped to w_a for calibrated")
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
    ex = sub.add_parser("experiment", help="run an experiment on the eye model")
    ex.add_argument("name", choices=["rest", "forced-duction", "saccade", "fat-deformation", "fat-modulus-sweep",
                                     "pretension-sweep", "main-sequence", "all", "report"])
    ex.add_argument("--amplitude", type=float, default=14.0, help="saccade amplitude, deg (calibrated set)")
    ex.add_argument("--direction", choices=["left", "right", "up", "down"], default=None,
                    help="saccade direction in the orbit frame (default: toward the nose)")
    ex.add_argument("--amplitudes", type=_amplitudes, default=None,
                    help="main-sequence amplitudes, deg, comma-separated (default 5,10,14,20,30)")
    ex.add_argument("--dt", type=float, default=None, help="time step, ms (default: the parameter set's)")
    ex.add_argument("--model", default="coarse", choices=MODELS,
                    help="model preset: a mesh, with the oblique cables for coarse6 / paper6")
    ex.add_argument("--parameter-set", default="calibrated", help="calibrated, seed, or a YAML path")
    ex.add_argument("--out", required=True, help="output directory")
    ex.add_argument("--profile", default=None,
                    help="saccade, fat-modulus-sweep, pretension-sweep: run this activation profile (a saccade.json "
                         "that `experiment saccade` wrote, or a profile's JSON) instead of planning one")
    ex.add_argument("--backend", choices=["fe", "rom"], default="fe",
                    help="fe: the FE model (the reference); rom: its reduced model (saccade and main-sequence)")
    ex.add_argument("--rom", default=None, help="with --backend rom: the reduced model's file (default: the "
                                                  "shipped one for --model)")
    ex.add_argument("--activation-dynamics", action="store_true",
                    help="the commands (the planner's profiles) are neural drive, filtered into activation by the "
                         "parameter set's time constants (docs/activation.md)")
    ex.add_argument("--scheduler", default=None, help="main-sequence: address of a Dask scheduler (default: "
                                                     "$DASK_SCHEDULER_ADDRESS, else a local cluster)")
    ex.add_argument("--workers", type=int, default=None,
                    help="main-sequence: local cluster worker processes (default: cores)")
    ex.set_defaults(func=_experiment)
    fp = sub.add_parser("fit-passive", help="fit the passive muscle law to length-tension data")
    fp.add_argument("data", help="CSV with columns stretch, force_N")
    fp.add_argument("--area-mm2", type=float, default=15.0, help="reference cross-section, mm^2")
    fp.add_argument("--fix", action="append", help="hold a parameter, e.g. --fix beta=1")
    fp.add_argument("--plot", help="PNG of data and fit")
    fp.add_argument("--json", help="write the fitted parameters here")
    fp.set_defaults(func=_fit_passive)
    rp = sub.add_parser("replay", help="re-run the core with a bag's activations; compare with its logged gaze")
    rp.add_argument("bag", help="MCAP file written by the node (or a directory holding one)")
    rp.add_argument("--tolerance", type=float, default=1e-9, help="largest allowed gaze difference, rad (default 1e-9)")
    rp.add_argument("--json", help="write the result to this JSON file")
    rp.add_argument("--rom", help="the reduced-model file of a bag run on backend rom, when it is neither where "
                    "it was recorded nor the shipped one (its SHA-256 must match the bag's)")
    rp.set_defaults(func=_offline("replay"))
    an = sub.add_parser("analyze", help="plots and a JSON summary of the movements in a bag")
    an.add_argument("bag", help="MCAP file written by the node (or a directory holding one)")
    an.add_argument("--out", required=True, help="output directory (created)")
    an.set_defaults(func=_offline("analysis"))
    ip = sub.add_parser("identify-pretension",
                        help="estimate rectus pretensions from a recorded trajectory (nonlinear least squares)")
    ip.add_argument("trajectory", help="CSV as `experiment saccade` writes it: t_s, yaw_rad, pitch_rad, roll_rad, "
                                       "activation_<m> (the activations relative to the first sample drive the fit)")
    ip.add_argument("--model", default="coarse", choices=["coarse", "paper"], help="mesh preset")
    ip.add_argument("--parameter-set", default="calibrated", help="calibrated, seed, or a YAML path")
    ip.add_argument("--muscles", default="SR,IR", help="recti to identify, e.g. SR,IR or LR,MR,SR,IR")
    ip.add_argument("--initial", help="starting pretensions, mN: 90,110 (in --muscles order) or SR=90,IR=110 "
                                      "(default: the parameter set's)")
    ip.add_argument("--eye", choices=["left", "right"], default="left", help="the recorded eye")
    ip.add_argument("--t-end", type=float, default=None, help="fit window: the first T ms only (default: all)")
    ip.add_argument("--relative", action="store_true",
                    help="fit the angles relative to their first sample (the movement only, not the resting gaze)")
    ip.add_argument("--json", help="write the estimates and statistics to this JSON file")
    ip.set_defaults(func=_identify_pretension)
    ro = sub.add_parser("rom", help="train a reduced model from FE runs, or check one against held-out FE runs")
    rsub = ro.add_subparsers(dest="rom_command", required=True)
    rt = rsub.add_parser("train", help="run the designed FE training set (Dask tasks) and fit a reduced model")
    rc = rsub.add_parser("check", help="held-out FE runs and the same with the ROM: errors, plots, pass/fail")
    rc.add_argument("file", help="a reduced model (.npz) that `eye-orbit rom train` wrote")
    rt.add_argument("--model", default="coarse", choices=MODELS,
                    help="model preset (coarse6 / paper6: with the oblique cables, and the six-muscle training set)")
    rt.add_argument("--parameter-set", default="calibrated", help="calibrated, seed, or a YAML path")
    rt.add_argument("--out", required=True, help="the reduced model file to write (.npz)")
    rt.add_argument("--saccade-ms", type=float, default=None,
                    help="time from one saccade to the next (default 120; 100 for a six-muscle model)")
    rt.add_argument("--random-sequences", type=int, default=2, help="band-limited random sequences (default 2)")
    rt.add_argument("--random-ms", type=float, default=None,
                    help="length of each random sequence (default 200; 150 for a six-muscle model)")
    rt.add_argument("--energy-tol", type=float, default=1e-9, help="POD: discarded energy fraction (default 1e-9)")
    rt.add_argument("--max-modes", type=int, default=120, help="POD: at most this many modes (default 120)")
    rt.add_argument("--ecsw-tol", type=float, default=1e-4, help="ECSW: relative fit tolerance (default 1e-4)")
    rt.add_argument("--section-tol", type=float, default=1e-3,
                    help="tension section weights: relative fit tolerance (default 1e-3)")
    rt.add_argument("--ecsw-every", type=int, default=20,
                    help="ECSW on the static holds and every Nth trajectory state (memory: one row block per "
                         "snapshot; default 20)")
    rt.add_argument("--stored-only", action="store_true",
                    help="fit on the cases already in the store, run no FE (the metadata lists the cases used)")
    rc.add_argument("--out", required=True, help="output directory (created): check.json and plots")
    rc.add_argument("--saccades", type=int, default=2, help="held-out out-and-back saccades, 0-2 (default 2)")
    rc.add_argument("--eccentric", type=int, default=1, help="held-out saccades between eccentric positions, 0-1 "
                                                            "(default 1)")
    rc.add_argument("--random-sequences", type=int, default=1, help="held-out random sequences (default 1)")
    rc.add_argument("--saccade-ms", type=float, default=120.0, help="time from one saccade to the next (default 120)")
    rc.add_argument("--random-ms", type=float, default=200.0, help="length of the random sequence (default 200)")
    rc.add_argument("--statics", default="left,right,up,down",
                    help="static positions at 25 deg (or the largest reachable) in these directions (default all 4)")
    for q in (rt, rc):
        q.add_argument("--store", default=None, help="one file per finished FE case (default: next to --out: "
                                                     "FILE.trajectories/ for train, OUT/trajectories/ for check)")
        q.add_argument("--scheduler", default=None, help="address of a Dask scheduler (default: "
                                                         "$DASK_SCHEDULER_ADDRESS, else a local cluster)")
        q.add_argument("--workers", type=int, default=None, help="local cluster: worker processes (default: cores)")
        q.set_defaults(func=_rom)
    return p


def _offline(module):
    """The command of a bag tool (eye_orbit_core.replay, .analysis), imported only when used:
    the mcap readers and matplotlib are not needed by the other commands."""
    def run(args):
        import importlib
        return importlib.import_module(f"{__package__}.{module}").command(args)
    return run


def main(argv=None):
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
