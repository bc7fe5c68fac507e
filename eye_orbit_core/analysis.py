"""``eye-orbit analyze``: plots and a JSON summary of the movements in a bag.

The state series come from the node's ``joint_states`` (Fick angles), else from its gaze
quaternions; movements are detected by :func:`eye_orbit_core.movements.detect`; the commanded
activations are the zero-order-hold history of the bag's commands (docs/offline.md). A node run
with activation dynamics also records ``~/activation_state``: the commands are then the neural
drive, and the activation that drove the muscles is plotted beside them and summarised.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from . import movements
from .bag import BagError, open_bag
from .gaze import fick_angles
from .node_bag import command_timeline, find_topics, log_times, read_commands

__all__ = ["analyze", "command"]

EXIT_INPUT = 2  # a missing or unreadable bag, or one without gaze data


def _series(bag, found, md):
    """Time base and state series: t (s), fick (N,3) rad, los (N,3), tensions {muscle: (N,)}."""
    js, gz = found["joint_states"], found["gaze"]
    if js and bag.topics.get(js):
        data = bag.topics[js]
        t = log_times(data) * 1e-9
        fick = np.array([list(m.position)[:3] for _, m in data], float)
        los = movements.line_of_sight_from_fick(fick)
    elif gz and bag.topics.get(gz):
        data = bag.topics[gz]
        t = log_times(data) * 1e-9
        Rs = Rotation.from_quat([[m.quaternion.x, m.quaternion.y, m.quaternion.z, m.quaternion.w]
                                 for _, m in data]).as_matrix()  # (x, y, z, w), normalized
        fick = np.array([fick_angles(R) for R in Rs])
        los = np.array([R[:, 0] for R in Rs])
    else:
        raise BagError(f"no gaze data (topics ending in /joint_states or /gaze); topics: {sorted(bag.topics)}")
    tensions = {}
    ms, mf = found["muscle_states"], found["muscle_forces"]
    if ms and bag.topics.get(ms):
        data = bag.topics[ms]
        tt = log_times(data) * 1e-9
        names = list(data[0][1].name)
        eff = np.array([list(m.effort) for _, m in data], float)
        tensions = {n: np.interp(t, tt, eff[:, i]) for i, n in enumerate(names)}
    elif mf and bag.topics.get(mf) and md.get("muscles"):
        data = bag.topics[mf]
        tt = log_times(data) * 1e-9
        vals = np.array([list(m.data) for _, m in data], float)
        tensions = {n: np.interp(t, tt, vals[:, i]) for i, n in enumerate(md["muscles"])}
    return t, fick, los, tensions


def _activation_state(bag, found, muscles):
    """(t s, {muscle: (N,)}) from ~/activation_state, or None when the bag has none. The
    message's layout names the muscles only by count; their order is the metadata's."""
    topic = found.get("activation_state")
    data = bag.topics.get(topic) if topic else None
    if not data or not muscles:
        return None
    vals = np.array([list(m.data) for _, m in data], float)
    if vals.ndim != 2 or vals.shape[1] != len(muscles):
        raise BagError(f"{topic} carries {vals.shape[-1] if vals.ndim == 2 else '?'} values per message "
                       f"for {len(muscles)} muscles {muscles}")
    return log_times(data) * 1e-9, {m: vals[:, i] for i, m in enumerate(muscles)}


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
    act_state = _activation_state(bag, found, muscles)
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
    if timeline is not None or act_state is not None:
        fig, ax = plt.subplots(figsize=(7, 4))
        if timeline is not None:
            ts, rows = timeline
            t_end = max(float(t[-1]) if len(t) else 0.0, ts[-1] * 1e-9)
            for i, k in enumerate(muscles):
                ax.step(np.append(ts * 1e-9, t_end), np.append(rows[:, i], rows[-1, i]), where="post",
                        color=f"C{i}", ls="--" if act_state is not None else "-",
                        label=f"{k} drive" if act_state is not None else k)
        if act_state is not None:
            ta, series = act_state
            for i, k in enumerate(muscles):
                ax.plot(ta, series[k], color=f"C{i}", label=f"{k} activation")
        ax.set_xlabel("time (s)"); ax.set_ylabel("activation (-)")
        ax.set_title("neural drive commanded (dashed, zero-order hold) and activation" if act_state is not None
                     else "commanded activations (zero-order hold)")
        ax.grid(True, alpha=0.3); ax.legend(fontsize="small", ncol=2)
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
        "activation_state": None if act_state is None else {
            "topic": found["activation_state"], "samples": int(len(act_state[0])),
            "peak": {m: float(v.max()) for m, v in act_state[1].items()},
            "final": {m: float(v[-1]) for m, v in act_state[1].items()}},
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


def command(args):
    """`eye-orbit analyze`: exit 0, or 2 for input it cannot read."""
    try:
        s = analyze(args.bag, args.out)
    except BagError as e:
        print(f"eye-orbit analyze: error: {e}", file=sys.stderr)
        return EXIT_INPUT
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
    a = s["activation_state"]
    if a:
        print(f"  activation dynamics: {a['samples']} activation states; peak "
              + ", ".join(f"{m} {v:.3f}" for m, v in a["peak"].items()))
    print(f"  {len(s['movements'])} movement(s)")
    for i, m in enumerate(s["movements"], 1):
        print(f"   {i}. {m['direction']:5s} {m['amplitude_deg']:.2f} deg at {m['onset_s']:.3f} s, "
              f"{m['duration_ms']:.0f} ms, peak {m['peak_velocity_deg_s']:.0f} deg/s")
    print(f"  wrote {', '.join(Path(x).name for x in s['plots'].values())} and summary.json to {args.out}")
    return 0

