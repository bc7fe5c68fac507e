"""Saccade metrics from a gaze time series: what oculomotor papers report (amplitude,
duration, peak velocity) measured the way they measure it.

Speed is the angular speed of the line of sight (the angle between successive line-of-sight
vectors over the time step), so horizontal, vertical and oblique movements are treated alike.
A movement starts and ends where the speed crosses THRESHOLD x its peak (5 % of peak, a common
choice in the main-sequence literature, e.g. Baloh et al. 1975 use a velocity criterion);
amplitude is the angle between the lines of sight at onset and offset.
"""
import numpy as np

THRESHOLD = 0.05       # fraction of the movement's peak speed
MIN_PEAK_DEG_S = 20.0  # slower movements are drift, not saccades
# post-saccadic drift is measured over this window after the offset; a saccade should hold its
# end within 0.3 deg over it (issue 15 after Optican & Miles 1985, whose monkeys' drift the
# cerebellum holds near zero by matching the slide to the plant)
DRIFT_WINDOW_S = 0.300


def line_of_sight_from_fick(fick):
    """(N, 2 or 3) Fick yaw, pitch (rad) -> (N, 3) unit lines of sight (roll does not move it)."""
    fick = np.atleast_2d(fick)
    yaw, pitch = fick[:, 0], fick[:, 1]
    return np.stack([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), -np.sin(pitch)], axis=1)


def angle_between(a, b):
    """Angle (rad) between unit vectors, row-wise, accurate at small angles."""
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))


def speed(t, los):
    """Angular speed (rad/s) of a line-of-sight series, at the midpoints of the samples
    interpolated back to the samples (same length as t)."""
    t = np.asarray(t, float)
    if len(t) < 2:
        return np.zeros(len(t))
    mid = angle_between(los[1:], los[:-1]) / np.diff(t)
    tm = 0.5 * (t[1:] + t[:-1])
    return np.interp(t, tm, mid)


def detect(t, los, threshold=THRESHOLD, min_peak=np.radians(MIN_PEAK_DEG_S), forces=None):
    """Movements in a series. t: (N,) s; los: (N, 3) unit lines of sight (orbit frame);
    forces: optional {muscle: (N,) N}. Returns a list of dicts (angles in degrees, times in s
    and ms): onset_s, offset_s, duration_ms, amplitude_deg, peak_velocity_deg_s, peak_time_s,
    acceleration_fraction, start/end yaw-pitch, direction (left/right/up/down by the larger
    component) and peak_force_N."""
    t = np.asarray(t, float)
    los = np.asarray(los, float)
    v = speed(t, los)
    out = []
    fast = v >= min_peak
    i, n = 0, len(t)
    while i < n:
        if not fast[i]:
            i += 1
            continue
        j = i
        while j + 1 < n and fast[j + 1]:
            j += 1
        peak = v[i:j + 1].max()
        a = b = i + int(np.argmax(v[i:j + 1]))  # from the peak out to threshold x peak
        while a > 0 and v[a - 1] >= threshold * peak:
            a -= 1
        while b + 1 < n and v[b + 1] >= threshold * peak:
            b += 1
        if out and a <= out[-1][1]:  # overlaps the last one: the same movement
            a = out[-1][0]
            out.pop()
        out.append((a, b))
        i = max(b, j) + 1
    return [_describe(t, los, v, a, b, forces) for a, b in out]


def drift(t, los, offset_s, window=DRIFT_WINDOW_S):
    """Post-saccadic drift: the largest angle (deg) between the line of sight at `offset_s` and
    where it goes in the `window` s after it, and the part of the window the series covers (s)
    (a drift measured over less than the window may be short of the whole)."""
    t = np.asarray(t, float)
    los = np.asarray(los, float)
    i = int(np.searchsorted(t, offset_s - 1e-12))
    j = int(np.searchsorted(t, offset_s + window + 1e-12))
    if i >= len(t):
        return 0.0, 0.0
    angles = angle_between(los[i:j], los[i][None])
    return float(np.degrees(angles.max())), float(t[j - 1] - t[i])


def _describe(t, los, v, a, b, forces):
    start, end = los[a], los[b]
    yaw0, pitch0 = np.arctan2(start[1], start[0]), -np.arcsin(np.clip(start[2], -1, 1))
    yaw1, pitch1 = np.arctan2(end[1], end[0]), -np.arcsin(np.clip(end[2], -1, 1))
    dyaw, dpitch = yaw1 - yaw0, pitch1 - pitch0
    if abs(dyaw) >= abs(dpitch):
        direction = "left" if dyaw > 0 else "right"
    else:
        direction = "down" if dpitch > 0 else "up"
    m = {
        "onset_s": float(t[a]), "offset_s": float(t[b]),
        "duration_ms": float(1e3 * (t[b] - t[a])),
        "amplitude_deg": float(np.degrees(angle_between(start[None], end[None])[0])),
        "peak_velocity_deg_s": float(np.degrees(v[a:b + 1].max())),
        "peak_time_s": float(t[a + int(np.argmax(v[a:b + 1]))]),
        # the acceleration phase's share of the duration (onset to peak speed): about 0.35-0.55 in
        # human saccades, the larger share for the smaller ones (a near-symmetric bell)
        "acceleration_fraction": float((t[a + int(np.argmax(v[a:b + 1]))] - t[a]) / (t[b] - t[a])) if b > a else None,
        "start_yaw_pitch_deg": [float(np.degrees(yaw0)), float(np.degrees(pitch0))],
        "end_yaw_pitch_deg": [float(np.degrees(yaw1)), float(np.degrees(pitch1))],
        "direction": direction,
    }
    if forces:
        m["peak_force_N"] = {k: float(np.max(np.asarray(f)[a:b + 1])) for k, f in forces.items()}
    return m
