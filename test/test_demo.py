"""The README's run command end to end (eye_orbit_ros/demo.py: saccade_generator and
eye_dynamics as separate processes through the installed executables, the bag analysed). The
paper's ramp on the seed set needs no planning, so this is the quick variant of `make demo`."""
import subprocess
import sys
from pathlib import Path

from conftest import INSTALLED, require_installed

ROOT = Path(__file__).resolve().parents[1]


def test_demo_runs_the_node_and_summarises_the_bag(tmp_path):
    require_installed(INSTALLED / "eye_dynamics")
    out = tmp_path / "demo"
    p = subprocess.run([sys.executable, "-m", "eye_orbit_ros.demo", "--out", str(out), "--parameter-set", "seed",
                        "--mode", "paper_ramp", "--timeout", "900"],
                       capture_output=True, text=True, timeout=1200, cwd=ROOT)
    text = p.stdout + p.stderr
    assert p.returncode == 0, text[-3000:]
    assert "=== eye-orbit demo summary ===" in text and "Traceback" not in text
    summary = text[text.index("=== eye-orbit demo summary ==="):]
    assert "saccade 1:" in summary and " deg right" in summary, summary
    assert "saccade 2:" not in summary
    assert "real-time factor: target 1, measured 0." in summary
    bags = list(out.glob("*.mcap"))
    assert len(bags) == 1 and (out / bags[0].stem / "summary.json").is_file()
