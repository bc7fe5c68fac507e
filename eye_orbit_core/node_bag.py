"""What a bag of the eye_dynamics node holds, by its logging contract (docs/offline.md).

The node's topics are found by suffix (the prefix changes when the node is renamed); its
accepted activation commands are logged at the simulation time of the step that first applies
them, all commands at time t in log order before the step from t; its ``eye_orbit`` metadata
record names the model that ran. Replay, analysis and the activation player read bags through
this module.
"""
from __future__ import annotations

import re

import numpy as np
from mcap.records import Message

from .bag import BagError, Decoders, file_records

__all__ = ["find_topics", "read_commands", "command_timeline", "model_metadata", "log_times"]


def find_topics(topics):
    """The node's topics by suffix. Returns {'prefix', 'gaze', 'joint_states', 'muscle_states',
    'muscle_forces', 'gaze_direction', 'activations', 'activation_state', 'activation': {muscle:
    topic}, 'diagnostics', 'clock'} (None where absent)."""
    topics = list(topics)
    prefixes = set()
    for suffix in ("/gaze", "/joint_states", "/muscle_states"):
        prefixes |= {t[:-len(suffix)] for t in topics if t.endswith(suffix)}
    if len(prefixes) > 1:
        raise BagError(f"state topics of several nodes in one bag (prefixes {sorted(prefixes)}); "
                       "cannot tell which one to use")
    prefix = prefixes.pop() if prefixes else None
    if prefix is None:  # no state topics: take the command topics' prefix
        cands = {t[:-len("/activations")] for t in topics if t.endswith("/activations")}
        cands |= {m.group(1) for t in topics if (m := re.match(r"(.*)/activation/[^/]+$", t))}
        prefix = cands.pop() if len(cands) == 1 else None
    found = {"prefix": prefix, "activation": {}}
    for name in ("gaze", "joint_states", "muscle_states", "muscle_forces", "gaze_direction", "activations",
                 "activation_state"):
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

    Read record by record as the recorder wrote them, not per topic, so commands of the array
    and the per-muscle topics at the same time keep their order. A truncated file gives the
    commands of its finished chunks."""
    wanted = {}
    if found.get("activations"):
        wanted[found["activations"]] = None
    for m, t in found.get("activation", {}).items():
        wanted[t] = m
    out = []
    if not wanted:
        return out
    decoders = Decoders()
    with open(path, "rb") as f:
        try:
            for rec in file_records(f):
                decoders.note(rec)
                if not isinstance(rec, Message):
                    continue
                ch = decoders.channels.get(rec.channel_id)
                if ch is None or ch.topic not in wanted:
                    continue
                msg = decoders.decode(rec)
                muscle = wanted[ch.topic]
                out.append((int(rec.log_time), muscle, float(msg.data) if muscle else [float(x) for x in msg.data]))
        except Exception:  # noqa: BLE001 - a truncated file ends anywhere; the finished chunks are kept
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
                raise BagError(f"activation command at t = {t * 1e-9:.6f} s has {len(value)} values "
                               f"for {len(muscles)} muscles {muscles}")
            cur[:] = value
        else:
            if muscle not in index:
                raise BagError(f"activation command for unknown muscle {muscle!r} at t = {t * 1e-9:.6f} s "
                               f"(muscles are {muscles})")
            cur[index[muscle]] = value
        if t == times[-1]:
            rows[-1] = cur.copy()
        else:
            times.append(t)
            rows.append(cur.copy())
    return np.array(times, dtype=np.int64), np.array(rows)


def model_metadata(bag, path):
    """The bag's ``eye_orbit`` record, with the keys replay needs (BagError naming what lacks)."""
    md = bag.eye_orbit()
    if not md:
        names = sorted(bag.metadata) or "none"
        raise BagError(f"{path}: no 'eye_orbit' metadata record (metadata records: {names}); "
                       "the bag was not written by the eye_dynamics node's recorder, or the record was lost")
    missing = [k for k in ("model", "parameter_set", "model_hash", "dt") if k not in md]
    if missing:
        raise BagError(f"{path}: the eye_orbit metadata lacks {', '.join(missing)}")
    params = md.get("parameters") if isinstance(md.get("parameters"), dict) else {}
    md.setdefault("eye", params.get("eye", "left"))
    return md


def log_times(series):
    """Log times (ns, int64) of a topic's [(t_ns, msg), ...]."""
    return np.array([t for t, _ in series], dtype=np.int64)
