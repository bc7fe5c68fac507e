"""Offline tools for the node's MCAP logs: ``eye-orbit replay`` and ``eye-orbit analyze``.

Replay re-runs the core (:class:`eye_orbit_core.simulation.Simulation`) with the model
metadata and the accepted activation commands of a bag and compares the gaze it computes with
the logged gaze, so a log is evidence of what the model does (and a regression check of the
core). It relies on the node's logging contract: each accepted (post-clip) command is logged at
the simulation time (ns) of the step start at which it is first applied, and all commands
logged at time t are applied, in log order, before stepping from t to t + dt; the state topics
are logged at the simulation time of the state; a bag starts at t = 0 from rest.

Analyze turns a bag into plots and a JSON summary of the movements in it.

No rclpy import here: bags are read with mcap / mcap-ros2-support, so both tools work in the
plain virtualenv (the ``eye-orbit`` console script).
"""
from __future__ import annotations

import json
import re
import sys
import time
from pathlib import Path

import numpy as np

__all__ = ["OfflineError", "open_bag", "find_topics", "read_commands", "command_timeline", "replay",
           "analyze", "quaternion_angle", "replay_main", "analyze_main"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
EXIT_TOLERANCE = 1   # replay: gaze differs by more than the tolerance
EXIT_INPUT = 2       # unreadable bag, missing metadata, model mismatch, bad command


class OfflineError(Exception):
    """A problem with the input that stops the tool; the message names it."""

    def __init__(self, message, code=EXIT_INPUT):
        super().__init__(message)
        self.code = code


# ----------------------------------------------------------------------------- reading

def _resolve(path):
    """A .mcap file, or a rosbag2 directory holding exactly one .mcap."""
    p = Path(path)
    if p.is_dir():
        files = sorted(p.glob("*.mcap"))
        if len(files) != 1:
            raise OfflineError(f"{p}: a directory must hold exactly one .mcap file, found {len(files)}")
        p = files[0]
    if not p.exists():
        raise OfflineError(f"{p}: no such file")
    if not p.is_file():
        raise OfflineError(f"{p}: not a regular file")
    try:
        with open(p, "rb") as f:
            head = f.read(len(MCAP_MAGIC))
    except OSError as e:
        raise OfflineError(f"{p}: cannot read ({e.strerror})") from None
    if head != MCAP_MAGIC:
        raise OfflineError(f"{p}: not an MCAP file (no MCAP magic at the start; "
                           f"{'empty file' if not head else 'first bytes ' + head.hex()})")
    return p


def open_bag(path):
    """read_bag with clear errors: (resolved path, BagContents)."""
    from .mcap_log import read_bag
    p = _resolve(path)
    try:
        bag = read_bag(p)
    except Exception as e:  # noqa: BLE001 - mcap raises many types; name it
        raise OfflineError(f"{p}: cannot read the MCAP file ({type(e).__name__}: {e})") from None
    return p, bag


def find_topics(topics):
    """The node's topics by suffix (the prefix changes if the node is renamed). Returns
    {'prefix', 'gaze', 'joint_states', 'muscle_states', 'muscle_forces', 'gaze_direction',
    'activations', 'activation': {muscle: topic}, 'diagnostics', 'clock'} (None where absent)."""
    topics = list(topics)
    prefixes = set()
    for suffix in ("/gaze", "/joint_states", "/muscle_states"):
        prefixes |= {t[:-len(suffix)] for t in topics if t.endswith(suffix)}
    if len(prefixes) > 1:
        raise OfflineError(f"state topics of several nodes in one bag (prefixes {sorted(prefixes)}); "
                           "cannot tell which one to use")
    prefix = prefixes.pop() if prefixes else None
    if prefix is None:  # no state topics: take the command topics' prefix
        cands = {t[:-len("/activations")] for t in topics if t.endswith("/activations")}
        cands |= {m.group(1) for t in topics if (m := re.match(r"(.*)/activation/[^/]+$", t))}
        prefix = cands.pop() if len(cands) == 1 else None
    found = {"prefix": prefix, "activation": {}}
    for name in ("gaze", "joint_states", "muscle_states", "muscle_forces", "gaze_direction", "activations"):
        t = f"{prefix}/{name}" if prefix is not None else None
        found[name] = t if t in topics else None
    if prefix is not None:
        for t in topics:
            m = re.fullmatch(re.escape(prefix) + r"/activation/([^/]+)", t)
            if m:
                found["activation"][m.group(1)] = t
    found["diagnostics"] = next((t for t in topics if t == "/diagnostics" or t.endswith("/diagnostics")), None)
    found["clock"] = "/clock" if "/clock" in topics else None
    return found


def read_commands(path, found):
    """Activation commands in log (file) order: [(t_ns, muscle or None, value(s))].

    The file is read record by record (as the recorder wrote it), not per topic, so commands of
    the array and the per-muscle topics at the same time keep their order. Chunks are CRC-checked
    and taken whole, so a truncated file gives the commands of its finished chunks."""
    from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Schema
    from mcap.stream_reader import StreamReader, breakup_chunk
    from mcap_ros2.decoder import DecoderFactory

    wanted = {}
    if found.get("activations"):
        wanted[found["activations"]] = None
    for m, t in found.get("activation", {}).items():
        wanted[t] = m
    out = []
    if not wanted:
        return out
    factory = DecoderFactory()
    schemas, channels, decoders = {}, {}, {}

    def on(rec):
        if isinstance(rec, Schema):
            schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            channels[rec.id] = rec
        elif isinstance(rec, Message):
            ch = channels.get(rec.channel_id)
            if ch is None or ch.topic not in wanted:
                return
            dec = decoders.get(ch.id)
            if dec is None:
                dec = decoders[ch.id] = factory.decoder_for(ch.message_encoding, schemas.get(ch.schema_id))
            msg = dec(rec.data)
            muscle = wanted[ch.topic]
            out.append((int(rec.log_time), muscle, float(msg.data) if muscle else [float(x) for x in msg.data]))

    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f, skip_magic=False, emit_chunks=True).records:
                if isinstance(rec, Chunk):
                    for r in breakup_chunk(rec, validate_crc=True):
                        on(r)
                elif isinstance(rec, (DataEnd, Footer)):
                    break
                else:
                    on(rec)
        except Exception:  # noqa: BLE001 - a truncated file ends anywhere; finished chunks are kept
            pass
    return out


def command_timeline(commands, muscles, start):
    """Zero-order-hold activations after each command time: (times_ns, (K, n) array), starting
    with `start` (the resting activations) at t = 0. Commands with one value per muscle
    (the array topic) must have len(muscles) values."""
    cur = np.array(start, float)
    index = {m: i for i, m in enumerate(muscles)}
    times, rows = [0], [cur.copy()]
    for t, muscle, value in commands:
        if muscle is None:
            if len(value) != len(muscles):
                raise OfflineError(f"activation command at t = {t * 1e-9:.6f} s has {len(value)} values "
                                   f"for {len(muscles)} muscles {muscles}")
            cur[:] = value
        else:
            if muscle not in index:
                raise OfflineError(f"activation command for unknown muscle {muscle!r} at t = {t * 1e-9:.6f} s "
                                   f"(muscles are {muscles})")
            cur[index[muscle]] = value
        if t == times[-1]:
            rows[-1] = cur.copy()
        else:
            times.append(t)
            rows.append(cur.copy())
    return np.array(times, dtype=np.int64), np.array(rows)


def _metadata(bag, p):
    md = bag.eye_orbit()
    if not md:
        names = sorted(bag.metadata) or "none"
        raise OfflineError(f"{p}: no 'eye_orbit' metadata record (metadata records: {names}); "
                           "the bag was not written by the eye_dynamics node's recorder, or the record was lost")
    missing = [k for k in ("model", "parameter_set", "model_hash", "dt") if k not in md]
    if missing:
        raise OfflineError(f"{p}: the eye_orbit metadata lacks {', '.join(missing)}")
    params = md.get("parameters") if isinstance(md.get("parameters"), dict) else {}
    md.setdefault("eye", params.get("eye", "left"))
    return md


def _stamps(series):
    return np.array([t for t, _ in series], dtype=np.int64)


def quaternion_angle(q1, q2):
    """Rotation angle (rad) of q1^-1 q2, quaternions (x, y, z, w), row-wise; sign-agnostic."""
    q1, q2 = np.atleast_2d(q1), np.atleast_2d(q2)
    v1, w1, v2, w2 = q1[:, :3], q1[:, 3], q2[:, :3], q2[:, 3]
    w = w1 * w2 + np.sum(v1 * v2, axis=1)                                 # conj(q1) q2, scalar part
    v = w1[:, None] * v2 - w2[:, None] * v1 - np.cross(v1, v2)             # vector part
    return 2.0 * np.arctan2(np.linalg.norm(v, axis=1), np.abs(w))


def _rotation(q):
    x, y, z, w = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


# ----------------------------------------------------------------------------- replay

def replay(path, tolerance=1e-9, progress=None, log=print):
    """Re-run the bag's model with its commands; compare the gaze at every logged gaze sample.

    Returns a dict (max_difference_rad, worst_time_s, samples, steps, wall_time_s, model,
    parameter_set, eye, dt, model_hash, truncated, ...). Raises OfflineError for input it cannot
    replay (no metadata, other model hash, commands the core refuses)."""
    from eye_orbit_core.simulation import ConvergenceError, Simulation

    p, bag = open_bag(path)
    if bag.truncated:
        log(f"WARNING: {bag.message}; replaying what is there")
    md = _metadata(bag, p)
    found = find_topics(bag.topics)
    if not found["gaze"] or not bag.topics.get(found["gaze"]):
        raise OfflineError(f"{p}: no gaze samples (a topic ending in /gaze with QuaternionStamped messages); "
                           f"topics: {sorted(bag.topics)}")
    dt = float(md["dt"])
    rho = md.get("rho_inf")
    what = (f"model {md['model']!r}, parameter set {md['parameter_set']!r}, eye {md['eye']}, dt {dt:g} s"
            + (f", rho_inf {rho:g}" if rho is not None else ""))
    log(f"replay: {p.name}: rebuilding {what} (resting equilibrium from the cache, or ~30 s on coarse)")
    t0 = time.perf_counter()
    try:
        sim = Simulation(md["model"], md["parameter_set"], eye=md["eye"], dt=dt,
                         rho_inf=None if rho is None else float(rho))
    except Exception as e:  # noqa: BLE001 - config/model errors carry their own message
        raise OfflineError(f"cannot rebuild {what} from the bag's metadata: {e}") from None
    build_s = time.perf_counter() - t0
    if str(md["model_hash"]) != sim.model_hash:
        raise OfflineError(f"model hash mismatch: the bag was recorded with {what} of hash {md['model_hash']}, "
                           f"but rebuilding it here gives hash {sim.model_hash} (the mesh, the parameter file "
                           "or the eye differ from the recording's); not replaying")
    muscles = list(md.get("muscles") or sim.muscles)
    if muscles != sim.muscles:
        raise OfflineError(f"the bag's muscles {muscles} differ from the model's {sim.muscles}")
    commands = read_commands(p, found)

    dt_ns = dt * 1e9
    gaze = bag.topics[found["gaze"]]
    g_t = _stamps(gaze)
    g_q = np.array([[m.quaternion.x, m.quaternion.y, m.quaternion.z, m.quaternion.w] for _, m in gaze])
    g_k = np.rint(g_t / dt_ns).astype(np.int64)
    off = np.abs(g_t - g_k * dt_ns)
    if off.max() > 1e3:  # more than 1 us away from the step grid
        i = int(np.argmax(off))
        raise OfflineError(f"gaze sample at t = {g_t[i] * 1e-9:.9f} s is not on the step grid of dt = {dt:g} s")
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
                raise OfflineError(f"activation command at t = {t_c * 1e-9:.6f} s on "
                                   f"{found['activation'].get(muscle) if muscle else found['activations']}: {e}") from None
            ci += 1
            applied += 1
        try:
            sim.step()
        except ConvergenceError as e:
            raise OfflineError(f"the core did not converge at t = {k * dt:.6f} s: {e}") from None
        if progress:
            progress(k + 1, n_steps)
    run_s = time.perf_counter() - t_run
    diff = quaternion_angle(g_q, sim_q)
    worst = int(np.argmax(diff))
    result = {
        "bag": str(p), "truncated": bag.truncated, "bag_message": bag.message,
        "model": md["model"], "parameter_set": md["parameter_set"], "eye": md["eye"], "dt": dt,
        "rho_inf": sim.rho_inf, "model_hash": sim.model_hash,
        "samples": int(len(diff)), "steps": n_steps, "simulated_s": n_steps * dt,
        "commands_applied": applied, "commands_after_last_gaze": len(commands) - ci,
        "max_difference_rad": float(diff[worst]), "worst_time_s": float(g_t[worst] * 1e-9),
        "rms_difference_rad": float(np.sqrt(np.mean(diff ** 2))),
        "tolerance_rad": float(tolerance), "passed": bool(diff[worst] <= tolerance),
        "recorded_version": str(md.get("version", "")), "version": _version(),
        "build_s": build_s, "wall_time_s": run_s, "wall_time_per_step_ms": 1e3 * run_s / max(n_steps, 1),
    }
    return result


def _version():
    try:
        from importlib.metadata import version
        return version("eye_orbit_ros")
    except Exception:  # noqa: BLE001
        return "unknown"


# ----------------------------------------------------------------------------- analyze

def _series(bag, found, md):
    """Time base and state series: t (s), fick (N,3) rad, los (N,3), tensions {muscle: (N,)}."""
    js, gz = found["joint_states"], found["gaze"]
    if js and bag.topics.get(js):
        data = bag.topics[js]
        t = _stamps(data) * 1e-9
        fick = np.array([list(m.position)[:3] for _, m in data], float)
        from eye_orbit_core.movements import line_of_sight_from_fick
        los = line_of_sight_from_fick(fick)
    elif gz and bag.topics.get(gz):
        from eye_orbit_core.gaze import fick_angles
        data = bag.topics[gz]
        t = _stamps(data) * 1e-9
        Rs = [_rotation(np.array([m.quaternion.x, m.quaternion.y, m.quaternion.z, m.quaternion.w])) for _, m in data]
        fick = np.array([fick_angles(R) for R in Rs])
        los = np.array([R[:, 0] for R in Rs])
    else:
        raise OfflineError(f"no gaze data (topics ending in /joint_states or /gaze); topics: {sorted(bag.topics)}")
    tensions = {}
    ms, mf = found["muscle_states"], found["muscle_forces"]
    if ms and bag.topics.get(ms):
        data = bag.topics[ms]
        tt = _stamps(data) * 1e-9
        names = list(data[0][1].name)
        eff = np.array([list(m.effort) for _, m in data], float)
        tensions = {n: np.interp(t, tt, eff[:, i]) for i, n in enumerate(names)}
    elif mf and bag.topics.get(mf) and md.get("muscles"):
        data = bag.topics[mf]
        tt = _stamps(data) * 1e-9
        vals = np.array([list(m.data) for _, m in data], float)
        tensions = {n: np.interp(t, tt, vals[:, i]) for i, n in enumerate(md["muscles"])}
    return t, fick, los, tensions


def _diagnostics(bag, found):
    """Key/values of the last /diagnostics message and the measured real-time factor in it."""
    topic = found["diagnostics"]
    if not topic or not bag.topics.get(topic):
        return None, None
    msg = bag.topics[topic][-1][1]
    out, rtf = {}, None
    for st in msg.status:
        kv = {v.key: v.value for v in st.values}
        out[st.name or "status"] = {"level": int.from_bytes(st.level, "little") if isinstance(st.level, bytes)
                                    else int(st.level), "message": st.message, "values": kv}
        for k, v in kv.items():
            kl = k.lower()
            if rtf is None and "measured" in kl and ("real" in kl or "rtf" in kl or "factor" in kl):
                try:
                    rtf = float(v)
                except ValueError:
                    pass
    return out, rtf


def analyze(path, out_dir, log=print):
    """Plots and DIR/summary.json for a bag; returns the summary dict."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from eye_orbit_core import movements

    p, bag = open_bag(path)
    if bag.truncated:
        log(f"WARNING: {bag.message}; analysing the finished chunks")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    md = bag.eye_orbit()
    found = find_topics(bag.topics)
    t, fick, los, tensions = _series(bag, found, md)
    speed = np.degrees(movements.speed(t, los))
    moves = movements.detect(t, los, forces=tensions or None)
    muscles = list(md.get("muscles") or found["activation"] or tensions)
    timeline = None
    commands = read_commands(p, found)
    if commands and muscles:
        start = md.get("rest_activations") or [np.nan] * len(muscles)
        timeline = command_timeline(commands, muscles, start)
    all_t = [tt for v in bag.topics.values() for tt, _ in v]
    diag, rtf = _diagnostics(bag, found)

    plots = {}
    fig, ax = plt.subplots(figsize=(7, 4))
    for i, name in enumerate(("yaw (+ left)", "pitch (+ down)", "roll (torsion)")):
        ax.plot(t, np.degrees(fick[:, i]), label=name)
    ax.set_xlabel("time (s)"); ax.set_ylabel("Fick angle (deg)"); ax.set_title(f"gaze, {p.name}")
    ax.grid(True, alpha=0.3); ax.legend()
    plots["gaze_angles"] = _save(fig, out / "gaze_angles.png")
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(t, speed, color="k")
    for mv in moves:
        ax.axvspan(mv["onset_s"], mv["offset_s"], color="C1", alpha=0.2)
    ax.set_xlabel("time (s)"); ax.set_ylabel("line-of-sight speed (deg/s)")
    ax.set_title("angular speed of the line of sight (movements shaded)"); ax.grid(True, alpha=0.3)
    plots["gaze_speed"] = _save(fig, out / "gaze_speed.png")
    if tensions:
        fig, ax = plt.subplots(figsize=(7, 4))
        for k, v in tensions.items():
            ax.plot(t, 1e3 * v, label=k)
        ax.set_xlabel("time (s)"); ax.set_ylabel("muscle tension (mN)"); ax.set_title("muscle tensions")
        ax.grid(True, alpha=0.3); ax.legend()
        plots["muscle_tensions"] = _save(fig, out / "muscle_tensions.png")
    if timeline is not None:
        ts, rows = timeline
        t_end = max(float(t[-1]) if len(t) else 0.0, ts[-1] * 1e-9)
        fig, ax = plt.subplots(figsize=(7, 4))
        for i, k in enumerate(muscles):
            ax.step(np.append(ts * 1e-9, t_end), np.append(rows[:, i], rows[-1, i]), where="post", label=k)
        ax.set_xlabel("time (s)"); ax.set_ylabel("activation (-)"); ax.set_title("commanded activations (zero-order hold)")
        ax.grid(True, alpha=0.3); ax.legend()
        plots["activations"] = _save(fig, out / "activations.png")

    summary = {
        "bag": {"path": str(p), "truncated": bag.truncated, "message": bag.message, "chunks": bag.chunks,
                "duration_s": (max(all_t) - min(all_t)) * 1e-9 if all_t else 0.0,
                "start_s": min(all_t) * 1e-9 if all_t else None, "end_s": max(all_t) * 1e-9 if all_t else None,
                "message_counts": {k: len(v) for k, v in sorted(bag.topics.items())},
                "types": dict(sorted(bag.types.items())), "topics_used": found},
        "model": md,
        "real_time_factor_measured": rtf,
        "last_diagnostics": diag,
        "commands": len(commands),
        "gaze": {"samples": int(len(t)), "max_abs_yaw_deg": float(np.degrees(np.abs(fick[:, 0]).max())) if len(t) else None,
                 "max_abs_pitch_deg": float(np.degrees(np.abs(fick[:, 1]).max())) if len(t) else None,
                 "peak_speed_deg_s": float(speed.max()) if len(t) else None},
        "movements": moves,
        "plots": plots,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=_json_default))
    return summary


def _json_default(o):
    if hasattr(o, "tolist"):
        return o.tolist()
    return str(o)


def _save(fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt
    plt.close(fig)
    return str(path)


# ----------------------------------------------------------------------------- CLI

def _progress_printer():
    last = [0.0]

    def progress(k, n):
        now = time.perf_counter()
        if k == n or now - last[0] >= 1.0:
            last[0] = now
            print(f"  replay: step {k}/{n} ({100.0 * k / max(n, 1):.0f} %)", file=sys.stderr, flush=True)
    return progress


def replay_main(args):
    """`eye-orbit replay`: exit 0 within tolerance, 1 above it, 2 for input it cannot replay."""
    try:
        r = replay(args.bag, tolerance=args.tolerance, progress=_progress_printer())
    except OfflineError as e:
        print(f"eye-orbit replay: error: {e}", file=sys.stderr)
        return e.code
    print(f"replay of {r['bag']}" + ("  (TRUNCATED bag: replayed its finished chunks)" if r["truncated"] else ""))
    print(f"  model {r['model']}, parameter set {r['parameter_set']}, eye {r['eye']}, dt {r['dt']:g} s, "
          f"hash {r['model_hash']}")
    print(f"  {r['steps']} steps ({r['simulated_s']:.4g} s simulated), {r['commands_applied']} commands applied"
          + (f", {r['commands_after_last_gaze']} after the last gaze sample ignored" if r["commands_after_last_gaze"] else ""))
    print(f"  wall time {r['wall_time_s']:.2f} s ({r['wall_time_per_step_ms']:.1f} ms/step; model set-up {r['build_s']:.1f} s)")
    print(f"  gaze samples compared {r['samples']}: largest difference {r['max_difference_rad']:.3e} rad "
          f"at t = {r['worst_time_s']:.4f} s (rms {r['rms_difference_rad']:.3e} rad), tolerance {r['tolerance_rad']:.1e} rad")
    if r["recorded_version"] and r["recorded_version"] != r["version"]:
        print(f"  note: recorded with eye_orbit_ros {r['recorded_version']}, replayed with {r['version']} "
              "(the model hash covers the mesh and parameters, not solver changes)")
    print("  PASS" if r["passed"] else "  FAIL: the replayed gaze differs from the logged gaze by more than the tolerance")
    if args.json:
        Path(args.json).write_text(json.dumps(r, indent=1))
    return 0 if r["passed"] else EXIT_TOLERANCE


def analyze_main(args):
    """`eye-orbit analyze`: exit 0, or 2 for input it cannot read."""
    try:
        s = analyze(args.bag, args.out)
    except OfflineError as e:
        print(f"eye-orbit analyze: error: {e}", file=sys.stderr)
        return e.code
    b = s["bag"]
    md = s["model"]
    print(f"analysis of {b['path']}" + ("  (TRUNCATED bag: finished chunks only)" if b["truncated"] else ""))
    if md:
        print(f"  model {md.get('model')}, parameter set {md.get('parameter_set')}, hash {md.get('model_hash')}, "
              f"dt {md.get('dt')} s")
    else:
        print("  no eye_orbit metadata record")
    print(f"  {b['duration_s']:.4g} s, {sum(b['message_counts'].values())} messages on {len(b['message_counts'])} topics, "
          f"{s['commands']} activation commands")
    if s["real_time_factor_measured"] is not None:
        print(f"  measured real-time factor (last diagnostics) {s['real_time_factor_measured']:.3g}")
    print(f"  {len(s['movements'])} movement(s)")
    for i, m in enumerate(s["movements"], 1):
        print(f"   {i}. {m['direction']:5s} {m['amplitude_deg']:.2f} deg at {m['onset_s']:.3f} s, "
              f"{m['duration_ms']:.0f} ms, peak {m['peak_velocity_deg_s']:.0f} deg/s")
    print(f"  wrote {', '.join(Path(x).name for x in s['plots'].values())} and summary.json to {args.out}")
    return 0

