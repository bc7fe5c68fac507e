"""``eye-orbit replay``: re-run a bag's model with its commands and compare the gaze it logged.

The core (:class:`eye_orbit_core.simulation.Simulation`) is rebuilt from the bag's ``eye_orbit``
metadata and driven with the bag's accepted activation commands, each applied at the step that
first applied it in the recording (:mod:`eye_orbit_core.node_bag`); the gaze it computes is
compared with every logged gaze sample, so a log is evidence of what the model does and a
regression check of the core.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from . import progress as progress_
from .bag import BagError, open_bag
from .node_bag import find_topics, log_times, model_metadata, read_commands

__all__ = ["replay", "quaternion_angle", "command", "EXIT_TOLERANCE", "EXIT_INPUT"]

EXIT_TOLERANCE = 1   # the gaze differs by more than the tolerance
EXIT_INPUT = 2       # unreadable bag, missing metadata, model mismatch, bad command


def quaternion_angle(q1, q2):
    """Rotation angle (rad) of q1^-1 q2, quaternions (x, y, z, w), row-wise; sign-agnostic and
    accurate at small angles (atan2 of the vector and scalar parts)."""
    q1, q2 = np.atleast_2d(q1), np.atleast_2d(q2)
    v1, w1, v2, w2 = q1[:, :3], q1[:, 3], q2[:, :3], q2[:, 3]
    w = w1 * w2 + np.sum(v1 * v2, axis=1)                                 # conj(q1) q2, scalar part
    v = w1[:, None] * v2 - w2[:, None] * v1 - np.cross(v1, v2)             # vector part
    return 2.0 * np.arctan2(np.linalg.norm(v, axis=1), np.abs(w))


def _version():
    """Version of the installed distribution that ships this package (the one the node's
    recorder writes into the bag), 'unknown' when running from a source tree only."""
    from importlib.metadata import packages_distributions, version
    try:
        return version(packages_distributions()[__package__][0])
    except Exception:  # noqa: BLE001 - not installed
        return "unknown"


def _reduced_model(md, rom):
    """The reduced-model file a bag recorded with backend "rom" was run with: `rom` if given, else
    the recorded path, else the shipped one, whichever has the recorded SHA-256."""
    from .reduced.plant import file_sha256, shipped_path
    want = md.get("rom_sha256")
    if rom is not None:
        candidates = [Path(rom)]
    else:
        candidates = [Path(md["rom_file"])] if md.get("rom_file") else []
        try:
            candidates.append(shipped_path(md["model"]))
        except FileNotFoundError:
            pass
    for c in candidates:
        if c.is_file() and (want is None or file_sha256(c) == want):
            return c
    tried = ", ".join(str(c) for c in candidates) or "none"
    raise BagError(f"the bag was run on a reduced model with SHA-256 {want}; no such file here (tried {tried}); "
                   "pass the file with --rom")


def replay(path, tolerance=1e-9, progress=None, log=print, rom=None):
    """Re-run the bag's model with its commands; compare the gaze at every logged gaze sample.
    A bag of backend "rom" is re-run on the same reduced-model file (rom: its path, when it is
    neither where it was recorded nor the shipped one).

    Returns a dict (max_difference_rad, worst_time_s, samples, steps, wall_time_s, model,
    parameter_set, eye, dt, model_hash, truncated, ...). Raises BagError for input it cannot
    replay (no metadata, other model hash, commands the core refuses)."""
    from .simulation import ConvergenceError, Simulation

    p, bag = open_bag(path)
    if bag.truncated:
        log(f"WARNING: {bag.message}; replaying what is there")
    md = model_metadata(bag, p)
    found = find_topics(bag.topics)
    if not found["gaze"] or not bag.topics.get(found["gaze"]):
        raise BagError(f"{p}: no gaze samples (a topic ending in /gaze with QuaternionStamped messages); "
                       f"topics: {sorted(bag.topics)}")
    dt = float(md["dt"])
    rho = md.get("rho_inf")
    # the excitation -> activation filter the node ran with (bags from before it was an option: none)
    dyn = md.get("activation_dynamics")
    what = (f"model {md['model']!r}, parameter set {md['parameter_set']!r}, eye {md['eye']}, dt {dt:g} s"
            + (f", rho_inf {rho:g}" if rho is not None else "")
            + (f", activation dynamics {dyn}" if dyn else ""))
    log(f"replay: {p.name}: rebuilding {what} (resting equilibrium from the cache, or ~30 s on coarse)")
    backend = md.get("backend", "fe")
    kw = {"backend": backend, "rom": _reduced_model(md, rom)} if backend == "rom" else {}
    if kw:
        log(f"replay: backend rom, reduced model {kw['rom']}")
    t0 = time.perf_counter()
    try:
        sim = Simulation(md["model"], md["parameter_set"], eye=md["eye"], dt=dt,
                         rho_inf=None if rho is None else float(rho), activation_dynamics=dyn or None, **kw)
    except Exception as e:  # noqa: BLE001 - config/model errors carry their own message
        raise BagError(f"cannot rebuild {what} from the bag's metadata: {e}") from None
    build_s = time.perf_counter() - t0
    if str(md["model_hash"]) != sim.model_hash:
        raise BagError(f"model hash mismatch: the bag was recorded with {what} of hash {md['model_hash']}, "
                       f"but rebuilding it here gives hash {sim.model_hash} (the mesh, the parameter file "
                       "or the eye differ from the recording's); not replaying")
    muscles = list(md.get("muscles") or sim.muscles)
    if muscles != sim.muscles:
        raise BagError(f"the bag's muscles {muscles} differ from the model's {sim.muscles}")
    commands = read_commands(p, found)

    dt_ns = dt * 1e9
    gaze = bag.topics[found["gaze"]]
    g_t = log_times(gaze)
    g_q = np.array([[m.quaternion.x, m.quaternion.y, m.quaternion.z, m.quaternion.w] for _, m in gaze])
    g_k = np.rint(g_t / dt_ns).astype(np.int64)
    off = np.abs(g_t - g_k * dt_ns)
    if off.max() > 1e3:  # more than 1 us away from the step grid
        i = int(np.argmax(off))
        raise BagError(f"gaze sample at t = {g_t[i] * 1e-9:.9f} s is not on the step grid of dt = {dt:g} s")
    n_steps = int(g_k.max())
    sim_q = np.full_like(g_q, np.nan)
    order = np.argsort(g_k, kind="stable")
    gi, ci, applied = 0, 0, 0
    t_run = time.perf_counter()
    for k in range(n_steps + 1):
        if gi < len(order) and g_k[order[gi]] == k:
            q = sim.outputs()["quaternion_xyzw"]
            while gi < len(order) and g_k[order[gi]] == k:
                sim_q[order[gi]] = q
                gi += 1
        if k == n_steps:
            break
        while ci < len(commands) and commands[ci][0] < (k + 0.5) * dt_ns:
            t_c, muscle, value = commands[ci]
            try:
                sim.set_activations({muscle: value} if muscle else value)
            except (ValueError, KeyError) as e:
                raise BagError(f"activation command at t = {t_c * 1e-9:.6f} s on "
                               f"{found['activation'].get(muscle) if muscle else found['activations']}: {e}") from None
            ci += 1
            applied += 1
        try:
            sim.step()
        except ConvergenceError as e:
            raise BagError(f"the core did not converge at t = {k * dt:.6f} s: {e}") from None
        if progress:
            progress(k + 1, n_steps)
    run_s = time.perf_counter() - t_run
    diff = quaternion_angle(g_q, sim_q)
    worst = int(np.argmax(diff))
    return {
        "bag": str(p), "truncated": bag.truncated, "bag_message": bag.message,
        "model": md["model"], "parameter_set": md["parameter_set"], "eye": md["eye"], "dt": dt,
        "backend": backend, "rom": str(kw["rom"]) if kw else None,
        "rho_inf": sim.rho_inf, "model_hash": sim.model_hash, "activation_dynamics": dyn or None,
        "samples": int(len(diff)), "steps": n_steps, "simulated_s": n_steps * dt,
        "commands_applied": applied, "commands_after_last_gaze": len(commands) - ci,
        "max_difference_rad": float(diff[worst]), "worst_time_s": float(g_t[worst] * 1e-9),
        "rms_difference_rad": float(np.sqrt(np.mean(diff ** 2))),
        "tolerance_rad": float(tolerance), "passed": bool(diff[worst] <= tolerance),
        "recorded_version": str(md.get("version", "")), "version": _version(),
        "build_s": build_s, "wall_time_s": run_s, "wall_time_per_step_ms": 1e3 * run_s / max(n_steps, 1),
    }


def command(args):
    """`eye-orbit replay`: exit 0 within tolerance, 1 above it, 2 for input it cannot replay."""
    bar = progress_.bar("replay: steps")
    try:
        r = replay(args.bag, tolerance=args.tolerance, progress=bar, rom=getattr(args, "rom", None))
    except BagError as e:
        print(f"eye-orbit replay: error: {e}", file=sys.stderr)
        return EXIT_INPUT
    finally:
        bar.close()
    print(f"replay of {r['bag']}" + ("  (TRUNCATED bag: replayed its finished chunks)" if r["truncated"] else ""))
    print(f"  model {r['model']}, parameter set {r['parameter_set']}, eye {r['eye']}, dt {r['dt']:g} s, "
          f"hash {r['model_hash']}, backend {r['backend']}" + (f" ({r['rom']})" if r["rom"] else ""))
    print(f"  {r['steps']} steps ({r['simulated_s']:.4g} s simulated), {r['commands_applied']} commands applied"
          + (f", {r['commands_after_last_gaze']} after the last gaze sample ignored" if r["commands_after_last_gaze"] else ""))
    print(f"  wall time {r['wall_time_s']:.2f} s ({r['wall_time_per_step_ms']:.1f} ms/step; model set-up {r['build_s']:.1f} s)")
    print(f"  gaze samples compared {r['samples']}: largest difference {r['max_difference_rad']:.3e} rad "
          f"at t = {r['worst_time_s']:.4f} s (rms {r['rms_difference_rad']:.3e} rad), tolerance {r['tolerance_rad']:.1e} rad")
    if r["recorded_version"] and r["recorded_version"] != r["version"]:
        print(f"  note: recorded with version {r['recorded_version']}, replayed with {r['version']} "
              "(the model hash covers the mesh and parameters, not solver changes)")
    print("  PASS" if r["passed"] else "  FAIL: the replayed gaze differs from the logged gaze by more than the tolerance")
    if args.json:
        Path(args.json).write_text(json.dumps(r, indent=1))
    return 0 if r["passed"] else EXIT_TOLERANCE
