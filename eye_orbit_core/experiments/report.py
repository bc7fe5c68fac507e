"""The validation report of `eye-orbit experiment all`: every experiment's results against the
targets of physics.md section 5, as a Markdown page with the experiments' plots.

Pure functions of the experiments' JSON results (what DIR/NAME.json holds), so the table can be
checked without running a simulation:

* targets(results_by_name) -> rows, one per target: experiment, target, result, met
  (True / False / None = not evaluated), applies (False: the target is not meant for this
  parameter set; it is still evaluated and shown), note;
* write_report(out_dir, results_by_name, meta) writes out_dir/report.md.

A failed experiment is given as {"error": "message"} in results_by_name: its targets are listed
as not evaluated and the report shows the message. Wall times (keys containing "wall_time")
are never shown: the report is the same for the same command and the same code.

References (physics.md section 5, docs/validation.md):
* duration of a saccade of amplitude A: D = 2.2 ms/deg x A + 21 ms (Carpenter 1988, after
  Baloh et al. 1975; saccade.main_sequence_duration), accepted within +-DURATION_TOLERANCE
  (a tolerance chosen here: the reference is a line, not a band);
* peak velocity: the bands docs/validation.md reads from the main-sequence plots of Bahill,
  Clark & Stark 1975 (Math Biosci 24:191) and Baloh et al. 1975 (Neurology 25:1065):
  250-350 deg/s at 5 deg, 350-500 deg/s at 14-15 deg, 450-650 deg/s at 30 deg, interpolated
  linearly in amplitude between them (PEAK_VELOCITY_BANDS).
"""
import json
import os
import subprocess

from ..saccade import agonist_antagonist, main_sequence_duration

EXPERIMENTS = ("rest", "forced-duction", "saccade", "fat-deformation", "fat-modulus-sweep", "pretension-sweep")

# files each single-experiment command writes into its output directory (besides XDMF series)
OUTPUTS = {
    "rest": {"data": ["rest.json"], "plots": []},
    "forced-duction": {"data": ["forced-duction.json"], "plots": ["forced-duction.png"]},
    "saccade": {"data": ["saccade.json", "saccade.csv"], "plots": ["saccade.png"]},
    "fat-deformation": {"data": ["fat-deformation.json", "fat-deformation.csv"], "plots": []},
    "fat-modulus-sweep": {"data": ["fat-modulus-sweep.json", "fat-modulus-sweep.csv"],
                          "plots": ["fat-modulus-sweep.png"]},
    "pretension-sweep": {"data": ["pretension-sweep.json", "pretension-sweep.csv"],
                         "plots": ["pretension-sweep.png"]},
}

PRETENSION_TOLERANCE = 0.05        # +-5 % of each rectus's configured pretension
GAZE_TOLERANCE_DEG = 0.1           # line of sight from primary at rest
COLLINS_1981_NMM_PER_DEG = {"nasal": (0.090, 0.192), "temporal": (0.087, 0.135)}
SACCADE_AMPLITUDE_DEG = 14.0
AMPLITUDE_TOLERANCE_DEG = 1.0
AGONIST_FORCE_N = (0.39, 0.49)     # 14-15 deg saccade (Robinson 1969 / Collins 1975)
AGONIST_FORCE_AMPLITUDES_DEG = (14.0, 15.0)
DURATION_TOLERANCE = 0.20          # relative, around the main-sequence duration
PEAK_VELOCITY_BANDS = ((5.0, 250.0, 350.0), (14.5, 350.0, 500.0), (30.0, 450.0, 650.0))  # deg, deg/s, deg/s
FAT_FRACTION = {"1-5": (0.37, 0.53), "15-22": (0.07, 0.18)}
FAT_GAZE_CHANGE_RAD = 1e-4         # paper Table 3
FAT_GAZE_FACTOR = 3.0              # "about 1e-4 rad": within a factor 3 (3.3e-5 to 3e-4 rad)
HORIZONTAL_UNCHANGED_DEG = 0.1     # pretension sweep: |change of the horizontal displacement|

STATIC_TARGETS = {  # the targets of each experiment, as listed when it did not produce results
    "rest": ["each rectus at its pretension (80 mN) +-5 %", f"gaze within {GAZE_TOLERANCE_DEG} deg of primary"],
    "forced-duction": ["nasal stiffness 0.090-0.192 N*mm/deg (Collins 1981)",
                       "temporal stiffness 0.087-0.135 N*mm/deg (Collins 1981)"],
    "saccade": ["amplitude 14 +- 1 deg", "peak agonist force 0.39-0.49 N",
                "duration on the main sequence", "peak velocity on the main sequence",
                "smooth force curve"],
    "fat-deformation": ["fraction 1-5 mm behind the sclera 0.37-0.53",
                        "fraction 15-22 mm behind the sclera 0.07-0.18"],
    "fat-modulus-sweep": ["gaze changes about 1e-4 rad", "fat rotations change more than the gaze"],
    "pretension-sweep": ["vertical displacement grows with the SR/IR pretension",
                         f"horizontal displacement unchanged (|change| < {HORIZONTAL_UNCHANGED_DEG} deg)"],
}


# ---------------------------------------------------------------------- references
def peak_velocity_band(amplitude_deg):
    """(low, high) deg/s of the human main sequence at this amplitude (PEAK_VELOCITY_BANDS,
    linear between the anchors, the nearest band outside 5-30 deg)."""
    b = PEAK_VELOCITY_BANDS
    if amplitude_deg <= b[0][0]:
        return b[0][1], b[0][2]
    for (a0, l0, h0), (a1, l1, h1) in zip(b[:-1], b[1:]):
        if amplitude_deg <= a1:
            f = (amplitude_deg - a0) / (a1 - a0)
            return l0 + f * (l1 - l0), h0 + f * (h1 - h0)
    return b[-1][1], b[-1][2]


# ---------------------------------------------------------------------- the target table
def _row(experiment, target, result, met, applies=True, note=""):
    return {"experiment": experiment, "target": target, "result": result,
            "met": None if met is None else bool(met), "applies": bool(applies), "note": note}


def _rest(r):
    rows = []
    T, pre = r["muscle_tension_N"], r["pretension_target_N"]
    for m in pre:
        err = T[m] / pre[m] - 1.0
        rows.append(_row("rest", f"{m} tension {pre[m] * 1e3:.0f} mN +-{PRETENSION_TOLERANCE:.0%}",
                         f"{T[m] * 1e3:.1f} mN ({100 * err:+.1f} %)", abs(err) <= PRETENSION_TOLERANCE))
    g = r["gaze_deg"]
    e = r["line_of_sight_error_deg"]
    rows.append(_row("rest", f"gaze within {GAZE_TOLERANCE_DEG} deg of primary (line of sight)",
                     f"{e:.3f} deg (yaw {g[0]:.3f}, pitch {g[1]:.3f} deg)", e <= GAZE_TOLERANCE_DEG,
                     note=f"torsion {g[2]:.2f} deg, not a target: four recti cannot set it (docs/model.md)"))
    return rows


def _forced_duction(r):
    rows = []
    for side, (lo, hi) in COLLINS_1981_NMM_PER_DEG.items():
        k = r[f"stiffness_{side}_Nmm_per_deg"]
        rows.append(_row("forced-duction", f"{side} stiffness {lo:.3f}-{hi:.3f} N*mm/deg (Collins 1981)",
                         f"{k:.4f} N*mm/deg", lo <= k <= hi))
    return rows


def _saccade(r):
    info = (r.get("profile") or {}).get("info", {})
    ramp = info.get("kind") == "paper_ramp" or (not info and r.get("parameter_set") == "seed")
    requested = r.get("requested_amplitude_deg")
    amp = r["amplitude_deg"]
    rows = []
    if ramp or requested is None:
        target_amp, note = SACCADE_AMPLITUDE_DEG, ("the paper's MR ramp (w_a +0.3871 in 20 ms), which the paper "
                                                   "reports as a 14 deg saccade" if ramp else "")
    else:
        target_amp = float(requested)
        note = ("" if target_amp == SACCADE_AMPLITUDE_DEG else
                f"physics.md's target is the 14 deg saccade; this run requested {target_amp:g} deg")
    rows.append(_row("saccade", f"amplitude {target_amp:g} +- {AMPLITUDE_TOLERANCE_DEG:g} deg", f"{amp:.2f} deg",
                     abs(amp - target_amp) <= AMPLITUDE_TOLERANCE_DEG, note=note))
    agonist = info.get("agonist") or info.get("muscle")
    if not agonist:
        d = r.get("direction") or "right"
        agonist = agonist_antagonist(d)[0] if d in ("left", "right", "up", "down") else "MR"
    f = r["peak_force_N"][agonist]
    lo, hi = AGONIST_FORCE_N
    a_lo, a_hi = AGONIST_FORCE_AMPLITUDES_DEG
    applies = ramp or a_lo <= target_amp <= a_hi
    rows.append(_row("saccade", f"peak agonist ({agonist}) force {lo:.2f}-{hi:.2f} N", f"{f:.3f} N",
                     lo <= f <= hi, applies,
                     "" if applies else f"the range is for a {a_lo:g}-{a_hi:g} deg saccade; "
                                        f"this run requested {target_amp:g} deg"))
    ms_note = ("does not apply: the seed set runs the paper's ramp, not a physiological saccade (physics.md 3.5: "
               "the paper's 14 deg in 25 ms is twice as fast as humans; the main sequence is the calibrated "
               "set's target)" if ramp else "")
    d_ref = main_sequence_duration(amp) * 1e3
    dur = r.get("duration_ms")
    rows.append(_row("saccade", f"duration {d_ref:.0f} ms +-{DURATION_TOLERANCE:.0%} (main sequence at "
                                f"{amp:.1f} deg: 2.2 ms/deg x A + 21 ms, Carpenter 1988)",
                     "no movement detected" if dur is None else f"{dur:.0f} ms",
                     dur is not None and abs(dur - d_ref) <= DURATION_TOLERANCE * d_ref, not ramp, ms_note))
    v_lo, v_hi = peak_velocity_band(amp)
    v = r["peak_velocity_deg_s"]
    rows.append(_row("saccade", f"peak velocity {v_lo:.0f}-{v_hi:.0f} deg/s (main sequence at {amp:.1f} deg: "
                                "Bahill, Clark & Stark 1975; Baloh et al. 1975)",
                     f"{v:.0f} deg/s", v_lo <= v <= v_hi, not ramp, ms_note))
    rows.append(_row("saccade", "smooth force curve (no chattering)", "see the tension plot", None,
                     note="not evaluated automatically"))
    return rows


def _fat_deformation(r):
    rows = []
    for band, (lo, hi) in FAT_FRACTION.items():
        b = r["bands"][band]
        f3, f2 = b["fraction_3d_mean"], b["fraction_2d_mean"]
        rows.append(_row("fat-deformation", f"rotation fraction {band} mm behind the sclera {lo:.2f}-{hi:.2f}",
                         f"{f3:.3f} (3D; 2D {f2:.3f})", lo <= f3 <= hi,
                         note="mean over the followed nodes and gaze positions; judged on the 3D angle"))
    return rows


def _fat_modulus_sweep(r):
    rows = []
    base = r.get("baseline_E_Pa")
    lo, hi = FAT_GAZE_CHANGE_RAD / FAT_GAZE_FACTOR, FAT_GAZE_CHANGE_RAD * FAT_GAZE_FACTOR
    for c in r["cases"]:
        E = c["intraconal_E_Pa"]
        if E == base:
            continue
        g = c["gaze_difference_max_rad"]
        rows.append(_row("fat-modulus-sweep", f"E {E:.0f} Pa: gaze changes about 1e-4 rad ({lo:.1e}-{hi:.1e})",
                         f"{g:.1e} rad", lo <= g <= hi,
                         note=f"largest line-of-sight difference to the {base:.0f} Pa case at equal times"))
        d = c["fat_rotation_difference_rad"]
        if any(v is None for v in d.values()):
            rows.append(_row("fat-modulus-sweep", f"E {E:.0f} Pa: fat rotations change more than the gaze",
                             "not comparable", None, note="this case and the baseline ended at different "
                             "times (a run stopped early), so their final fat rotations are not compared"))
            continue
        rows.append(_row("fat-modulus-sweep", f"E {E:.0f} Pa: fat rotations change more than the gaze",
                         ", ".join(f"{band} mm {abs(v):.1e}" for band, v in d.items()) + f" rad vs gaze {g:.1e} rad",
                         all(abs(v) > g for v in d.values()),
                         note="every band's mean rotation change must exceed the gaze change (paper Table 3)"))
    return rows


def _pretension_sweep(r):
    cases = r["cases"]
    lo, hi = cases[0], cases[-1]

    def label(c):
        return f"{c['vertical_pretension_N'] * 1e3:.0f} mN"

    v0, v1 = lo["vertical_displacement_deg"], hi["vertical_displacement_deg"]
    h0, h1 = lo["horizontal_displacement_deg"], hi["horizontal_displacement_deg"]
    return [
        _row("pretension-sweep", f"vertical displacement grows ({label(lo)} -> {label(hi)} SR/IR)",
             f"{v0:.3f} -> {v1:.3f} deg", abs(v1) > abs(v0), note="compared in magnitude"),
        _row("pretension-sweep", f"horizontal displacement unchanged (|change| < {HORIZONTAL_UNCHANGED_DEG} deg)",
             f"{h0:.2f} -> {h1:.2f} deg (change {h1 - h0:+.2f} deg)", abs(h1 - h0) < HORIZONTAL_UNCHANGED_DEG,
             note="tolerance chosen here; the paper shows the curves (Figs 10-11)"),
    ]


_EVALUATORS = {"rest": _rest, "forced-duction": _forced_duction, "saccade": _saccade,
               "fat-deformation": _fat_deformation, "fat-modulus-sweep": _fat_modulus_sweep,
               "pretension-sweep": _pretension_sweep}


def _one_line(text, limit=300):
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[:limit - 3] + "..."


def targets(results_by_name):
    """Rows of the target table for the experiments in results_by_name (JSON dicts as the
    experiments write them, or {"error": message} for one that failed), in EXPERIMENTS order."""
    rows = []
    for name in EXPERIMENTS:
        if name not in results_by_name:
            continue
        r = results_by_name[name]
        if r is None or "error" in r:
            why = "experiment failed" if r is not None else "no result"
            rows += [_row(name, t, why, None) for t in STATIC_TARGETS[name]]
            continue
        try:
            rows += _EVALUATORS[name](r)
        except (KeyError, TypeError, ValueError, IndexError, ZeroDivisionError) as e:
            rows.append(_row(name, "results readable", f"{type(e).__name__}: {_one_line(e)}", None,
                             note="the JSON lacks what the targets need"))
        if r.get("complete") is False:
            rows.append(_row(name, "the run reaches its planned end", _stops(r), False,
                             note="a step could not be solved; the results above are of the part that ran"))
    return rows


def stops(r):
    """The {t_s, reason} of each dynamic run of an experiment's result that stopped early (the
    saccade's own, or its cases' in a sweep); [] when every run reached its end."""
    runs = [r] if "stopped" in r else r.get("cases", [])
    return [c["stopped"] for c in runs if c.get("stopped")]


def _stops(r):
    return "; ".join(f"stopped at t = {s['t_s'] * 1e3:.1f} ms ({_one_line(s['reason'], 120)})"
                     for s in stops(r)) or "stopped early"


# ---------------------------------------------------------------------- the report
CODE_PATHS = ("eye_orbit_core", "config")  # what an experiment's numbers depend on


def git_commit(path=None):
    """'<sha>' of the repository holding `path` (default: this package), with
    ' (uncommitted changes)' when tracked files of the code or the parameter sets differ from it
    (CODE_PATHS; an edit of the docs during an hour-long run is not one); None without git."""
    path = path or os.path.dirname(os.path.abspath(__file__))
    try:
        sha = subprocess.run(["git", "-C", path, "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", path, "diff", "--quiet", "HEAD", "--"] + [f":/{p}" for p in CODE_PATHS],
                               capture_output=True, timeout=10).returncode != 0
    except (OSError, subprocess.SubprocessError):
        return None
    return sha + (" (uncommitted changes)" if dirty else "") if sha else None


def _md(text):
    return str(text).replace("|", "\\|").replace("\n", " ")


def _met(row):
    if row["met"] is None:
        return "not evaluated"
    return "yes" if row["met"] else "**no**"


def _table(rows):
    out = ["| target | result | met? | note |", "|---|---|---|---|"]
    for r in rows:
        note = r["note"]
        if not r["applies"] and not note.startswith("does not apply"):
            note = "does not apply: " + note
        out.append(f"| {_md(r['target'])} | {_md(r['result'])} | {_met(r)} | {_md(note)} |")
    return out


def _details(name, r):
    """Secondary numbers of an experiment (no wall times)."""
    out = []
    if name == "saccade":
        out.append(f"Final gaze (yaw, pitch, roll): {', '.join(f'{v:.2f}' for v in r['final_gaze_deg'])} deg; "
                   f"overshoot {r['overshoot_deg']:.2f} deg; "
                   + (f"post-saccadic drift {r['post_saccadic_drift_deg']:.2f} deg over "
                      f"{1e3 * r['drift_window_s']:.0f} ms; " if r.get("post_saccadic_drift_deg") is not None else "")
                   + f"direction {r.get('direction')}; "
                   f"peak tensions: {', '.join(f'{m} {v:.3f} N' for m, v in r['peak_force_N'].items())}.")
        search = ((r.get("profile") or {}).get("info") or {}).get("search")
        if search:
            out.append(f"Pulse search: converged {search.get('converged')}, landing error "
                       f"{search.get('landing_error_deg', float('nan')):.2f} deg.")
    elif name == "fat-deformation":
        bands = list(FAT_FRACTION)
        out += ["| gaze (deg) | " + " | ".join(f"{b} mm, 3D / 2D" for b in bands) + " |",
                "|---|" + "---|" * len(bands)]
        for g in r["gaze_positions"]:
            out.append(f"| {g['target_deg']:+g} | " + " | ".join(
                f"{g['bands'][b]['fraction_3d_mean']:.3f} / {g['bands'][b]['fraction_2d_mean']:.3f}"
                for b in bands) + " |")
    elif name == "fat-modulus-sweep":
        bands = list(r["cases"][0]["fat_rotation_rad"]) if r["cases"] else []
        out += ["| intraconal E (Pa) | amplitude (deg) | peak velocity (deg/s) | gaze difference (rad) | "
                + " | ".join(f"fat rotation {b} mm (rad) | difference (rad)" for b in bands) + " |",
                "|---|---|---|---|" + "---|---|" * len(bands)]
        for c in r["cases"]:
            out.append(f"| {c['intraconal_E_Pa']:.0f} | {c['amplitude_deg']:.2f} | {c['peak_velocity_deg_s']:.0f} | "
                       f"{c['gaze_difference_max_rad']:.2e} | " + " | ".join(
                           f"{c['fat_rotation_rad'][b]:.5f} | " + (
                               "-" if c['fat_rotation_difference_rad'][b] is None
                               else f"{c['fat_rotation_difference_rad'][b]:.2e}")
                           for b in bands) + " |")
    elif name == "pretension-sweep":
        out += ["| SR/IR pretension (mN) | horizontal (deg) | vertical (deg) | amplitude (deg) | "
                "peak velocity (deg/s) |", "|---|---|---|---|---|"]
        for c in r["cases"]:
            out.append(f"| {c['vertical_pretension_N'] * 1e3:.0f} | {c['horizontal_displacement_deg']:.3f} | "
                       f"{c['vertical_displacement_deg']:.3f} | {c['amplitude_deg']:.2f} | "
                       f"{c['peak_velocity_deg_s']:.0f} |")
        if r.get("complete") is False and r["cases"] and "compared_at_s" in r["cases"][0]:
            out.append(f"\nDisplacements at t = {r['cases'][0]['compared_at_s'] * 1e3:.0f} ms, where every case "
                       "ran (a case stopped early).")
    elif name == "forced-duction":
        out.append("; ".join(f"{s}: {r[s]['rotation_deg']:.2f} deg under {r[s]['torque_Nmm']:.3f} N*mm"
                             for s in COLLINS_1981_NMM_PER_DEG if s in r) + ".")
    return out


def render(out_dir, results_by_name, meta):
    """The text of report.md (see write_report)."""
    rows = targets(results_by_name)
    ps = meta.get("parameter_set", "?")
    L = ["# eye-orbit: all experiments", ""]
    L.append(f"* model: `{meta.get('model', '?')}`")
    L.append(f"* parameter set: `{ps}`")
    for key, label in (("amplitude_deg", "requested saccade amplitude (deg; the seed set's ramp has its own)"),
                       ("direction", "saccade direction"),
                       ("dt_ms", "time step (ms)")):
        if meta.get(key) is not None:
            L.append(f"* {label}: {meta[key]}")
    L.append(f"* git commit: {meta.get('git_commit') or 'not available'}")
    if meta.get("command"):
        L.append(f"* regenerate: `{meta['command']}`")
    L += ["", "Targets: `../shared/spec/physics.md` section 5. Wall times are left out (they are in each "
              "experiment's JSON); the page is the same for the same command and code."]
    if ps == "seed":
        L += ["", "The seed set is the paper's constants as printed; physics.md 3.1 expects the calibrated "
                  "set, not this one, to meet section 5. Its targets are evaluated all the same."]
    failed = [n for n in EXPERIMENTS if isinstance(results_by_name.get(n), dict) and "error" in results_by_name[n]]
    L += ["", "## Summary", "", "| experiment | status | targets met |", "|---|---|---|"]
    for name in EXPERIMENTS:
        if name not in results_by_name:
            L.append(f"| [{name}](#{name}) | not run | |")
            continue
        mine = [r for r in rows if r["experiment"] == name]
        done = [r for r in mine if r["met"] is not None and r["applies"]]
        extra = [f"{n} {what}" for n, what in (
            (sum(r["met"] is not None and not r["applies"] for r in mine), "that do not apply"),
            (sum(r["met"] is None for r in mine), "not evaluated")) if n]
        status = "**failed**" if name in failed else "ran"
        count = f"{sum(r['met'] for r in done)} / {len(done)}" if done else "-"
        L.append(f"| [{name}](#{name}) | {status} | {count}" + (f" (+ {', '.join(extra)})" if extra else "") + " |")
    for name in EXPERIMENTS:
        L += ["", f"## {name}", ""]
        r = results_by_name.get(name)
        if name not in results_by_name:
            L.append("Not run.")
            continue
        if r is None or "error" in r:
            L += ["**Failed:**", "", "```", str((r or {}).get("error", "no result")).strip(), "```", ""]
        files = OUTPUTS[name]
        for png in files["plots"]:
            if os.path.isfile(os.path.join(out_dir, png)):
                L += [f"![{name}]({png})", ""]
            elif not (r is None or "error" in r):
                L += [f"(plot `{png}` missing)", ""]
        if not files["plots"]:
            L += ["No plot (the single-experiment command writes none).", ""]
        data = [f for f in files["data"] if os.path.isfile(os.path.join(out_dir, f))]
        if data and not (r is None or "error" in r):
            L += ["Data: " + ", ".join(f"[`{f}`]({f})" for f in data), ""]
        L += _table([x for x in rows if x["experiment"] == name])
        if r is not None and "error" not in r:
            try:
                det = _details(name, r)
            except (KeyError, TypeError, ValueError, IndexError):
                det = []
            if det:
                L += [""] + det
    L += ["", "## Targets of section 5 not covered here", "",
          "* muscle law (uniaxial values to 1e-6) and passive fit: the test suite "
          "(`test/test_materials.py`, `test/test_fitting.py`);",
          "* numerics (gaze at two time steps and two meshes): not part of `experiment all`; run the saccade "
          "with `--dt` and `--model paper`.", ""]
    return "\n".join(L)


def met_count(results_by_name):
    """(targets met, targets judged) among those that apply, for a summary line."""
    rows = [r for r in targets(results_by_name) if r["applies"]]
    return sum(r["met"] is True for r in rows), sum(r["met"] is not None for r in rows)


def stamp(json_path, commit):
    """Record in an experiment's JSON the git commit of the code that produced it."""
    with open(json_path) as f:
        data = json.load(f)
    data["git_commit"] = commit
    with open(json_path, "w") as f:
        json.dump(data, f, indent=1)


def write_report(out_dir, results_by_name, meta):
    """Write out_dir/report.md; returns its path.

    results_by_name: {experiment name: its JSON result, or {"error": message}};
    meta: model, parameter_set, optional amplitude_deg, direction, dt_ms, git_commit, command."""
    path = os.path.join(out_dir, "report.md")
    with open(path, "w") as f:
        f.write(render(out_dir, results_by_name, meta))
    return path
