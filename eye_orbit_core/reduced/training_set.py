"""The designed FE cases a reduced eye model is trained (and checked) on, as JSON-able data.

A reduced model is only as good as the states it was trained on, so the set spans the
activation space deliberately instead of by chance:

* saccades in 8 directions (the 4 axes and the diagonals), 5-30 deg, from primary, each followed
  by its return to primary, and saccades between eccentric positions: the planner's pulse-step
  with reciprocal innervation (saccade.PulseStep; a diagonal drives a horizontal and a vertical
  agonist/antagonist pair with one pulse duration);
* holds across the static range: the static equilibria of the step-activation ladder (every
  planner step target along the 4 semi-axes) and of the diagonal corners;
* band-limited random activation sequences: smooth (PCHIP) interpolation of random knots every
  random_knot_s, each knot the step activations of a random gaze inside the recti's reach plus
  an independent random offset per muscle (co-contraction and imbalance the planner never makes).

A six-muscle model (the SO and IO cables) must span torsion too (`six_muscle_design`): the recti
cases above with the obliques held at rest, plus cases where the SO/IO pair moves reciprocally as a
planner keeping Listing's law uses it (`oblique_gain` > 0): looking down the SO rises and the IO
falls, looking up the IO rises and the SO falls, by oblique_gain x the vertical agonist increment
k; a saccade with a vertical component bursts the oblique agonist (SO moving down, IO moving up)
and silences the other, like the recti pair. Holds at primary gaze with SO/IO increments of both
signs (pure torsion), and the random sequences' knots take the same oblique rule before the
per-muscle jitter. A case carries "oblique_gain" only when it is not zero, so the four-recti
cases (and their store keys) are unchanged.

The step activations come from a *ladder*: for each semi-axis the planner's static search
(SaccadePlanner.step_activations, search=False) at a few targets walked outward until the recti
cannot hold it (OutOfRange: the ladder ends there and records what was reached). Any other
target takes the agonist increment k interpolated on the ladder (k = 0 at primary), capped at
the ladder's end, and a diagonal target combines its horizontal and vertical increments.

A trajectory case is a dict: {"kind": "saccades", "start_deg": [yaw, pitch], "saccades":
[{"target_deg", "t0_s"}...], "duration_s"} or {"kind": "random", "seed", "knot_s", "reach",
"jitter", "duration_s"}; `resolve` adds the activations it will use ("profiles": ActivationProfile dicts,
or "knots"), so the stored case says exactly what ran. Angles: +yaw = left, +pitch = down.
"""
import hashlib
import json
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PchipInterpolator

from ..saccade import (BURST_GAIN, BURST_SCALE_DEG, EDGE, SLIDE_TAU, ActivationProfile, PulseStep,
                       agonist_antagonist, main_sequence_duration)

# unit (yaw, pitch) of the 8 directions (+yaw left, +pitch down)
_D = np.sqrt(0.5)
DIRECTIONS = {"left": (1.0, 0.0), "up-left": (_D, -_D), "up": (0.0, -1.0), "up-right": (-_D, -_D),
              "right": (-1.0, 0.0), "down-right": (-_D, _D), "down": (0.0, 1.0), "down-left": (_D, _D)}
SEMI_AXES = ("left", "right", "up", "down")
LEAD = 0.005          # s at rest before the first saccade
PULSE_FRACTION = 0.6  # the planner's pulse duration without search: this x the main-sequence duration


@dataclass
class Design:
    """What the training set is made of; the defaults are the coarse model's budget (about 3000
    FE steps). `out_and_back`: (direction, amplitude deg) saccades from primary, each returning;
    `eccentric`: (start, target) positions (yaw, pitch deg) of saccades between eccentric holds."""
    ladder_deg: tuple = (10.0, 20.0, 25.0, 30.0)
    # in an order that spans the space early (a stopped run's finished cases are the first ones)
    out_and_back: tuple = (("left", 30.0), ("up", 20.0), ("down-right", 30.0), ("up-left", 10.0),
                           ("right", 15.0), ("down", 25.0), ("up-right", 25.0), ("down-left", 20.0))
    eccentric: tuple = (((20.0, 0.0), (-20.0, 0.0)), ((0.0, -15.0), (0.0, 15.0)),
                        ((15.0, 10.0), (-10.0, -10.0)), ((-25.0, 0.0), (-5.0, 0.0)))
    diagonal_holds_deg: float = 20.0   # holds at the 4 diagonal corners (yaw and pitch this size)
    saccade_s: float = 0.120           # from one saccade's start to the next (pulse, slide, settling)
    random_sequences: int = 2
    random_s: float = 0.200
    random_knot_s: float = 0.025       # knot spacing: the sequences' band limit (~20 Hz)
    random_reach: float = 0.8          # random knots' gaze: uniform in this fraction of the reach
    random_jitter: float = 0.1         # and each muscle's activation offset uniform in +-this
    seed: int = 1
    # six-muscle models only (0 / empty: the obliques are held at their rest activations)
    oblique_gain: float = 0.0          # SO/IO increment per vertical agonist increment (Listing-style)
    listing_out_and_back: tuple = ()   # (direction, amplitude) out-and-back moving the obliques too
    torsion_holds: tuple = ()          # SO increment (IO the opposite) of holds at primary gaze

    def __post_init__(self):
        if not self.ladder_deg or any(not 0 < a <= 45 for a in self.ladder_deg):
            raise ValueError(f"ladder targets must be in (0, 45] deg, got {self.ladder_deg}")
        for d, a in self.out_and_back:
            unit(d)  # a known direction
            if not 0 < a <= 45:
                raise ValueError(f"saccade amplitude must be in (0, 45] deg, got {a}")
        if not self.saccade_s > 0.02 or not self.random_s >= 0 or self.random_sequences < 0:
            raise ValueError("saccade_s must be > 20 ms, random_s and random_sequences >= 0")
        if not 0 < self.random_reach <= 1 or not 0 <= self.random_jitter <= 1 or not self.random_knot_s > 2 * EDGE:
            raise ValueError(f"random_reach must be in (0, 1], random_jitter in [0, 1] and random_knot_s > "
                             f"{2 * EDGE} s")
        for d, a in self.listing_out_and_back:
            unit(d)
            if not 0 < a <= 45:
                raise ValueError(f"saccade amplitude must be in (0, 45] deg, got {a}")
        if not 0 <= self.oblique_gain <= 3:
            raise ValueError(f"oblique_gain must be in [0, 3], got {self.oblique_gain}")
        if (self.listing_out_and_back or self.torsion_holds) and not self.oblique_gain:
            raise ValueError("listing_out_and_back and torsion_holds move the obliques: they need oblique_gain > 0")
        if any(not -0.5 <= d <= 0.5 for d in self.torsion_holds):
            raise ValueError(f"torsion_holds are SO activation increments in [-0.5, 0.5], got {self.torsion_holds}")


def training_design():
    return Design()


# the six-muscle design's SO/IO increment per vertical rectus increment: the Listing holds of
# docs/obliques.md move SO and IO by 0.023-0.027 activation (14-15 mN, T ~ a F_max) at 10 deg
# vertical, where the ladder's k is about 0.06; a little more than their 0.4 spans both sides
OBLIQUE_GAIN = 0.5


def six_muscle_design(saccade_s=0.100, random_sequences=2, random_s=0.150):
    """The six-muscle models' set, about 1400 FE states (one coarse step costs about a second):
    the recti ladder (obliques at rest), recti-only out-and-back saccades left and right, Listing-style
    vertical and oblique ones (SO/IO reciprocal, both signs), one eccentric Listing-style saccade,
    holds at primary gaze with SO/IO increments of both signs and at the diagonal corners, and random
    sequences of all six muscles. Down 15 deg, not 20: on coarse6 the FE of down 20 deg and back
    (SO with the IR) inverted an element 5 ms into the return (docs/rom.md)."""
    return Design(out_and_back=(("left", 25.0), ("right", 20.0)),
                  listing_out_and_back=(("up", 20.0), ("down", 15.0), ("up-left", 15.0)),
                  eccentric=(((15.0, 10.0), (-10.0, -10.0)),), diagonal_holds_deg=20.0, saccade_s=saccade_s,
                  random_sequences=random_sequences, random_s=random_s, seed=6, oblique_gain=OBLIQUE_GAIN,
                  torsion_holds=(0.05, -0.05))


def for_six_muscles(design):
    """A (check) design for a six-muscle model: its out-and-back saccades move the obliques too
    (Listing-style) and its random sequences take the oblique rule; nothing else changes."""
    if design.oblique_gain:
        return design
    from dataclasses import replace
    return replace(design, out_and_back=(), listing_out_and_back=design.out_and_back, oblique_gain=OBLIQUE_GAIN)


CHECK_OUT_AND_BACK = (("angle:60", 17.0), ("angle:-160", 22.0))  # not one of the 8 directions
CHECK_ECCENTRIC = (((12.0, 6.0), (-14.0, 6.0)),)


def check_design(saccades=2, eccentric=1, random_sequences=1, saccade_s=0.120, random_s=0.200):
    """Held out from training: other amplitudes, directions (not the 8) and random seeds; about
    800 FE steps by default (the first `saccades` out-and-back cases, `eccentric` saccades
    between eccentric positions)."""
    if not 0 <= saccades <= len(CHECK_OUT_AND_BACK) or not 0 <= eccentric <= len(CHECK_ECCENTRIC):
        raise ValueError(f"the check has {len(CHECK_OUT_AND_BACK)} out-and-back and {len(CHECK_ECCENTRIC)} "
                         f"eccentric cases, asked for {saccades} and {eccentric}")
    return Design(out_and_back=CHECK_OUT_AND_BACK[:saccades], eccentric=CHECK_ECCENTRIC[:eccentric],
                  diagonal_holds_deg=0.0, random_sequences=random_sequences, saccade_s=saccade_s, random_s=random_s,
                  seed=101)


def _direction_at(angle_deg):
    """A direction name for an arbitrary angle in the (yaw, pitch) plane, written 'angle:60'."""
    return f"angle:{angle_deg:g}"


def unit(direction):
    """Unit (yaw, pitch) of a named direction or 'angle:A' (A deg from +yaw toward +pitch)."""
    if direction in DIRECTIONS:
        return np.array(DIRECTIONS[direction])
    if isinstance(direction, str) and direction.startswith("angle:"):
        a = np.radians(float(direction.split(":", 1)[1]))
        return np.array([np.cos(a), np.sin(a)])
    raise ValueError(f"unknown direction {direction!r}; directions are {', '.join(DIRECTIONS)} or angle:DEG")


# ---------------------------------------------------------------------- the cases
def ladder_cases(design):
    """One static-search case per semi-axis: {"direction", "targets_deg"} (walked outward)."""
    return [{"kind": "ladder", "direction": d, "targets_deg": list(design.ladder_deg)} for d in SEMI_AXES]


def trajectory_cases(design):
    """The trajectory cases (unresolved) of a design, in a fixed order: out-and-back saccades
    (the recti's, then those moving the obliques too), random sequences, saccades between
    eccentric positions."""
    cases = []
    listing = {"oblique_gain": float(design.oblique_gain)} if design.oblique_gain else {}
    for pairs, extra, tag in ((design.out_and_back, {}, ""), (design.listing_out_and_back, listing, ", obliques")):
        for d, a in pairs:
            target = [float(x) for x in np.round(a * unit(d), 6)]
            cases.append({"kind": "saccades", "label": f"{d} {a:g} deg and back{tag}", "start_deg": [0.0, 0.0],
                          "saccades": [{"target_deg": target, "t0_s": LEAD},
                                       {"target_deg": [0.0, 0.0], "t0_s": LEAD + design.saccade_s}],
                          "duration_s": LEAD + 2 * design.saccade_s, **extra})
    for k in range(design.random_sequences):
        cases.append({"kind": "random", "label": f"random {k}", "seed": int(design.seed * 1000 + k),
                      "knot_s": design.random_knot_s, "reach": design.random_reach, "jitter": design.random_jitter,
                      "duration_s": design.random_s, **listing})
    for start, target in design.eccentric:
        cases.append({"kind": "saccades", "label": f"{list(start)} to {list(target)} deg",
                      "start_deg": [float(x) for x in start],
                      "saccades": [{"target_deg": [float(x) for x in target], "t0_s": LEAD}],
                      "duration_s": LEAD + design.saccade_s, **listing})
    return cases


def hold_cases(design, ladder):
    """Static holds beyond the ladder's own (which are holds already): the diagonal corners."""
    out = []
    if design.diagonal_holds_deg:
        a, g = design.diagonal_holds_deg, design.oblique_gain
        out += [{"kind": "hold", "label": f"hold {yaw:g}, {pitch:g} deg" + (", obliques" if g else ""),
                 "gaze_deg": [yaw, pitch], "activations": step_activations(ladder, (yaw, pitch), g)[0]}
                for yaw in (a, -a) for pitch in (a, -a)]
    for d in design.torsion_holds:
        acts = dict(ladder["rest"])
        acts["SO"] = float(np.clip(acts["SO"] + d, 0.0, 1.0))
        acts["IO"] = float(np.clip(acts["IO"] - d, 0.0, 1.0))
        out.append({"kind": "hold", "label": f"hold primary, SO {d:+g}, IO {-d:+g}", "gaze_deg": [0.0, 0.0],
                    "activations": acts})
    return out


def saccade_kinds(case):
    """What each saccade of a case is: 'from primary', 'return to primary' or 'eccentric'; and
    its direction (yaw, pitch unit)."""
    out, pos = [], np.array(case["start_deg"], float)
    for s in case["saccades"]:
        tgt = np.array(s["target_deg"], float)
        kind = ("from primary" if np.allclose(pos, 0) else "return to primary" if np.allclose(tgt, 0)
                else "eccentric")
        d = tgt - pos
        out.append((kind, d / np.linalg.norm(d)))
        pos = tgt
    return out


def key(case, model_hash):
    """A store key naming the case and everything it depends on (the model, its activations)."""
    h = hashlib.sha256(json.dumps([case, model_hash], sort_keys=True, default=str).encode()).hexdigest()[:12]
    return f"{case['kind']}-{h}"


# ---------------------------------------------------------------------- step activations
def step_activations(ladder, gaze_deg, oblique_gain=0.0):
    """Tonic activations for a (yaw, pitch) target from the ladder, and the target actually
    used (each component capped at its semi-axis' reach). ladder: {"rest": {m: a}, semi-axis:
    {"targets_deg": [...], "k": [...], "agonist", "antagonist"}}. oblique_gain > 0 (six muscles):
    the vertical increment k also moves the obliques, SO + gain k / IO - gain k looking down and
    the reverse looking up (floored at 0)."""
    acts = dict(ladder["rest"])
    used = []
    for value, (pos, neg) in zip(gaze_deg, (("left", "right"), ("down", "up"))):
        value = float(value)
        if abs(value) < 1e-9:
            used.append(0.0)
            continue
        rung = ladder[pos if value > 0 else neg]
        targets = np.array([0.0] + list(rung["targets_deg"]))
        ks = np.array([0.0] + list(rung["k"]))
        reach = targets[-1]
        amount = min(abs(value), reach)
        k = float(np.interp(amount, targets, ks))
        ag, ant = rung["agonist"], rung["antagonist"]
        acts[ag] = ladder["rest"][ag] + k
        acts[ant] = max(0.0, ladder["rest"][ant] - k)
        if oblique_gain and pos == "down":
            ob, ob_ant = oblique_pair(value > 0)
            acts[ob] = min(1.0, ladder["rest"][ob] + oblique_gain * k)
            acts[ob_ant] = max(0.0, ladder["rest"][ob_ant] - oblique_gain * k)
        used.append(float(np.sign(value) * amount))
    return acts, used


def oblique_pair(down):
    """(agonist, antagonist) oblique of a Listing-style vertical movement: SO looking or moving
    down, IO up (the SO depresses and the IO elevates the abducted eye; each cancels the torsion
    of the vertical rectus it works with)."""
    return ("SO", "IO") if down else ("IO", "SO")


def saccade_profile(start_acts, step_acts, start_deg, target_deg, t0, eye, muscles, oblique_gain=0.0):
    """The planner's pulse-step (search=False) from held `start_acts` to `step_acts`: each moving
    axis' agonist bursts to its step + BURST_GAIN (1 - exp(-A_axis / BURST_SCALE_DEG)), its
    antagonist is silent, for PULSE_FRACTION x the main-sequence duration of the whole amplitude,
    then both slide to their steps with SLIDE_TAU; the other muscles hold. oblique_gain > 0: a
    vertical component bursts the oblique agonist too (oblique_pair; burst increment times the
    gain) and silences the other oblique."""
    delta = np.asarray(target_deg, float) - np.asarray(start_deg, float)
    amplitude = float(np.hypot(*delta))
    pulse_s = PULSE_FRACTION * main_sequence_duration(amplitude)
    t1 = t0 + pulse_s
    segs = {m: PulseStep(start_acts[m], t0, start_acts[m], t1, step_acts[m], SLIDE_TAU) for m in muscles}
    info = {"kind": "pulse_step", "amplitude_deg": amplitude, "start_deg": list(map(float, start_deg)),
            "target_deg": list(map(float, target_deg)), "pulse_s": pulse_s, "slide_tau_s": SLIDE_TAU, "pairs": []}
    for axis, (pos, neg) in enumerate((("left", "right"), ("down", "up"))):
        if abs(delta[axis]) < 1e-9:
            continue
        ag, ant = agonist_antagonist(pos if delta[axis] > 0 else neg, eye)
        burst = float(min(1.0, step_acts[ag] + BURST_GAIN * (1.0 - np.exp(-abs(delta[axis]) / BURST_SCALE_DEG))))
        segs[ag] = PulseStep(start_acts[ag], t0, burst, t1, step_acts[ag], SLIDE_TAU)
        segs[ant] = PulseStep(start_acts[ant], t0, 0.0, t1, step_acts[ant], SLIDE_TAU)
        info["pairs"].append({"agonist": ag, "antagonist": ant, "pulse_activation": burst})
        if oblique_gain and axis == 1:
            ob, ob_ant = oblique_pair(delta[axis] > 0)
            burst = float(min(1.0, step_acts[ob] + oblique_gain * BURST_GAIN
                              * (1.0 - np.exp(-abs(delta[axis]) / BURST_SCALE_DEG))))
            segs[ob] = PulseStep(start_acts[ob], t0, burst, t1, step_acts[ob], SLIDE_TAU)
            segs[ob_ant] = PulseStep(start_acts[ob_ant], t0, 0.0, t1, step_acts[ob_ant], SLIDE_TAU)
            info["pairs"].append({"agonist": ob, "antagonist": ob_ant, "pulse_activation": burst})
    return ActivationProfile(segs, info)


def resolve(case, ladder, eye, muscles):
    """The case with the activations it runs: "start_activations", and "profiles" (one per
    saccade, each starting from the activations the previous one had reached) or "knots"."""
    case = json.loads(json.dumps(case))
    gain = case.get("oblique_gain", 0.0)
    if gain and not {"SO", "IO"} <= set(muscles):
        raise ValueError(f"case {case.get('label')!r} moves the obliques, but the model's muscles are "
                         f"{', '.join(muscles)}")
    if case["kind"] == "random":
        rng = np.random.default_rng(case["seed"])
        n = int(np.ceil(case["duration_s"] / case["knot_s"])) + 1
        knots = {m: [ladder["rest"][m]] for m in muscles}
        gaze = []
        for _ in range(n - 1):
            yaw, pitch = rng.uniform(-1.0, 1.0, 2)
            yaw *= case["reach"] * ladder["left" if yaw > 0 else "right"]["targets_deg"][-1]
            pitch *= case["reach"] * ladder["down" if pitch > 0 else "up"]["targets_deg"][-1]
            acts, used = step_activations(ladder, (yaw, pitch), gain)
            gaze.append(used)
            for m in muscles:
                knots[m].append(float(np.clip(acts[m] + rng.uniform(-case["jitter"], case["jitter"]), 0.0, 1.0)))
        case.update(start_activations=dict(ladder["rest"]), knots=knots, knot_gaze_deg=gaze)
        return case
    start, used = step_activations(ladder, case["start_deg"], gain)
    case["start_activations"], case["start_used_deg"] = start, used
    profiles, held, pos = [], start, used
    for k, s in enumerate(case["saccades"]):
        acts, tgt = step_activations(ladder, s["target_deg"], gain)
        if profiles:  # continue from where the previous profile's slide has got to
            held = ActivationProfile.from_dict(profiles[-1])(s["t0_s"])
        prof = saccade_profile(held, acts, pos, tgt, s["t0_s"], eye, muscles, gain)
        s["target_used_deg"] = tgt
        s["capped"] = bool(not np.allclose(tgt, s["target_deg"]))
        profiles.append(prof.to_dict())
        pos = tgt
    case["profiles"] = profiles
    return case


class Schedule:
    """Activations t -> {muscle: a} of a resolved case (zero-order hold per step is the caller's)."""

    def __init__(self, case):
        self.case = case
        if case["kind"] == "random":
            ks = case["knot_s"]
            self._random = {m: PchipInterpolator(ks * np.arange(len(v)), v) for m, v in case["knots"].items()}
        else:
            self._profiles = [(s["t0_s"], ActivationProfile.from_dict(p))
                              for s, p in zip(case["saccades"], case["profiles"])]

    @property
    def start(self):
        return dict(self.case["start_activations"])

    @property
    def duration(self):
        return float(self.case["duration_s"])

    def __call__(self, t):
        if self.case["kind"] == "random":
            return {m: float(np.clip(f(t), 0.0, 1.0)) for m, f in self._random.items()}
        current = self._profiles[0][1]
        for t0, prof in self._profiles:
            if t >= t0:
                current = prof
        return current(t)
