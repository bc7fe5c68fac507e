"""`make demo` is never silent for more than 5 s: the demo's heartbeat (unit, on a fake clock)
and the demo's main loop with stand-in executables that stay silent for longer than that
(planning, running), measuring the gaps between the lines it prints. No ROS needed."""
import os
import subprocess
import sys
import time
from pathlib import Path

from eye_orbit_ros.demo import HEARTBEAT_S, Heartbeat

ROOT = Path(__file__).resolve().parents[1]


def test_heartbeat_speaks_only_after_silence():
    now = [0.0]
    lines = []
    hb = Heartbeat(every_s=4.0, clock=lambda: now[0], out=lines.append)
    hb.set_phase("planning")
    now[0] = 3.9
    hb.check()
    assert lines == []
    hb.say("[child] a line")        # any printed line restarts the count
    now[0] = 7.8
    hb.check()
    assert lines == ["[child] a line"]
    now[0] = 7.9
    hb.check()
    assert lines[-1] == "demo: planning, 8 s so far"
    hb.set_phase("running")
    now[0] = 11.9
    hb.check()
    assert lines[-1] == "demo: running, 4 s so far" and len(lines) == 3


SILENT_GENERATOR = """
import signal, sys, time
signal.signal(signal.SIGINT, lambda *a: sys.exit(0))
time.sleep(11.0)             # 'planning', without a word
print("[INFO] ready: 1 movement(s), waiting for /clock", flush=True)
time.sleep(7.0)              # 'the sequence', without a word
"""
SILENT_NODE = """
import signal, sys, time
signal.signal(signal.SIGINT, lambda *a: sys.exit(0))
time.sleep(600)
"""


def test_demo_is_never_silent_for_5_s(tmp_path):
    exe = tmp_path / "install" / "eye_orbit_ros" / "lib" / "eye_orbit_ros"
    exe.mkdir(parents=True)
    for name, body in (("saccade_generator", SILENT_GENERATOR), ("eye_dynamics", SILENT_NODE)):
        (exe / name).write_text(f"#!{sys.executable}\n{body}")
        (exe / name).chmod(0o755)
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
    # backend fe: the flow in which the generator ends the run (the stand-ins publish nothing, so the
    # rom flow's live targets would wait for a clock that never comes); the heartbeat is the same
    proc = subprocess.Popen([sys.executable, "-m", "eye_orbit_ros.demo", "--install", str(tmp_path / "install"),
                             "--out", str(tmp_path / "out"), "--backend", "fe"], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    times, lines = [time.monotonic()], []
    for line in proc.stdout:
        times.append(time.monotonic())
        lines.append(line.rstrip())
    proc.wait(60)
    text = "\n".join(lines)
    gaps = [b - a for a, b in zip(times, times[1:])]
    print(text, "\ngaps:", [round(g, 2) for g in gaps])
    assert proc.returncode == 1 and "no bag was written" in text, text  # the stand-ins write no bag
    assert times[-1] - times[0] > 17.0, text  # the whole silent run was watched
    assert max(gaps) < 5.0, gaps
    assert max(gaps) > HEARTBEAT_S - 1.0  # the heartbeat, not a busy loop, filled the silence
    assert "demo: waiting for saccade_generator" in text
    assert "demo: eye_dynamics starting" in text
