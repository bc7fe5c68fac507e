"""`eye-orbit rom train` and `eye-orbit rom check`: the FE runs of a reduced model's training set
and of its held-out check, as Dask tasks (tasks.run_cases: one file per finished case, so a
killed run resumes and a re-run re-fits without FE), the fit, and the check's errors, plots and
pass/fail against the targets.

Each case is a task of `run_case` (module level, so Dask can pickle it): a ladder of static
step-activation searches, a static hold, or a trajectory stepped from its start (rest, or the
static equilibrium of its start activations) with the case's activations set before each step.
"""
import json
import os
import platform
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from .. import progress as progress_mod
from .. import tasks
from ..equilibrium import ramp
from ..integrators import ConvergenceError, NewtonSettings
from ..reduced import training_set as ts
from ..reduced.plant import file_sha256
from . import MAX_CUTS

# the targets for a reduced model against the FE (check summary)
TARGETS = {"gaze_rms_deg": 0.1, "gaze_max_deg": 0.3, "final_position_deg": 0.1, "tension_rms_pct": 3.0,
           "tension_max_pct": 8.0, "rest_tension_pct": 1.0, "static_position_deg": 0.2}
STATIC_DEG = 25.0  # check's static positions: +-25 deg on both axes (or the largest reachable)


class RomError(Exception):
    """A rom command that cannot run; the message names the problem."""


# ---------------------------------------------------------------------- the tasks
_SIMULATIONS = {}  # per worker process: a case resets its simulation, which then repeats a fresh one exactly


def _simulation(model, parameter_set, backend="fe", rom=None):
    from ..simulation import Simulation
    key = (model, parameter_set, backend, rom)
    if key not in _SIMULATIONS:
        extra = {} if backend == "fe" else {"backend": backend, "rom": rom}
        _SIMULATIONS.clear()
        _SIMULATIONS[key] = Simulation(model, parameter_set, eye="left", max_cuts=MAX_CUTS, **extra)
    return _SIMULATIONS[key]


HOLD_STEP = 0.05  # largest activation change per load step of a static hold walked from rest


def _hold(sim, activations):
    """Put `sim` at rest in the static equilibrium of `activations`, walked from its rest in
    load steps of at most HOLD_STEP activation (4 load steps from rest to 25 deg yaw ran for
    over 20 minutes on the loaded machine), holding them; returns the state."""
    sim.reset()
    acts = {m: float(activations[m]) for m in sim.muscles}
    steps = max(2, int(np.ceil(max(abs(acts[m] - sim.rest_activations[m]) for m in sim.muscles) / HOLD_STEP)))
    s = sim.state.copy()
    s.t = 0.0
    with sim.model.driven_by(ramp(dict(sim.rest_activations), acts)):
        s = sim.static_solver(NewtonSettings(max_iterations=40, shift_indefinite=True)).solve(s, 1.0, steps=steps)
    s.t = 0.0
    lengths = sim.snapshot()[1]
    sim.restore((s, lengths))
    sim.set_activations(acts)
    return s


def _outputs(sim):
    o = sim.outputs()
    return o["fick"].copy(), [o["muscle_tension"][m] for m in sim.muscles]


def _ladder(sim, case):
    """Step activations walked outward along one semi-axis with the planner's static search,
    until the recti cannot hold a target (OutOfRange): what was reached, and its static states."""
    from ..saccade import OutOfRange, SaccadePlanner, agonist_antagonist
    planner = SaccadePlanner(sim, search=False, tolerance_deg=case.get("tolerance_deg", 0.25))
    d = case["direction"]
    sign = 1.0 if d in ("left", "down") else -1.0
    ag, ant = agonist_antagonist(d, sim.eye)
    out = {"direction": d, "agonist": ag, "antagonist": ant, "rest": dict(sim.rest_activations),
           "targets_deg": [], "k": [], "gaze_deg": [], "states": [], "activations": [], "out_of_range": None}
    for target in case["targets_deg"]:
        try:
            acts = planner.step_activations(sign * target, d)
        except OutOfRange as e:
            out["out_of_range"] = {"target_deg": target, "reason": str(e)}
            break
        s = planner.static_state(acts)  # warm: the search's last solve had these activations
        out["targets_deg"].append(float(target))
        out["k"].append(float(acts[ag] - sim.rest_activations[ag]))
        out["gaze_deg"].append([float(x) for x in np.degrees(sim.model.gaze(s)["fick_rad"][:2])])
        out["states"].append(s)
        out["activations"].append({m: float(a) for m, a in acts.items()})
    out["static_solves"] = planner.static_solves
    return out


def _static(sim, case, keep_state):
    try:
        s = _hold(sim, case["activations"])
    except ConvergenceError as e:
        return {"stopped": {"t_s": 0.0, "reason": str(e)}}
    fick, tension = _outputs(sim)
    return {"fick": fick, "tension": tension, "state": s if keep_state else None, "stopped": None,
            "envelope_warnings": _envelope_warnings(sim)}


def _envelope_warnings(sim):
    return list(sim.envelope_warnings())


def _trajectory(sim, case, keep_states):
    """Step from the case's start under its schedule (zero-order hold over each step, as the node
    does); every step's state (keep_states), gaze, tensions and activations. A step that cannot
    be solved ends the run: what ran is kept, `stopped` says when and why."""
    sched = ts.Schedule(case)
    t0 = time.perf_counter()
    start = sched.start
    if any(abs(start[m] - sim.rest_activations[m]) > 1e-12 for m in sim.muscles):
        try:
            first = _hold(sim, start)
        except ConvergenceError as e:  # no start, no run: listed as stopped at 0 with no steps
            return {"t": np.zeros(0), "fick": np.zeros((0, 3)), "tension": np.zeros((0, len(sim.muscles))),
                    "activation": np.zeros((0, len(sim.muscles))), "iterations": np.zeros(0, int),
                    "states": [] if keep_states else None, "wall_time_s": time.perf_counter() - t0,
                    "stopped": {"t_s": 0.0, "reason": f"the start hold did not converge: {e}"},
                    "envelope_warnings": []}
    else:
        sim.reset()
        first = sim.state.copy()
    rec = {"t": [sim.t], "fick": [], "tension": [], "activation": [], "iterations": [0]}
    fick, tension = _outputs(sim)
    rec["fick"].append(fick)
    rec["tension"].append(tension)
    rec["activation"].append([sim.activations[m] for m in sim.muscles])
    states = [first.copy()] if keep_states else None
    n = int(round(sched.duration / sim.dt))
    stopped, outside = None, []
    for _ in range(n):
        sim.set_activations(sched(sim.t))
        try:
            r = sim.step()
        except ConvergenceError as e:
            stopped = {"t_s": float(sim.t), "reason": str(e)}
            break
        fick, tension = _outputs(sim)
        rec["t"].append(sim.t)
        rec["fick"].append(fick)
        rec["tension"].append(tension)
        rec["activation"].append([sim.activations[m] for m in sim.muscles])
        rec["iterations"].append(r.iterations)
        if keep_states:
            states.append(sim.state.copy())
        warnings = _envelope_warnings(sim)
        if warnings:
            outside.append((float(sim.t), warnings))
    out = {k: np.array(v) for k, v in rec.items()}
    out.update(states=states, stopped=stopped, wall_time_s=time.perf_counter() - t0,
               envelope_warnings=[f"{len(outside)} of {n} steps outside the trained envelope; first at "
                                  f"{outside[0][0] * 1e3:.0f} ms: {'; '.join(outside[0][1])}"] if outside else [])
    return out


def run_case(model, parameter_set, case, backend="fe", rom=None, keep_states=True):
    """One case on a worker (a fresh Simulation of the left eye from the rest cache): a ladder,
    a static hold or a trajectory. Returns plain data (numpy arrays, FE states)."""
    sim = _simulation(model, parameter_set, backend, rom)
    t0 = time.perf_counter()
    if case["kind"] == "ladder":
        out = _ladder(sim, case)
    elif case["kind"] == "hold":
        out = _static(sim, case, keep_states)
    else:
        out = _trajectory(sim, case, keep_states)
    out["muscles"] = list(sim.muscles)
    out["case_wall_time_s"] = time.perf_counter() - t0
    return out


# ---------------------------------------------------------------------- running cases
def _run(cluster, cases, store, what, model, parameter_set, backend="fe", rom=None, keep_states=True, hashes=""):
    """run_cases over a list of case dicts (those in `store` are read, not run); returns
    [(case, result)] in order."""
    keyed = {ts.key(c, [hashes, backend]): c for c in cases}
    kwargs = {k: {"model": model, "parameter_set": parameter_set, "case": c, "backend": backend, "rom": rom,
                  "keep_states": keep_states} for k, c in keyed.items()}
    missing = [k for k in keyed if not tasks.is_stored(store, k)]
    stored = len(kwargs) - len(missing)
    # the ETA is of the cases to run: those read from the store take no time
    bar = progress_mod.bar(f"{what} ({stored} of {len(kwargs)} in the store): Dask tasks done", len(missing))
    try:
        res = tasks.run_cases(run_case, kwargs, store, client=cluster.client() if missing else None,
                              progress=lambda done, total: bar(done - stored, total - stored))
    finally:
        bar.close()
    return [(keyed[k], res[k]) for k in keyed]


def _ladder_dict(ladder_results):
    ladder = {"rest": None}
    for _, r in ladder_results:
        ladder["rest"] = r["rest"]
        ladder[r["direction"]] = {k: r[k] for k in ("targets_deg", "k", "gaze_deg", "agonist", "antagonist",
                                                     "out_of_range", "activations")}
        if not r["targets_deg"]:
            raise RomError(f"the recti cannot hold even {r['out_of_range']['target_deg']} deg {r['direction']}: "
                           f"{r['out_of_range']['reason']}")
    return ladder


def machine():
    """CPU model and core count of this machine (for the ROM's metadata)."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "hostname": platform.node(), "python": sys.version.split()[0]}


def model_hashes(sim):
    """Simulation.model_hash of both eyes (the file is trained on the left and mirrored)."""
    from ..simulation import build_model, load_mesh, model_hash, model_spec
    mesh = model_spec(sim.model_name)["mesh"]
    # a model with cables hashes them too: the right eye's are its own (mirrored) cables
    cables = build_model(sim.model_name, sim.cfg, "right")[2].cable_spec() if sim.model.cables else None
    return {"left": sim.model_hash, "right": model_hash(load_mesh(mesh, "right"), sim.cfg, "right", cables)}


def default_store(out):
    return f"{out}.trajectories"


def train(model, parameter_set, out, store=None, design=None, scheduler=None, workers=None, energy_tol=1e-9,
          max_modes=120, ecsw_tol=1e-4, ecsw_every=20, stretch_tol=1e-4, command=None, stored_only=False,
          client=None, log=print, section_tol=1e-3):
    """Run (or read from the store) the FE cases of `design` and fit a ReducedModel to every state
    they visited; write it to `out` and return it. stored_only: fit on the cases already in the
    store (for a run that has to be stopped; the metadata lists the cases used)."""
    from .. import reduced
    from ..simulation import Simulation
    store = Path(store or default_store(out))
    t_start = time.perf_counter()
    log(f"eye-orbit rom train: model {model}, parameter set {parameter_set}, left eye; store {store}")
    sim = Simulation(model, parameter_set, eye="left")
    design = design or (ts.six_muscle_design() if sim.model.cables else ts.training_design())
    hashes = model_hashes(sim)
    cluster = tasks.Cluster(scheduler, workers, client)
    try:
        ladder_cases = ts.ladder_cases(design)
        if stored_only:
            ladder_res = _stored(ladder_cases, store, hashes)
        else:
            ladder_res = _run(cluster, ladder_cases, store, "step-activation ladder", model, parameter_set,
                              hashes=hashes["left"])
        ladder = _ladder_dict(ladder_res)
        for d in ts.SEMI_AXES:
            oor = ladder[d]["out_of_range"]
            if oor:
                log(f"  {d}: the recti hold up to {ladder[d]['targets_deg'][-1]:g} deg; {oor['target_deg']:g} deg "
                    f"is out of range, saccades there are capped ({oor['reason']})")
        cases = ts.hold_cases(design, ladder)  # cheap: first
        cases += [ts.resolve(c, ladder, sim.eye, sim.muscles) for c in ts.trajectory_cases(design)]
        if stored_only:
            results = _stored(cases, store, hashes)
        else:
            results = _run(cluster, cases, store, "training FE cases", model, parameter_set, hashes=hashes["left"])
    finally:
        cluster.close()
    fe_wall = time.perf_counter() - t_start
    states, acts, used, ecsw_pick = [], [], [], []
    for _, r in ladder_res:
        for s, a in zip(r["states"], r["activations"]):
            ecsw_pick.append(len(states))
            states.append(s)
            acts.append(a)
    for c, r in results:
        used.append(_case_record(c, r))
        if r.get("stopped"):
            # the last states before a failed step can hold nearly inverted elements whose forces
            # dwarf every other snapshot's: ECSW then fits those two elements and nothing else
            log(f"  case {c['label']}: stopped at {r['stopped']['t_s'] * 1e3:.1f} ms ({r['stopped']['reason']}); "
                "not used")
            used[-1]["used"] = False
            continue
        if c["kind"] == "hold":
            if r.get("state") is not None:
                ecsw_pick.append(len(states))
                states.append(r["state"])
                acts.append(c["activations"])
        else:
            first = len(states)  # the start (rest or a static hold) and every step
            states.extend(r["states"])
            acts.extend(dict(zip(r["muscles"], a)) for a in r["activation"])
            ecsw_pick.extend(range(first, len(states), ecsw_every))
    selection = f"the static holds and every {ecsw_every}-th state of each trajectory"
    log(f"eye-orbit rom train: {len(states)} FE states, {len(ecsw_pick)} of them for ECSW ({selection}); fitting")
    meta = {"model_hash": hashes, "trained_eye": "left", "parameter_set": parameter_set, "model": model,
            "rest_activations": dict(sim.rest_activations),
            "training": used, "design": asdict(design), "step_ladder": _ladder_meta(ladder),
            "command": command or "", "machine": machine(), "ecsw_selection": selection}
    bar = progress_mod.bar("ECSW: snapshot contributions", len(ecsw_pick))
    t_fit = time.perf_counter()
    try:
        rom = reduced.train(sim.model.problem, states, sim.rest_state, energy_tol=energy_tol, max_modes=max_modes,
                            ecsw_tol=ecsw_tol, ecsw_states=ecsw_pick, metadata=meta,
                            stretch_regions=sim.model.meshed_muscles,
                            stretch_tol=stretch_tol, activations=acts, progress=bar,
                            sections=_sections(sim, acts), section_tol=section_tol)
    finally:
        bar.close()
    rom.metadata["fit_wall_time_s"] = time.perf_counter() - t_fit
    rom.metadata["fe_wall_time_s"] = fe_wall if not stored_only else None
    rom.metadata["fe_case_wall_time_s"] = float(sum(r.get("case_wall_time_s", 0.0) for _, r in ladder_res + results))
    rom.metadata["wall_time_s"] = time.perf_counter() - t_start
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    rom.save(out)
    m = rom.metadata
    log(f"eye-orbit rom train: wrote {out} ({os.path.getsize(out) / 1e6:.1f} MB): {m['modes']} modes "
        f"(discarded energy {m['energy_discarded']:.2e}), {m['ecsw']['n_elements']} elements + "
        f"{m['ecsw']['n_groups']} groups sampled; FE {m['fe_case_wall_time_s']:.0f} s in the tasks, fit "
        f"{m['fit_wall_time_s']:.0f} s, total {m['wall_time_s']:.0f} s")
    return rom


def _sections(sim, activations):
    """What reduced.train needs to fit each muscle's section weights: its elements, the distal
    nodes its tension is measured before, and its w_a in each training state. Meshed muscles only:
    a cable's tension is exact in the reduced state (it acts on the globe body)."""
    from ..reduced.outputs import region_elements
    m = sim.model
    return {k: (region_elements(m.problem, k), m._distal[k], [m.w_a(k, activations=a) for a in activations])
            for k in m.meshed_muscles}


def _stored(cases, store, hashes):
    """The cases already in the store (those missing are left out)."""
    out = []
    for c in cases:
        r = tasks.load_case(store, ts.key(c, [hashes["left"], "fe"]))
        if r is not None:
            out.append((c, r))
    if not out:
        raise RomError(f"no finished cases in {store}")
    return out


def _ladder_meta(ladder):
    return {k: ({kk: vv for kk, vv in v.items() if kk != "states"} if isinstance(v, dict) and k != "rest" else v)
            for k, v in ladder.items()}


def _case_record(case, result):
    """A training case as the metadata lists it: what ran (its description and activations)."""
    rec = {k: v for k, v in case.items()}
    rec["steps"] = max(0, int(len(result["t"]) - 1)) if "t" in result else 0
    rec["stopped"] = result.get("stopped")
    rec["wall_time_s"] = result.get("case_wall_time_s")
    rec["used"] = True
    return rec


# ---------------------------------------------------------------------- check
def static_cases(ladder, directions=ts.SEMI_AXES):
    """Rest, and 25 deg (or the largest reachable) in each of `directions` as static holds."""
    cases = [{"kind": "hold", "label": "rest", "gaze_deg": [0.0, 0.0], "activations": dict(ladder["rest"])}]
    for axis, (pos, neg) in enumerate((("left", "right"), ("down", "up"))):
        for d, sign in ((pos, 1.0), (neg, -1.0)):
            if d not in directions:
                continue
            gaze = [0.0, 0.0]
            gaze[axis] = sign * STATIC_DEG
            acts, used = ts.step_activations(ladder, gaze)
            cases.append({"kind": "hold", "label": f"static {d}", "gaze_deg": used, "activations": acts})
    return cases


def check(rom_file, out_dir, store=None, design=None, scheduler=None, workers=None, client=None, log=print,
          statics=ts.SEMI_AXES):
    """The held-out FE cases (design: training_set.check_design()) and the same with the ROM:
    errors, plots and a JSON summary in out_dir (check.json); returns the summary."""
    from ..reduced import ReducedModel
    rom_file = os.path.abspath(rom_file)
    if not os.path.isfile(rom_file):
        raise RomError(f"eye-orbit rom check: {rom_file} does not exist (train one with `eye-orbit rom train`)")
    try:
        rom = ReducedModel.load(rom_file)
    except ValueError as e:
        raise RomError(f"eye-orbit rom check: {e}") from None
    meta = rom.metadata
    model, pset, ladder = meta.get("model"), meta.get("parameter_set"), meta.get("step_ladder")
    if not (model and pset and ladder):
        raise RomError(f"eye-orbit rom check: {rom_file} has no model / parameter_set / step_ladder in its metadata "
                       "(not written by `eye-orbit rom train`)")
    design = design or ts.check_design()
    muscles = list(ladder["rest"])
    if {"SO", "IO"} <= set(muscles):  # a six-muscle model: the held-out saccades move the obliques too
        design = ts.for_six_muscles(design)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    store = Path(store or out_dir / "trajectories")
    sha = file_sha256(rom_file)
    cases = [ts.resolve(c, ladder, "left", muscles) for c in ts.trajectory_cases(design)]
    trained = {json.dumps(t.get("profiles") or t.get("knots"), sort_keys=True) for t in meta.get("training", [])}
    for c in cases:
        if json.dumps(c.get("profiles") or c.get("knots"), sort_keys=True) in trained:
            raise RomError(f"eye-orbit rom check: case {c['label']} is in the training set: not held out")
    statics = static_cases(ladder, statics)
    log(f"eye-orbit rom check: {rom_file} (sha256 {sha[:12]}), model {model}, parameter set {pset}; "
        f"{len(cases)} held-out trajectories, {len(statics)} static holds; store {store}")
    cluster = tasks.Cluster(scheduler, workers, client)
    t0 = time.perf_counter()
    try:
        h = meta["model_hash"]["left"]
        fe = _run(cluster, cases + statics, store, "check: FE cases", model, pset, keep_states=False, hashes=h)
        ro = _run(cluster, cases + statics, store, "check: ROM cases", model, pset, backend="rom", rom=rom_file,
                  keep_states=False, hashes=h + sha)
    finally:
        cluster.close()
    summary = compare(fe, ro, muscles, out_dir)
    summary.update({"rom_file": rom_file, "rom_sha256": sha, "model": model, "parameter_set": pset,
                    "design": asdict(design), "statics": [c["label"] for c in statics[1:]],
                    "wall_time_s": time.perf_counter() - t0, "machine": machine(),
                    "rom_modes": rom.r, "rom_sampled": {"elements": int(len(rom.sampling.elements)),
                                                        "groups": int(len(rom.sampling.groups))}})
    with open(out_dir / "check.json", "w") as f:
        json.dump(summary, f, indent=1, default=_json)
    for line in verdict_lines(summary):
        log(line)
    return summary


def _json(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def compare(fe, ro, muscles, out_dir):
    """Errors of the ROM runs against the FE runs (lists of (case, result) in the same order)."""
    gaze_err, tension_err, finals, per_case, statics = [], [], [], [], {}
    for (c, f), (_, r) in zip(fe, ro):
        if c["kind"] == "hold":
            statics[c["label"]] = (c, f, r)
            continue
        entry = {"label": c["label"], "fe_steps": max(0, int(len(f["t"]) - 1)),
                 "rom_steps": max(0, int(len(r["t"]) - 1)),
                 "fe_stopped": f["stopped"], "rom_stopped": r["stopped"],
                 "rom_envelope_warnings": sorted(set(r.get("envelope_warnings", [])))}
        n = min(len(f["t"]), len(r["t"]))
        if n == 0:  # a run that could not start (its start hold failed): nothing to compare
            per_case.append(entry)
            continue
        dg = np.degrees(np.linalg.norm(r["fick"][:n, :2] - f["fick"][:n, :2], axis=1))
        peak = np.max(f["tension"], axis=0)
        dt = np.abs(r["tension"][:n] - f["tension"][:n]) / peak * 100.0
        gaze_err.append(dg)
        tension_err.append(dt.ravel())
        entry.update(gaze_rms_deg=float(np.sqrt(np.mean(dg ** 2))), gaze_max_deg=float(dg.max()),
                     tension_rms_pct=float(np.sqrt(np.mean(dt ** 2))), tension_max_pct=float(dt.max()),
                     fe_wall_time_s=f["wall_time_s"], rom_wall_time_s=r["wall_time_s"])
        if c["kind"] == "saccades":
            entry["final_position_error_deg"] = []
            ends = [s["t0_s"] for s in c["saccades"][1:]] + [c["duration_s"]]
            for t_end in ends:
                i = min(int(round(t_end / (f["t"][1] - f["t"][0]))), n - 1)
                e = float(np.degrees(np.linalg.norm(r["fick"][i, :2] - f["fick"][i, :2])))
                entry["final_position_error_deg"].append(e)
                finals.append(e)
        per_case.append(entry)
        plot_against_fe(f, r, muscles, out_dir / f"{_slug(c['label'])}.png", c["label"])
    g = np.concatenate(gaze_err) if gaze_err else np.zeros(0)
    te = np.concatenate(tension_err) if tension_err else np.zeros(0)
    summary = {"cases": per_case, "targets": TARGETS,
               "gaze_rms_deg": float(np.sqrt(np.mean(g ** 2))) if g.size else None,
               "gaze_max_deg": float(g.max()) if g.size else None,
               "final_position_error_deg": finals,
               "final_position_max_deg": float(max(finals)) if finals else None,
               "tension_rms_pct": float(np.sqrt(np.mean(te ** 2))) if te.size else None,
               "tension_max_pct": float(te.max()) if te.size else None,
               "tension_reference": "per muscle and case: |ROM - FE| / the FE's peak tension of that muscle in that case"}
    c, f, r = statics.pop("rest")
    if f.get("stopped") or r.get("stopped"):
        summary["rest_tension"] = {"error": f"FE {f.get('stopped')}, ROM {r.get('stopped')}"}
    else:
        summary["rest_tension"] = {m: {"fe_N": float(a), "rom_N": float(b), "error_pct": float(100 * (b - a) / a)}
                                   for m, a, b in zip(muscles, f["tension"], r["tension"])}
    summary["static_positions"] = {}
    for label, (c, f, r) in statics.items():
        if f.get("stopped") or r.get("stopped"):
            summary["static_positions"][label] = {"error": f"FE {f.get('stopped')}, ROM {r.get('stopped')}"}
            continue
        summary["static_positions"][label] = {
            "planned_deg": c["gaze_deg"], "fe_deg": [float(x) for x in np.degrees(f["fick"][:2])],
            "rom_deg": [float(x) for x in np.degrees(r["fick"][:2])],
            "error_deg": float(np.degrees(np.linalg.norm(r["fick"][:2] - f["fick"][:2])))}
    summary["pass"] = verdict(summary)
    return summary


def plot_against_fe(fe, rom, muscles, path, title):
    """ROM (dashed) against FE (solid): gaze yaw/pitch and the muscle tensions over time."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(2, 1, figsize=(7, 6.5), sharex=True)
    for i, (name, colour) in enumerate((("yaw", "C0"), ("pitch", "C1"))):
        ax[0].plot(fe["t"] * 1e3, np.degrees(fe["fick"][:, i]), "-", color=colour, label=f"{name} FE")
        ax[0].plot(rom["t"] * 1e3, np.degrees(rom["fick"][:, i]), "--", color=colour, label=f"{name} ROM")
    for j, m in enumerate(muscles):
        ax[1].plot(fe["t"] * 1e3, fe["tension"][:, j] * 1e3, "-", color=f"C{j}", label=f"{m} FE")
        ax[1].plot(rom["t"] * 1e3, rom["tension"][:, j] * 1e3, "--", color=f"C{j}", label=f"{m} ROM")
    ax[0].set_ylabel("gaze (deg; +yaw left, +pitch down)")
    ax[1].set_ylabel("tension (mN)")
    ax[1].set_xlabel("t (ms)")
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(fontsize=7, ncol=4)
    ax[0].set_title(f"ROM (dashed) against FE (solid): {title}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _slug(text):
    return "".join(ch if ch.isalnum() else "_" for ch in text).strip("_")


def verdict(s):
    """Pass/fail per figure (None when the figure could not be measured)."""
    def le(value, target):
        return None if value is None else bool(value <= target)
    rest = s["rest_tension"]
    rest_ok = None if "error" in rest else bool(all(abs(v["error_pct"]) <= TARGETS["rest_tension_pct"]
                                                   for v in rest.values()))
    st = [v for v in s["static_positions"].values()]
    static_ok = (False if any("error" in v for v in st) else
                 bool(all(v["error_deg"] <= TARGETS["static_position_deg"] for v in st)))
    complete = all(not c["fe_stopped"] and not c["rom_stopped"] for c in s["cases"])
    return {"gaze_rms": le(s["gaze_rms_deg"], TARGETS["gaze_rms_deg"]),
            "gaze_max": le(s["gaze_max_deg"], TARGETS["gaze_max_deg"]),
            "final_position": le(s["final_position_max_deg"], TARGETS["final_position_deg"]),
            "tension_rms": le(s["tension_rms_pct"], TARGETS["tension_rms_pct"]),
            "tension_max": le(s["tension_max_pct"], TARGETS["tension_max_pct"]),
            "rest_tensions": rest_ok, "static_positions": static_ok, "all_runs_complete": complete}


def verdict_lines(s):
    p = s["pass"]
    word = {True: "PASS", False: "FAIL", None: "NOT MEASURED"}
    t = TARGETS
    rest = s["rest_tension"]
    rest_worst = None if "error" in rest else max(abs(v["error_pct"]) for v in rest.values())
    st = [v.get("error_deg", float("inf")) for v in s["static_positions"].values()]
    fmt = lambda v, u: "n/a" if v is None else f"{v:.3g} {u}"  # noqa: E731
    return [f"  gaze error RMS      {fmt(s['gaze_rms_deg'], 'deg'):>12} (target <= {t['gaze_rms_deg']} deg): "
            f"{word[p['gaze_rms']]}",
            f"  gaze error max      {fmt(s['gaze_max_deg'], 'deg'):>12} (target <= {t['gaze_max_deg']} deg): "
            f"{word[p['gaze_max']]}",
            f"  final position max  {fmt(s['final_position_max_deg'], 'deg'):>12} (target <= "
            f"{t['final_position_deg']} deg): {word[p['final_position']]}",
            f"  tension error RMS   {fmt(s['tension_rms_pct'], '%'):>12} (target <= {t['tension_rms_pct']} %): "
            f"{word[p['tension_rms']]}",
            f"  tension error max   {fmt(s['tension_max_pct'], '%'):>12} (target <= {t['tension_max_pct']} %): "
            f"{word[p['tension_max']]}",
            f"  rest tensions worst {fmt(rest_worst, '%'):>12} (target <= {t['rest_tension_pct']} %): "
            f"{word[p['rest_tensions']]}",
            f"  static positions    {fmt(max(st) if st else None, 'deg'):>12} (target <= "
            f"{t['static_position_deg']} deg): {word[p['static_positions']]}",
            f"  all runs complete: {'yes' if p['all_runs_complete'] else 'NO'}"]
