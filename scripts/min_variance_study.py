"""Minimum-variance saccade commands on the eye model's own linear response: the study behind
issue 15's planner (docs/validation.md, "Minimum-variance commands on the reduced plant").

The plant is identified from the simulation itself: the gaze's step responses to a small step
of the agonist's and of the antagonist's excitation (activation dynamics on), from rest. In that
linear approximation a command u (both channels, 2 ms blocks, bounds [0, 1]) moves the gaze by
G (u - u_rest). For a movement time T the command minimizes the expected squared gaze error
over the post-movement window [T, T + 500 ms]: the bias squared plus the variance from
signal-dependent noise (SD ks u per block, Harris & Wolpert 1998) and constant noise (SD kc, van
Beers 2008); after the window the command is the step that holds the target in the linear
model. The optimal duration is the T of least expected error. Printed per amplitude: that T, the
peak speed and when it comes, and the expected error over T; then the best 10 deg command run
on the simulation itself (the nonlinear model), measured like any saccade.

Run: PYTHONPATH=. .venv/bin/python scripts/min_variance_study.py [--backend rom] [--ks 0.1]
     [--kc 0.05] [--amplitudes 5,10,20] [--out study.json]
"""
import argparse
import json
import os
import sys
import time

import numpy as np
from scipy.linalg import toeplitz
from scipy.optimize import minimize

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from eye_orbit_core import movements  # noqa: E402
from eye_orbit_core.gaze import fick_angles  # noqa: E402
from eye_orbit_core.saccade import agonist_antagonist  # noqa: E402
from eye_orbit_core.simulation import Simulation  # noqa: E402

BLOCK = 2      # steps per command sample
WINDOW = 500   # steps of the post-movement window
DELTA = 0.05   # excitation step of the identification


def step_responses(sim, muscles, n):
    """Yaw (deg) after k = 1..n steps of a DELTA step in each muscle's excitation, per unit."""
    out = {}
    for m in muscles:
        sim.reset()
        y0 = fick_angles(sim.state.bodies[0].R)[0]
        sim.set_activations(dict(sim.rest_activations, **{m: sim.rest_activations[m] + DELTA}))
        ys = []
        for _ in range(n):
            sim.step()
            ys.append(fick_angles(sim.state.bodies[0].R)[0] - y0)
        out[m] = np.degrees(np.array(ys)) / DELTA
    sim.reset()
    return out


def block_response(step, length, n_cmd):
    """G[n, b]: the gaze after n + 1 steps from a unit command over block b."""
    h = np.diff(np.concatenate([[0.0], step]))
    return toeplitz(h[:length], np.zeros(n_cmd)).reshape(length, n_cmd // BLOCK, BLOCK).sum(axis=2)


def plan(steps, rest, target_deg, T, ks, kc):
    """The least expected squared error command for movement time T (steps), in the linear model."""
    names = list(steps)
    M = T + WINDOW - (T + WINDOW) % BLOCK
    L = M + 200
    G = np.hstack([block_response(steps[m], L, M) for m in names])
    dc = np.array([steps[m][-1] for m in names])
    k = target_deg / (dc[0] - dc[1])           # reciprocal step that holds the target
    held = np.zeros(L)
    for m, du in zip(names, (k, -k)):
        held += du * np.convolve(np.r_[np.zeros(M), np.ones(L - M)], np.diff(np.r_[0.0, steps[m]]))[:L]
    post = np.arange(T - 1, L)
    Gp = G[post]
    c = (Gp ** 2).sum(axis=0)                  # each block's weight in the window's variance
    nb = M // BLOCK
    base = np.concatenate([np.full(nb, rest[m]) for m in names])
    r0 = target_deg - held[post] + Gp @ base   # bias = Gp u - r0
    Q = Gp.T @ Gp + np.diag(ks ** 2 * c)
    g = Gp.T @ r0

    def cost(u):
        Qu = Q @ u
        return 0.5 * u @ Qu - g @ u, Qu - g
    u0 = np.clip(np.linalg.lstsq(Q, g, rcond=None)[0], 0.0, 1.0)
    res = minimize(cost, u0, jac=True, method="L-BFGS-B", bounds=[(0.0, 1.0)] * len(g),
                   options={"maxiter": 5000, "ftol": 1e-14, "gtol": 1e-10})
    u = res.x
    bias2 = float(np.sum((Gp @ u - r0) ** 2))
    var = float(ks ** 2 * np.sum(c * u ** 2) + kc ** 2 * np.sum(c))
    x = G @ (u - base) + held
    return {"T_ms": T, "expected_error_deg2": bias2 + var, "bias2": bias2, "variance": var,
            "u": {m: u[i * nb:(i + 1) * nb] for i, m in enumerate(names)}, "gaze_deg": x, "hold_k": k}


def run_on_model(sim, best):
    """The command (excitations, BLOCK-step samples, then the hold) on the simulation itself."""
    sim.reset()
    names = list(best["u"])
    n = len(best["u"][names[0]]) * BLOCK
    t, los = [], []
    for i in range(n + 200):
        a = dict(sim.rest_activations)
        for j, m in enumerate(names):
            a[m] = float(best["u"][m][i // BLOCK]) if i < n else sim.rest_activations[m] + (1 - 2 * j) * best["hold_k"]
        sim.set_activations({m: min(max(v, 0.0), 1.0) for m, v in a.items()})
        sim.step()
        t.append(sim.t)
        los.append(sim.outputs()["line_of_sight"])
    moves = movements.detect(np.array(t), np.array(los))
    sim.reset()
    return max(moves, key=lambda m: m["amplitude_deg"]) if moves else None


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--backend", default="rom", choices=("rom", "fe"))
    ap.add_argument("--ks", type=float, default=0.1, help="signal-dependent noise: SD per unit command")
    ap.add_argument("--kc", type=float, default=0.05, help="constant noise: SD of each command sample")
    ap.add_argument("--amplitudes", default="5,10,20", help="deg, to the right")
    ap.add_argument("--out", default=None, help="JSON file of the results")
    args = ap.parse_args()
    sim = Simulation("coarse", backend=args.backend, activation_dynamics=True)
    ag, ant = agonist_antagonist("right", sim.eye)
    t0 = time.perf_counter()
    steps = step_responses(sim, (ag, ant), 900)
    print(f"{args.backend}: step responses of {ag} and {ant} ({time.perf_counter() - t0:.0f} s); "
          f"{ag} (deg per unit excitation) at 10/50/100/300/900 ms: "
          + ", ".join(f"{steps[ag][k - 1]:.1f}" for k in (10, 50, 100, 300, 900)), flush=True)
    rest = sim.rest_activations
    report = {"backend": args.backend, "ks": args.ks, "kc": args.kc, "agonist": ag, "antagonist": ant,
              "step_response_deg_per_unit": {m: steps[m][[9, 49, 99, 299, 899]].tolist() for m in steps},
              "amplitudes": []}
    best10 = None
    for A in [float(a) for a in args.amplitudes.split(",")]:
        target = -A  # to the right: negative yaw
        plans = [plan(steps, rest, target, T, args.ks, args.kc) for T in range(10, 131, 6)]
        best = min(plans, key=lambda p: p["expected_error_deg2"])
        v = np.abs(np.diff(best["gaze_deg"])) * 1e3
        peak = int(np.argmax(v))
        print(f"{A:g} deg: optimal T {best['T_ms']} ms; peak speed {v[peak]:.0f} deg/s at {peak + 1} ms; "
              f"{ag} command max {best['u'][ag].max():.2f}, {ant} max {best['u'][ant].max():.2f}; expected error "
              f"over T: " + " ".join(f"{p['T_ms']}:{p['expected_error_deg2']:.3g}" for p in plans), flush=True)
        report["amplitudes"].append({"amplitude_deg": A, "optimal_T_ms": best["T_ms"],
                                     "peak_speed_deg_s": float(v[peak]), "peak_at_ms": peak + 1,
                                     "cost_over_T": {p["T_ms"]: p["expected_error_deg2"] for p in plans}})
        if A == 10:
            best10 = best
    if best10 is not None:
        m = run_on_model(sim, best10)
        if m:
            print(f"the 10 deg command on the {args.backend} itself: {m['amplitude_deg']:.2f} deg, duration "
                  f"{m['duration_ms']:.0f} ms, peak {m['peak_velocity_deg_s']:.0f} deg/s")
            report["ten_deg_on_model"] = {k: m[k] for k in ("amplitude_deg", "duration_ms", "peak_velocity_deg_s")}
    if args.out:
        with open(args.out, "w") as f:
            json.dump(report, f, indent=1)


if __name__ == "__main__":
    main()
