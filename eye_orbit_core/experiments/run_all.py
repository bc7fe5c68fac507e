"""`eye-orbit experiment all` and `experiment report`: every experiment in turn into one
directory, each exactly as its own command writes it (run_one), then DIR/report.md
(report.py); or the report alone from the NAME.json files already in a directory."""
import contextlib
import copy
import json
import os
import shlex
import time
import traceback

from . import report, run_one


def command(opts):
    """The command that regenerates an `experiment all` directory (no dates: deterministic)."""
    cmd = [".venv/bin/eye-orbit", "experiment", "all", "--model", opts.model, "--parameter-set",
           opts.parameter_set, "--out", opts.out, "--amplitude", f"{opts.amplitude:g}"]
    if opts.direction:
        cmd += ["--direction", opts.direction]
    if opts.dt:
        cmd += ["--dt", f"{opts.dt:g}"]
    return " ".join(shlex.quote(c) for c in cmd)


def run_all(opts):
    """Every experiment of report.EXPERIMENTS on a copy of opts. A failed experiment is
    recorded in the report and the others still run; returns 1 if any failed or stopped
    early, else 0."""
    os.makedirs(opts.out, exist_ok=True)
    names = report.EXPERIMENTS
    commit = report.git_commit()  # the code that runs: the tree may change during the run
    results, failed, stopped, t0 = {}, [], [], time.perf_counter()
    for i, name in enumerate(names, 1):
        for f in report.OUTPUTS[name]["data"] + report.OUTPUTS[name]["plots"]:
            with contextlib.suppress(FileNotFoundError):  # an earlier run's files must not stand in for this one's
                os.remove(os.path.join(opts.out, f))
        print(f"eye-orbit experiment all: [{i}/{len(names)}] {name} "
              f"(elapsed {time.perf_counter() - t0:.0f} s)", flush=True)
        sub = copy.copy(opts)
        sub.name = name
        sub.git_commit = commit
        t1 = time.perf_counter()
        try:
            code = run_one.run(sub)
            if code not in (0, run_one.STOPPED_EARLY):
                raise run_one.ExperimentError(f"eye-orbit experiment {name}: exit status {code}")
            with open(os.path.join(opts.out, f"{name}.json")) as f:
                results[name] = json.load(f)
            outcome = "done" if code == 0 else "stopped early (results of the part that ran)"
            if code:
                stopped.append(name)
        except Exception as e:  # ExperimentError, ConvergenceError, OutOfRange, ...
            if isinstance(e, run_one.ExperimentError):
                msg = str(e)
            else:
                traceback.print_exc()
                msg = f"{type(e).__name__}: {e}"
            results[name] = {"error": msg}
            failed.append(name)
            outcome = f"FAILED ({msg})"
        print(f"eye-orbit experiment all: [{i}/{len(names)}] {name} {outcome} in {time.perf_counter() - t1:.0f} s "
              f"(elapsed {time.perf_counter() - t0:.0f} s)", flush=True)
    meta = {"model": opts.model, "parameter_set": opts.parameter_set, "amplitude_deg": opts.amplitude,
            "direction": opts.direction, "dt_ms": opts.dt, "git_commit": commit, "command": command(opts)}
    path = report.write_report(opts.out, results, meta)
    met, judged = report.met_count(results)
    print(f"eye-orbit experiment all: {len(names) - len(failed)}/{len(names)} experiments ran"
          + (f" (failed: {', '.join(failed)})" if failed else "")
          + (f" (stopped early: {', '.join(stopped)})" if stopped else "") + f", {met}/{judged} targets met; "
          f"wrote {path} (total {time.perf_counter() - t0:.0f} s)", flush=True)
    return 1 if failed or stopped else 0


def rebuild_report(opts):
    """DIR/report.md from the experiments' JSON files already in opts.out (run one by one, or an
    `experiment all` that was stopped); absent ones are "not run". Returns 0."""
    if not os.path.isdir(opts.out):
        raise run_one.ExperimentError(f"eye-orbit experiment report: {opts.out} is not a directory")
    results, commits = {}, set()
    for name in report.EXPERIMENTS:
        path = os.path.join(opts.out, f"{name}.json")
        if not os.path.isfile(path):
            continue
        try:
            with open(path) as f:
                results[name] = json.load(f)
        except (OSError, ValueError) as e:
            results[name] = {"error": f"{path} is unreadable: {e}"}
            continue
        commits.add(results[name].get("git_commit") or "not recorded")
    if not results:
        raise run_one.ExperimentError(f"eye-orbit experiment report: no experiment JSON in {opts.out} "
                                      f"(expected {', '.join(n + '.json' for n in report.EXPERIMENTS)})")
    first = next((r for r in results.values() if "error" not in r), {})
    model, pset = first.get("model", opts.model), first.get("parameter_set", opts.parameter_set)
    meta = {"model": model, "parameter_set": pset,   # what the results were made with, not the defaults
            "git_commit": ", ".join(sorted(commits)),
            "command": " ; ".join(f".venv/bin/eye-orbit experiment {n} --model {model} --parameter-set "
                                  f"{pset} --out {opts.out}" for n in results)
            + f" ; .venv/bin/eye-orbit experiment report --out {opts.out}"}
    path = report.write_report(opts.out, results, meta)
    met, judged = report.met_count(results)
    print(f"eye-orbit experiment report: {len(results)}/{len(report.EXPERIMENTS)} experiments found, "
          f"{met}/{judged} targets met; wrote {path}")
    return 0
