"""One experiment into a directory, as `eye-orbit experiment NAME` runs it: the experiment,
its NAME.json (stamped with the git commit the run started from), CSV, plots and result
series, progress on stderr, a summary on stdout, and the command's exit status.

A problem with the request or a run that cannot be done raises ExperimentError (the message
names the command and the cause); NAME.json then records the reason, so that the report shows
the experiment as failed rather than as not run.
"""
import contextlib
import csv
import json
import os
from dataclasses import dataclass

from .. import progress as progress_mod
from .. import tasks
from . import plots, report

STOPPED_EARLY = 3  # exit status: the results were written, but a dynamic run stopped early


class ExperimentError(Exception):
    """The experiment could not run or failed; the message says why."""


@dataclass
class Options:
    """What an experiment command is asked for (the command line's options)."""
    name: str
    out: str
    model: str = "coarse"
    parameter_set: str = "calibrated"
    amplitude: float = 14.0          # deg
    direction: str = None            # default: toward the nose
    amplitudes: tuple = None         # main-sequence amplitudes, deg
    dt: float = None                 # ms; default: the parameter set's
    profile: str = None              # path of a saccade.json or a profile's JSON
    git_commit: str = None           # default: the tree's commit when the run starts
    backend: str = "fe"              # fe, or rom: the reduced model (ROM_EXPERIMENTS only)
    rom: str = None                  # the reduced model's file (default: the shipped one)
    scheduler: str = None            # main-sequence: a Dask scheduler's address (default: local cluster)
    workers: int = None              # main-sequence: local cluster worker processes (default: cores)
    activation_dynamics: bool = False  # commands are neural drive, filtered by the set's time constants


# what runs on the reduced model: the dynamic experiments that need no prescribed displacements
# (forced duction pulls the globe by a prescribed rotation, which the reduced basis is not
# trained for) and no FE field (the fat-deformation bands, the sweeps' rebuilt models)
ROM_EXPERIMENTS = ("saccade", "main-sequence")


def check_backend(opts):
    """ExperimentError naming the problem when the backend options do not fit the experiment."""
    if opts.backend not in ("fe", "rom"):
        raise ExperimentError(f"eye-orbit experiment {opts.name}: --backend must be fe or rom, got {opts.backend!r}")
    if opts.backend == "rom" and opts.name not in ROM_EXPERIMENTS:
        raise ExperimentError(f"eye-orbit experiment {opts.name}: runs on the FE model only; --backend rom is for "
                              f"{' and '.join(ROM_EXPERIMENTS)}")
    if opts.rom and opts.backend != "rom":
        raise ExperimentError(f"eye-orbit experiment {opts.name}: --rom {opts.rom} needs --backend rom")


@contextlib.contextmanager
def progress_bar(what, total=None, lazy=False):
    """A progress(k, n=None) for a phase of work, closed when the phase ends. Its clock (the
    ETA) starts with the phase; lazy: for work that may not happen (a rest found in the cache,
    planning when a profile is given), drawn only once the work reports, timed from then."""
    bar = None if lazy else progress_mod.bar(what, total)

    def report_progress(k, n=None):
        nonlocal bar
        if bar is None:
            bar = progress_mod.bar(what, total)
        bar(k, n)

    try:
        yield report_progress
    finally:
        if bar is not None:
            bar.close()


def run(opts):
    """Run experiment opts.name; returns the exit status (0, or STOPPED_EARLY)."""
    check_backend(opts)
    commit = opts.git_commit or report.git_commit()
    runner = {"main-sequence": run_main_sequence, "saccade": run_saccade, "fat-deformation": run_sweep,
              "fat-modulus-sweep": run_sweep, "pretension-sweep": run_sweep}.get(opts.name, run_static)
    path = os.path.join(opts.out, f"{opts.name}.json")
    try:
        code = runner(opts)
    except ExperimentError as e:
        # a failed run leaves NAME.json saying why, unless the output directory itself is the problem
        if os.path.isdir(opts.out):
            with open(path, "w") as f:
                json.dump({"error": str(e), "model": opts.model, "parameter_set": opts.parameter_set,
                           "git_commit": commit}, f, indent=1)
        raise
    if code in (0, STOPPED_EARLY):
        report.stamp(path, commit)
    return code


def stopped_early(name, result):
    """Exit status of an experiment with this result: 0, or STOPPED_EARLY after saying which
    of its runs stopped, when and why."""
    stops = report.stops(result)
    for st in stops:
        print(f"eye-orbit experiment {name}: STOPPED EARLY at t = {st['t_s'] * 1e3:.1f} ms ({st['reason']}); "
              f"the results are of the part that ran", flush=True)
    return STOPPED_EARLY if stops else 0


def load_profile(opts):
    """opts.profile: the ActivationProfile in a saccade.json (key "profile") or a profile's JSON;
    None without one."""
    if not opts.profile:
        return None
    from ..saccade import ActivationProfile
    try:
        with open(opts.profile) as f:
            data = json.load(f)
        prof = ActivationProfile.from_dict(data.get("profile", data))
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        raise ExperimentError(f"eye-orbit experiment {opts.name}: --profile {opts.profile}: not an activation "
                              f"profile ({type(e).__name__}: {e})")
    prof.info["source"] = os.path.abspath(opts.profile)
    return prof


def _simulation(opts, **kw):
    """The Simulation of the request, its resting equilibrium's progress shown."""
    from ..config import ConfigError
    from ..simulation import Simulation
    try:
        with progress_bar("resting equilibrium: static solves", lazy=True) as p:
            return Simulation(opts.model, opts.parameter_set, progress=p, backend=opts.backend, rom=opts.rom,
                              activation_dynamics=opts.activation_dynamics or None, **kw)
    except (ConfigError, ValueError, FileNotFoundError) as e:
        raise ExperimentError(f"eye-orbit experiment {opts.name}: {e}")


def backend_of(sim):
    """What a result records of the backend it ran on (and of the reduced model's file)."""
    d = sim.describe()
    return {k: d[k] for k in ("backend", "rom_file", "rom_sha256", "rom_modes", "activation_dynamics") if k in d}


def _dt(opts):
    return opts.dt * 1e-3 if opts.dt else None


def run_static(opts):
    """rest and forced-duction: JSON, XDMF series, and the forced-duction plot."""
    from ..config import ConfigError
    from ..export import SeriesWriter
    from ..simulation import build_model
    try:
        _, mesh, model = build_model(opts.model, opts.parameter_set)
    except (ConfigError, ValueError, FileNotFoundError) as e:
        raise ExperimentError(f"eye-orbit experiment: {e}")
    os.makedirs(opts.out, exist_ok=True)
    meta = {"experiment": opts.name, "model": opts.model, "parameter_set": opts.parameter_set,
            "elements": mesh.n_elements, "dofs": model.problem.n_dofs}
    print(f"eye-orbit experiment {opts.name}: model {opts.model} ({mesh.n_elements} tets), "
          f"parameter set {opts.parameter_set}", flush=True)
    if opts.name == "rest":
        from . import rest
        with progress_bar("rest: static solves") as p:
            result, state = rest.run(model, progress=p)
        with SeriesWriter(os.path.join(opts.out, "rest.xdmf"), model.problem) as w:
            w.write(state)
        result = {**meta, **result}
        print("  tensions (N): " + ", ".join(f"{k} {v:.4f}" for k, v in result["muscle_tension_N"].items()))
        print("  gaze (deg, yaw/pitch/roll): " + ", ".join(f"{v:.4f}" for v in result["gaze_deg"]))
        print(f"  targets: {result['meets_targets']}")
    else:
        from . import forced_duction
        result = dict(meta)
        for side in ("nasal", "temporal"):
            with SeriesWriter(os.path.join(opts.out, f"forced-duction-{side}.xdmf"), model.problem) as w, \
                    progress_bar(f"forced duction {side}: load steps") as p:
                r = forced_duction.run(model, side, progress=p, writer=w)
            result[f"stiffness_{side}_Nmm_per_deg"] = r["stiffness_Nmm_per_deg"]
            result[side] = r
            print(f"  {side}: {r['rotation_deg']:.3f} deg under {r['torque_Nmm']:.3f} N*mm -> "
                  f"{r['stiffness_Nmm_per_deg']:.4f} N*mm/deg")
        result["collins_1981_Nmm_per_deg"] = {"nasal": [0.090, 0.192], "temporal": [0.087, 0.135]}
        result["within_collins"] = {
            side: bool(lo <= result[f"stiffness_{side}_Nmm_per_deg"] <= hi)
            for side, (lo, hi) in result["collins_1981_Nmm_per_deg"].items()}
        plots.forced_duction(result, os.path.join(opts.out, "forced-duction.png"))
    path = os.path.join(opts.out, f"{opts.name}.json")
    with open(path, "w") as f:
        json.dump(result, f, indent=1)
    print(f"  wrote {path} (and .xdmf/.h5 result series for ParaView)")
    return 0


def run_saccade(opts):
    """saccade: JSON, the CSV time series and a plot."""
    from ..identification import write_trajectory
    from ..integrators import ConvergenceError
    from ..saccade import OutOfRange
    from . import MAX_CUTS, saccade
    if not 0 < opts.amplitude <= 40:
        raise ExperimentError(f"eye-orbit experiment saccade: --amplitude must be in (0, 40] deg, got {opts.amplitude}")
    profile = load_profile(opts)
    sim = _simulation(opts, dt=_dt(opts), max_cuts=MAX_CUTS)
    os.makedirs(opts.out, exist_ok=True)
    print(f"eye-orbit experiment saccade: model {opts.model}, parameter set {opts.parameter_set}, "
          f"dt {sim.dt * 1e3:g} ms, backend {sim.backend}", flush=True)
    try:
        # lazy: the steps' clock starts after the planning, which a given profile skips
        with progress_bar("planning: FE solves", lazy=True) as plan, \
                progress_bar("saccade: time steps", lazy=True) as steps:
            result, series = saccade.run(sim, opts.amplitude, opts.direction, progress=steps, profile=profile,
                                         plan_progress=plan)
    except (OutOfRange, ConvergenceError) as e:
        raise ExperimentError(f"eye-orbit experiment saccade: {e}")
    result["simulation"] = backend_of(sim)
    base = os.path.join(opts.out, "saccade")
    with open(base + ".json", "w") as f:
        json.dump(result, f, indent=1)
    write_trajectory(base + ".csv", series["t"], series["fick"], series["activation"], series["tension"],
                     muscles=sim.muscles)
    plots.saccade(series, result, base + ".png")
    print(f"  amplitude {result['amplitude_deg']:.2f} deg, duration {result['duration_ms'] or float('nan'):.1f} ms, "
          f"peak velocity {result['peak_velocity_deg_s']:.0f} deg/s, overshoot {result['overshoot_deg']:.2f} deg")
    if result.get("post_saccadic_drift_deg") is not None:
        print(f"  post-saccadic drift {result['post_saccadic_drift_deg']:.2f} deg over the "
              f"{1e3 * result['drift_window_s']:.0f} ms after the offset (target: at most 0.3 deg over 300 ms)")
    print("  peak tensions (N): " + ", ".join(f"{k} {v:.3f}" for k, v in result["peak_force_N"].items()))
    print(f"  final gaze (deg): {', '.join(f'{v:.2f}' for v in result['final_gaze_deg'])}")
    print(f"  wrote {base}.json, .csv, .png")
    return stopped_early(opts.name, result)


def run_sweep(opts):
    """fat-deformation, fat-modulus-sweep, pretension-sweep: JSON, CSV and a plot each."""
    from ..config import ConfigError
    from ..integrators import ConvergenceError
    from ..saccade import OutOfRange
    os.makedirs(opts.out, exist_ok=True)
    base = os.path.join(opts.out, opts.name)
    print(f"eye-orbit experiment {opts.name}: model {opts.model}, parameter set {opts.parameter_set}", flush=True)
    try:
        if opts.name == "fat-deformation":
            from . import fat_deformation
            sim = _simulation(opts)
            with progress_bar("fat deformation: gaze positions") as p:
                result = fat_deformation.run(sim, progress=p)
            rows = result["points"]
            for band, b in result["bands"].items():
                print(f"  {band} mm behind the sclera: fraction 3D {b['fraction_3d_mean']:.3f}, "
                      f"2D {b['fraction_2d_mean']:.3f} (target {b['target'][0]}-{b['target'][1]})")
        elif opts.name == "fat-modulus-sweep":
            from . import fat_modulus_sweep
            with progress_bar("fat modulus sweep: cases") as p:
                result, runs = fat_modulus_sweep.run(opts.model, opts.parameter_set, opts.amplitude, opts.direction,
                                                     progress=p, profile=load_profile(opts))
            rows = [{k: v for k, v in c.items() if not isinstance(v, (dict, list))} for c in result["cases"]]
            for c in result["cases"]:
                print(f"  E {c['intraconal_E_Pa']:.0f} Pa: gaze difference {c['gaze_difference_max_rad']:.2e} rad, "
                      f"fat rotation difference {c['fat_rotation_difference_rad']}")
            plots.runs({f"E = {E:.0f} Pa": r["series"] for E, r in sorted(runs.items())}, base + ".png",
                       f"fat modulus sweep, {opts.model} / {opts.parameter_set}")
        else:
            from . import pretension_sweep
            with progress_bar("pretension sweep: cases") as p:
                result, series = pretension_sweep.run(opts.model, opts.parameter_set, opts.amplitude, opts.direction,
                                                      progress=p, profile=load_profile(opts))
            rows = result["cases"]
            for c in rows:
                print(f"  SR/IR {c['vertical_pretension_N'] * 1e3:.0f} mN: horizontal "
                      f"{c['horizontal_displacement_deg']:.3f} deg, vertical {c['vertical_displacement_deg']:.3f} deg")
            plots.runs({f"SR/IR {T * 1e3:.0f} mN": s for T, s in series.items()}, base + ".png",
                       f"pretension sweep, {opts.model} / {opts.parameter_set}")
    except (ConfigError, ValueError, FileNotFoundError, OutOfRange, ConvergenceError) as e:
        raise ExperimentError(f"eye-orbit experiment {opts.name}: {e}")
    with open(base + ".json", "w") as f:
        json.dump(result, f, indent=1, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o))
    rows = [{k: (json.dumps(v) if isinstance(v, (dict, list)) else v) for k, v in r.items()} for r in rows]
    with open(base + ".csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"  wrote {base}.json, .csv" + ("" if opts.name == "fat-deformation" else ", .png"))
    return stopped_early(opts.name, result)


def run_main_sequence(opts):
    """main-sequence: saccades of 5-30 deg in the four directions against human data."""
    from . import MAX_CUTS, main_sequence
    sim = _simulation(opts, dt=_dt(opts), max_cuts=MAX_CUTS)
    if sim.cfg["parameter_set"] == "seed":
        raise ExperimentError("eye-orbit experiment main-sequence: the seed set has no saccade planner (its "
                              "saccade is the paper's ramp); use the calibrated set")
    os.makedirs(opts.out, exist_ok=True)
    base = os.path.join(opts.out, "main-sequence")
    dirs = [opts.direction] if opts.direction else ["right", "left", "up", "down"]
    amplitudes = opts.amplitudes or main_sequence.AMPLITUDES_DEG
    print(f"eye-orbit experiment main-sequence: model {opts.model}, parameter set {opts.parameter_set}, "
          f"directions {', '.join(dirs)}, backend {sim.backend}", flush=True)
    cols = ["direction", "requested_amplitude_deg", "amplitude_deg", "duration_ms", "duration_reference_ms",
            "peak_velocity_deg_s", "peak_agonist_force_N", "overshoot_deg", "post_saccadic_drift_deg", "pulse_activation",
            "pulse_s", "lands_within_1deg", "duration_ok", "peak_velocity_ok", "no_ringing", "drift_ok", "error"]

    def write(result):  # after every case: a stopped run keeps what it finished ("complete": false)
        result["simulation"] = backend_of(sim)
        with open(base + ".json", "w") as f:
            json.dump(result, f, indent=1)
        with open(base + ".csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
            w.writeheader()
            w.writerows(result["cases"])

    # the saccades are independent: Dask tasks, one stored file each (a killed run resumes), each
    # worker with the simulation of the same spec (its rest from the cache this one warmed)
    spec = {"model": opts.model, "parameter_set": opts.parameter_set, "dt": _dt(opts), "max_cuts": MAX_CUTS,
            "backend": opts.backend, "rom": opts.rom, "activation_dynamics": opts.activation_dynamics or None}
    described = sim.describe()
    version = [described["model_hash"], described.get("rom_sha256"), report.git_commit()]
    cluster = tasks.Cluster(opts.scheduler, opts.workers)
    try:
        with progress_bar("main sequence: saccades (Dask tasks done)") as p:
            result = main_sequence.run_tasks(spec, version, amplitudes, dirs,
                                             os.path.join(opts.out, "main-sequence-cases"), cluster, progress=p,
                                             on_case=write)
    except (ConnectionError, ValueError) as e:
        raise ExperimentError(f"eye-orbit experiment main-sequence: {e}")
    finally:
        cluster.close()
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
    plots.main_sequence(result, base + ".png")
    print(f"  wrote {base}.json, .csv, .png")
    return 0
