"""The offline command line: `eye-orbit <command>`."""
import argparse
import json
import os
import sys
import time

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
    import os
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


def _status(prefix):
    t0 = time.perf_counter()

    def report(k, n=None):
        tail = f"{k}/{n}" if n else f"{k}"
        print(f"  {prefix} {tail}  ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    return report


def _experiment(args):
    """Dispatch; every single experiment's JSON is stamped with the git commit of the code as
    it was when the experiment started (the tree may change during an hour-long run)."""
    from .experiments import report
    if args.name == "all":
        return _experiment_all(args)
    if args.name == "report":
        return _experiment_report(args)
    commit = getattr(args, "git_commit", None) or report.git_commit()
    run = {"main-sequence": _experiment_main_sequence, "saccade": _experiment_saccade,
           "fat-deformation": _experiment_sweep, "fat-modulus-sweep": _experiment_sweep,
           "pretension-sweep": _experiment_sweep}.get(args.name, _experiment_static)
    path = os.path.join(args.out, f"{args.name}.json")
    try:
        code = run(args)
    except SystemExit as e:
        # a failed run leaves NAME.json saying why (the report shows it as failed, not as
        # "not run"), unless the output directory itself is the problem
        if isinstance(e.code, str) and os.path.isdir(args.out):
            with open(path, "w") as f:
                json.dump({"error": e.code, "model": args.model, "parameter_set": args.parameter_set,
                           "git_commit": commit}, f, indent=1)
        raise
    if code in (0, STOPPED_EARLY):
        report.stamp(path, commit)
    return code


def _experiment_static(args):
    """rest and forced-duction: JSON, XDMF series, and the forced-duction plot."""
    from . import mesh_io
    from .config import ConfigError
    from .model import EyeModel
    try:
        mesh = mesh_io.load(args.model)
        model = EyeModel(mesh, args.parameter_set)
    except (ConfigError, ValueError, FileNotFoundError) as e:
        raise SystemExit(f"eye-orbit experiment: {e}")
    os.makedirs(args.out, exist_ok=True)
    meta = {"experiment": args.name, "model": args.model, "parameter_set": args.parameter_set,
            "elements": mesh.n_elements, "dofs": model.problem.n_dofs}
    print(f"eye-orbit experiment {args.name}: model {args.model} ({mesh.n_elements} tets), "
          f"parameter set {args.parameter_set}", flush=True)
    from .export import SeriesWriter
    if args.name == "rest":
        from .experiments import rest
        result, state = rest.run(model, progress=_status("static solve"))
        with SeriesWriter(os.path.join(args.out, "rest.xdmf"), model.problem) as w:
            w.write(state)
        result = {**meta, **result}
        print("  tensions (N): " + ", ".join(f"{k} {v:.4f}" for k, v in result["muscle_tension_N"].items()))
        print("  gaze (deg, yaw/pitch/roll): " + ", ".join(f"{v:.4f}" for v in result["gaze_deg"]))
        print(f"  targets: {result['meets_targets']}")
    else:
        from .experiments import forced_duction
        result = dict(meta)
        for side in ("nasal", "temporal"):
            with SeriesWriter(os.path.join(args.out, f"forced-duction-{side}.xdmf"), model.problem) as w:
                r = forced_duction.run(model, side, progress=_status(f"{side} load step"), writer=w)
            result[f"stiffness_{side}_Nmm_per_deg"] = r["stiffness_Nmm_per_deg"]
            result[side] = r
            print(f"  {side}: {r['rotation_deg']:.3f} deg under {r['torque_Nmm']:.3f} N*mm -> "
                  f"{r['stiffness_Nmm_per_deg']:.4f} N*mm/deg")
        result["collins_1981_Nmm_per_deg"] = {"nasal": [0.090, 0.192], "temporal": [0.087, 0.135]}
        result["within_collins"] = {
            side: bool(lo <= result[f"stiffness_{side}_Nmm_per_deg"] <= hi)
            for side, (lo, hi) in result["collins_1981_Nmm_per_deg"].items()}
        _plot_forced_duction(result, os.path.join(args.out, "forced-duction.png"))
    path = os.path.join(args.out, f"{args.name}.json")
    with open(path, "w") as f:
        json.dump(result, f, indent=1)
    print(f"  wrote {path} (and .xdmf/.h5 result series for ParaView)")
    return 0


def _load_profile(args):
    """--profile: the ActivationProfile in a saccade.json (key "profile") or a profile's JSON; None
    without the option."""
    if not getattr(args, "profile", None):
        return None
    from .saccade import ActivationProfile
    try:
        with open(args.profile) as f:
            data = json.load(f)
        prof = ActivationProfile.from_dict(data.get("profile", data))
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        raise SystemExit(f"eye-orbit experiment {args.name}: --profile {args.profile}: not an activation profile "
                         f"({type(e).__name__}: {e})")
    prof.info["source"] = os.path.abspath(args.profile)
    return prof


def _experiment_saccade(args):
    import os
    import numpy as np
    from .config import ConfigError
    from .experiments import MAX_CUTS, saccade
    from .saccade import OutOfRange
    from .simulation import Simulation
    if not 0 < args.amplitude <= 40:
        raise SystemExit(f"eye-orbit experiment saccade: --amplitude must be in (0, 40] deg, got {args.amplitude}")
    profile = _load_profile(args)
    try:
        sim = Simulation(args.model, args.parameter_set, dt=args.dt * 1e-3 if args.dt else None,
                         progress=_status("resting equilibrium, static solve"), max_cuts=MAX_CUTS)
    except (ConfigError, ValueError, FileNotFoundError) as e:
        raise SystemExit(f"eye-orbit experiment saccade: {e}")
    os.makedirs(args.out, exist_ok=True)
    print(f"eye-orbit experiment saccade: model {args.model}, parameter set {args.parameter_set}, "
          f"dt {sim.dt * 1e3:g} ms", flush=True)
    from .integrators import ConvergenceError
    try:
        result, series = saccade.run(sim, args.amplitude, args.direction, progress=_every(_status("step"), 10),
                                     profile=profile)
    except (OutOfRange, ConvergenceError) as e:
        raise SystemExit(f"eye-orbit experiment saccade: {e}")
    base = os.path.join(args.out, "saccade")
    with open(base + ".json", "w") as f:
        json.dump(result, f, indent=1)
    cols = ["t_s", "yaw_rad", "pitch_rad", "roll_rad"] + [f"tension_{m}_N" for m in sim.muscles] + \
        [f"activation_{m}" for m in sim.muscles]
    data = np.column_stack([series["t"], series["fick"]] + [series["tension"][m] for m in sim.muscles] +
                           [series["activation"][m] for m in sim.muscles])
    np.savetxt(base + ".csv", data, delimiter=",", header=",".join(cols), comments="", fmt="%.10g")
    _plot_saccade(series, result, base + ".png")
    print(f"  amplitude {result['amplitude_deg']:.2f} deg, duration {result['duration_ms'] or float('nan'):.1f} ms, "
          f"peak velocity {result['peak_velocity_deg_s']:.0f} deg/s, overshoot {result['overshoot_deg']:.2f} deg")
    print("  peak tensions (N): " + ", ".join(f"{k} {v:.3f}" for k, v in result["peak_force_N"].items()))
    print(f"  final gaze (deg): {', '.join(f'{v:.2f}' for v in result['final_gaze_deg'])}")
    print(f"  wrote {base}.json, .csv, .png")
    return _stopped_early(args.name, result)


def _experiment_sweep(args):
    """fat-deformation, fat-modulus-sweep, pretension-sweep: JSON, CSV and a plot each."""
    import csv
    import os
    import numpy as np
    from .config import ConfigError
    from .integrators import ConvergenceError
    from .saccade import OutOfRange
    os.makedirs(args.out, exist_ok=True)
    base = os.path.join(args.out, args.name)
    print(f"eye-orbit experiment {args.name}: model {args.model}, parameter set {args.parameter_set}", flush=True)
    try:
        if args.name == "fat-deformation":
            from .experiments import fat_deformation
            from .simulation import Simulation
            sim = Simulation(args.model, args.parameter_set, progress=_status("resting equilibrium, static solve"))
            result = fat_deformation.run(sim, progress=_status("gaze position"))
            rows = result["points"]
            for band, b in result["bands"].items():
                print(f"  {band} mm behind the sclera: fraction 3D {b['fraction_3d_mean']:.3f}, "
                      f"2D {b['fraction_2d_mean']:.3f} (target {b['target'][0]}-{b['target'][1]})")
        elif args.name == "fat-modulus-sweep":
            from .experiments import fat_modulus_sweep
            result, runs = fat_modulus_sweep.run(args.model, args.parameter_set, args.amplitude, args.direction,
                                                 progress=_status("case"), profile=_load_profile(args))
            rows = [{k: v for k, v in c.items() if not isinstance(v, (dict, list))} for c in result["cases"]]
            for c in result["cases"]:
                print(f"  E {c['intraconal_E_Pa']:.0f} Pa: gaze difference {c['gaze_difference_max_rad']:.2e} rad, "
                      f"fat rotation difference {c['fat_rotation_difference_rad']}")
            _plot_runs({f"E = {E:.0f} Pa": r["series"] for E, r in sorted(runs.items())}, base + ".png",
                       f"fat modulus sweep, {args.model} / {args.parameter_set}")
        else:
            from .experiments import pretension_sweep
            result, series = pretension_sweep.run(args.model, args.parameter_set, args.amplitude, args.direction,
                                                  progress=_status("case"), profile=_load_profile(args))
            rows = result["cases"]
            for c in rows:
                print(f"  SR/IR {c['vertical_pretension_N'] * 1e3:.0f} mN: horizontal "
                      f"{c['horizontal_displacement_deg']:.3f} deg, vertical {c['vertical_displacement_deg']:.3f} deg")
            _plot_runs({f"SR/IR {T * 1e3:.0f} mN": s for T, s in series.items()}, base + ".png",
                       f"pretension sweep, {args.model} / {args.parameter_set}")
    except (ConfigError, ValueError, FileNotFoundError, OutOfRange, ConvergenceError) as e:
        raise SystemExit(f"eye-orbit experiment {args.name}: {e}")
    with open(base + ".json", "w") as f:
        json.dump(result, f, indent=1, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o))
    rows = [{k: (json.dumps(v) if isinstance(v, (dict, list)) else v) for k, v in r.items()} for r in rows]
    with open(base + ".csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"  wrote {base}.json, .csv" + ("" if args.name == "fat-deformation" else ", .png"))
    return _stopped_early(args.name, result)


STOPPED_EARLY = 3  # exit status: the results were written, but a dynamic run stopped early


def _stopped_early(name, result):
    """Exit status of an experiment with this result: 0, or STOPPED_EARLY after saying which
    of its runs stopped, when and why."""
    from .experiments import report
    stops = report.stops(result)
    for st in stops:
        print(f"eye-orbit experiment {name}: STOPPED EARLY at t = {st['t_s'] * 1e3:.1f} ms ({st['reason']}); "
              f"the results are of the part that ran", flush=True)
    return STOPPED_EARLY if stops else 0


def _experiment_main_sequence(args):
    """main-sequence: saccades of 5-30 deg in the four directions against human data."""
    import csv
    import os
    from .config import ConfigError
    from .experiments import MAX_CUTS, main_sequence
    from .simulation import Simulation
    try:
        sim = Simulation(args.model, args.parameter_set, dt=args.dt * 1e-3 if args.dt else None,
                         progress=_status("resting equilibrium, static solve"), max_cuts=MAX_CUTS)
    except (ConfigError, ValueError, FileNotFoundError) as e:
        raise SystemExit(f"eye-orbit experiment main-sequence: {e}")
    if sim.cfg["parameter_set"] == "seed":
        raise SystemExit("eye-orbit experiment main-sequence: the seed set has no saccade planner (its saccade "
                         "is the paper's ramp); use the calibrated set")
    os.makedirs(args.out, exist_ok=True)
    base = os.path.join(args.out, "main-sequence")
    dirs = [args.direction] if args.direction else ["right", "left", "up", "down"]
    amplitudes = args.amplitudes or main_sequence.AMPLITUDES_DEG
    print(f"eye-orbit experiment main-sequence: model {args.model}, parameter set {args.parameter_set}, "
          f"directions {', '.join(dirs)}", flush=True)
    cols = ["direction", "requested_amplitude_deg", "amplitude_deg", "duration_ms", "duration_reference_ms",
            "peak_velocity_deg_s", "peak_agonist_force_N", "overshoot_deg", "pulse_activation", "pulse_s",
            "lands_within_1deg", "duration_ok", "peak_velocity_ok", "no_ringing", "error"]

    def write(result):  # after every case: a stopped run keeps what it finished ("complete": false)
        with open(base + ".json", "w") as f:
            json.dump(result, f, indent=1)
        with open(base + ".csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
            w.writeheader()
            w.writerows(result["cases"])

    result, _ = main_sequence.run(sim, amplitudes=amplitudes, directions=dirs, progress=_status("saccade"),
                                  on_case=write)
    write(result)
    for c in result["cases"]:
        if "error" in c:
            print(f"  {c['direction']:5s} {c['requested_amplitude_deg']:4.0f} deg: {c['error']}")
        else:
            print(f"  {c['direction']:5s} {c['requested_amplitude_deg']:4.0f} deg: {c['amplitude_deg']:5.2f} deg, "
                  f"{c['duration_ms'] or float('nan'):5.1f} ms (ref {c['duration_reference_ms']:.0f}), "
                  f"{c['peak_velocity_deg_s']:4.0f} deg/s (ref {c['velocity_band_deg_s'][0]:.0f}-"
                  f"{c['velocity_band_deg_s'][1]:.0f}), {c['agonist']} {c['peak_agonist_force_N']:.3f} N")
    print(f"  all met: {result['all_met']}")
    _plot_main_sequence(result, base + ".png")
    print(f"  wrote {base}.json, .csv, .png")
    return 0


def _plot_main_sequence(result, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from .experiments.report import peak_velocity_band
    from .saccade import main_sequence_duration
    a = np.linspace(3, 32, 60)
    band = np.array([peak_velocity_band(x) for x in a])
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    ax1.fill_between(a, band[:, 0], band[:, 1], color="0.85", label="human (Bahill 1975, Baloh 1975)")
    ax2.plot(a, main_sequence_duration(a) * 1e3, "k--", label="human: 2.2 ms/deg A + 21 ms")
    for d, mk in zip(("right", "left", "up", "down"), "o^sv"):
        cs = [c for c in result["cases"] if c["direction"] == d and "error" not in c]
        if cs:
            ax1.plot([c["amplitude_deg"] for c in cs], [c["peak_velocity_deg_s"] for c in cs], mk + "-", label=d)
            ax2.plot([c["amplitude_deg"] for c in cs], [c["duration_ms"] or np.nan for c in cs], mk + "-", label=d)
    ax1.set_xlabel("amplitude (deg)")
    ax1.set_ylabel("peak velocity (deg/s)")
    ax2.set_xlabel("amplitude (deg)")
    ax2.set_ylabel("duration (ms, 5 % of peak speed)")
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("main sequence")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _experiment_all(args):
    """`experiment all`: every experiment in turn into one directory, each exactly as its own
    command writes it (the same functions, on a copy of the arguments), then DIR/report.md
    (experiments/report.py). A failed experiment is recorded in the report and the others
    still run; the exit status is then 1."""
    import contextlib
    import copy
    import os
    import traceback
    from .experiments import report
    os.makedirs(args.out, exist_ok=True)
    names = report.EXPERIMENTS
    commit = report.git_commit()  # the code that runs: the tree may change during the run
    results, failed, stopped, t0 = {}, [], [], time.perf_counter()
    for i, name in enumerate(names, 1):
        for f in report.OUTPUTS[name]["data"] + report.OUTPUTS[name]["plots"]:
            with contextlib.suppress(FileNotFoundError):  # an earlier run's files must not stand in for this one's
                os.remove(os.path.join(args.out, f))
        print(f"eye-orbit experiment all: [{i}/{len(names)}] {name} "
              f"(elapsed {time.perf_counter() - t0:.0f} s)", flush=True)
        sub = copy.copy(args)
        sub.name = name
        sub.git_commit = commit
        t1 = time.perf_counter()
        try:
            code = _experiment(sub)
            if code not in (0, STOPPED_EARLY):
                raise SystemExit(f"eye-orbit experiment {name}: exit status {code}")
            with open(os.path.join(args.out, f"{name}.json")) as f:
                results[name] = json.load(f)
            outcome = "done" if code == 0 else "stopped early (results of the part that ran)"
            if code:
                stopped.append(name)
        except (SystemExit, Exception) as e:  # SystemExit, ConvergenceError, OutOfRange, ...
            if isinstance(e, SystemExit):
                msg = e.code if isinstance(e.code, str) else f"eye-orbit experiment {name}: exit status {e.code}"
            else:
                traceback.print_exc()
                msg = f"{type(e).__name__}: {e}"
            results[name] = {"error": msg}
            failed.append(name)
            outcome = f"FAILED ({msg})"
        print(f"eye-orbit experiment all: [{i}/{len(names)}] {name} {outcome} in {time.perf_counter() - t1:.0f} s "
              f"(elapsed {time.perf_counter() - t0:.0f} s)", flush=True)
    meta = {"model": args.model, "parameter_set": args.parameter_set, "amplitude_deg": args.amplitude,
            "direction": args.direction, "dt_ms": args.dt, "git_commit": commit,
            "command": _experiment_all_command(args)}
    path = report.write_report(args.out, results, meta)
    met, judged = report.met_count(results)
    print(f"eye-orbit experiment all: {len(names) - len(failed)}/{len(names)} experiments ran"
          + (f" (failed: {', '.join(failed)})" if failed else "")
          + (f" (stopped early: {', '.join(stopped)})" if stopped else "") + f", {met}/{judged} targets met; "
          f"wrote {path} (total {time.perf_counter() - t0:.0f} s)", flush=True)
    return 1 if failed or stopped else 0


def _experiment_report(args):
    """`experiment report`: DIR/report.md from the experiments' JSON files already in DIR (run
    one by one, or an `experiment all` that was stopped); absent ones are "not run"."""
    from .experiments import report
    if not os.path.isdir(args.out):
        raise SystemExit(f"eye-orbit experiment report: {args.out} is not a directory")
    results, commits = {}, set()
    for name in report.EXPERIMENTS:
        path = os.path.join(args.out, f"{name}.json")
        if not os.path.isfile(path):
            continue
        try:
            with open(path) as f:
                results[name] = json.load(f)
        except (OSError, ValueError) as e:
            results[name] = {"error": f"{path} is unreadable: {e}"}
            continue
        commits.add(results[name].get("git_commit") or "not recorded")
    if not results:
        raise SystemExit(f"eye-orbit experiment report: no experiment JSON in {args.out} "
                         f"(expected {', '.join(n + '.json' for n in report.EXPERIMENTS)})")
    first = next((r for r in results.values() if "error" not in r), {})
    model, pset = first.get("model", args.model), first.get("parameter_set", args.parameter_set)
    meta = {"model": model, "parameter_set": pset,   # what the results were made with, not the defaults
            "git_commit": ", ".join(sorted(commits)),
            "command": " ; ".join(f".venv/bin/eye-orbit experiment {n} --model {model} --parameter-set "
                                  f"{pset} --out {args.out}" for n in results)
            + f" ; .venv/bin/eye-orbit experiment report --out {args.out}"}
    path = report.write_report(args.out, results, meta)
    met, judged = report.met_count(results)
    print(f"eye-orbit experiment report: {len(results)}/{len(report.EXPERIMENTS)} experiments found, "
          f"{met}/{judged} targets met; wrote {path}")
    return 0


def _experiment_all_command(args):
    """The command that regenerates an `experiment all` directory (no dates: deterministic)."""
    import shlex
    cmd = [".venv/bin/eye-orbit", "experiment", "all", "--model", args.model, "--parameter-set",
           args.parameter_set, "--out", args.out, "--amplitude", f"{args.amplitude:g}"]
    if args.direction:
        cmd += ["--direction", args.direction]
    if args.dt:
        cmd += ["--dt", f"{args.dt:g}"]
    return " ".join(shlex.quote(c) for c in cmd)


def _plot_runs(series_by_label, path, title):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    fig, ax = plt.subplots(2, 1, figsize=(6, 6), sharex=True)
    for label, s in series_by_label.items():
        ax[0].plot(s["t"] * 1e3, np.degrees(s["fick"][:, 0]), label=label)
        ax[1].plot(s["t"] * 1e3, np.degrees(s["fick"][:, 1]), label=label)
    ax[0].set_ylabel("horizontal: yaw (deg)")
    ax[1].set_ylabel("vertical: pitch (deg)")
    ax[1].set_xlabel("time (ms)")
    ax[0].set_title(title)
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _every(report, k):
    return lambda i, n: report(i, n) if i % k == 0 or i == n else None


def _plot_saccade(series, result, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from .movements import speed
    t = series["t"] * 1e3
    fig, ax = plt.subplots(4, 1, figsize=(6, 9), sharex=True)
    for i, name in enumerate(("yaw", "pitch", "roll")):
        ax[0].plot(t, np.degrees(series["fick"][:, i]), label=name)
    ax[0].set_ylabel("Fick angle (deg)")
    ax[0].legend()
    ax[1].plot(t, np.degrees(speed(series["t"], series["line_of_sight"])))
    ax[1].set_ylabel("gaze speed (deg/s)")
    for m, v in series["tension"].items():
        ax[2].plot(t, v, label=m)
    ax[2].set_ylabel("tension (N)")
    ax[2].legend(ncol=4)
    for m, v in series["activation"].items():
        ax[3].plot(t, v, label=m)
    ax[3].set_ylabel("activation (-)")
    ax[3].set_xlabel("time (ms)")
    ax[0].set_title(f"saccade, {result['model']} / {result['parameter_set']}: "
                    f"{result['amplitude_deg']:.1f} deg, {result['peak_velocity_deg_s']:.0f} deg/s"
                    + (f" (stopped at {result['stopped']['t_s'] * 1e3:.0f} ms)" if result.get("stopped") else ""))
    for a in ax:
        a.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_forced_duction(result, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for side in ("nasal", "temporal"):
        c = result[side]["force_rotation_curve"]
        ax.plot([abs(p["rotation_deg"]) for p in c], [p["force_N"] * 1e3 for p in c], "o-", label=side)
    ax.set_xlabel("rotation (deg)")
    ax.set_ylabel("limbal force (mN)")
    ax.set_title(f"forced duction, {result['model']} / {result['parameter_set']}")
    ax.legend()
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _fit_passive(args):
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
        fit = fit_passive(lam, force, args.area_mm2 * 1e-6, fixed=fixed)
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
        res = ident.identify(traj, muscles, args.model, args.parameter_set, eye=args.eye, initial=initial,
                             relative=args.relative, progress=_status("simulation"),
                             rest_progress=_status("resting equilibrium of the parameter set, static solve"))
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
    ex.add_argument("--model", default="coarse", choices=["coarse", "paper"], help="mesh preset")
    ex.add_argument("--parameter-set", default="calibrated", help="calibrated, seed, or a YAML path")
    ex.add_argument("--out", required=True, help="output directory")
    ex.add_argument("--profile", default=None,
                    help="saccade, fat-modulus-sweep, pretension-sweep: run this activation profile (a saccade.json "
                         "that `experiment saccade` wrote, or a profile's JSON) instead of planning one")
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
