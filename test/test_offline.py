"""eye-orbit replay / analyze on bags recorded from a Simulation-driven run.

The bag is written the way the eye_dynamics node writes its log (same topics, messages, log
times and metadata; commands logged at the start time of the step that first applies them),
without starting the node, so these tests check the offline tools against the logging contract.
One short run on the coarse mesh (module fixture) serves every test.
"""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")  # message classes for the recorder
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from geometry_msgs.msg import QuaternionStamped  # noqa: E402
from std_msgs.msg import Float64, Float64MultiArray  # noqa: E402

from eye_orbit_core import cli  # noqa: E402
from eye_orbit_core.bag import BagError, read_bag  # noqa: E402
from eye_orbit_core.node_bag import command_timeline  # noqa: E402
from eye_orbit_core.replay import quaternion_angle  # noqa: E402
from eye_orbit_core.simulation import Simulation  # noqa: E402
from eye_orbit_ros import messages  # noqa: E402
from eye_orbit_ros.mcap_log import Recorder, eye_orbit_metadata  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
P = "/eye_dynamics"
STEPS = 30          # 30 ms of a 1 ms step: the movement ends at about 23 ms
PULSE_AT, STEP_AT = 3, 12
JOINTS = ["left_eye_yaw", "left_eye_pitch", "left_eye_roll"]


_ns = messages.ns
_stamp = messages.stamp


def _record_outputs(rec, sim, t_ns):
    """What the node publishes after a step, recorded (the node's own message code)."""
    for name, msg in messages.StateMessages(sim.muscles, JOINTS, "left_orbit")(sim.outputs(), t_ns).items():
        rec.record(f"{P}/{name}", msg, t_ns)
    if sim.activation_dynamics:
        rec.record(f"{P}/activation_state", messages.activation_state(sim.outputs(), sim.muscles), t_ns)
    rec.record("/clock", messages.clock(t_ns), t_ns)


def record_run(path, sim, schedule, steps, chunk_size=4096):
    """Drive `sim` from rest through `schedule` {step: [(topic suffix, msg), ...]}, recording
    like the node: commands at the step start time, state after every step."""
    sim.reset()
    d = sim.describe()
    extra = {k: v for k, v in d.items() if k not in ("model", "parameter_set", "model_hash", "dt")}
    with Recorder(path, chunk_size=chunk_size) as rec:
        rec.add_metadata("eye_orbit", eye_orbit_metadata(
            model=d["model"], parameter_set=d["parameter_set"], model_hash=d["model_hash"], dt=d["dt"],
            parameters={"model": d["model"], "output_rate_hz": 1000.0}, node="/eye_dynamics", **extra))
        _record_outputs(rec, sim, 0)
        for k in range(steps):
            t_ns = _ns(sim.t)
            for suffix, msg in schedule.get(k, []):
                if isinstance(msg, Float64):
                    sim.set_activations({suffix.rsplit("/", 1)[1]: msg.data})
                else:
                    sim.set_activations(list(msg.data))
                rec.record(P + suffix, msg, t_ns)
            sim.step()
            _record_outputs(rec, sim, _ns(sim.t))
        st = DiagnosticStatus(name="eye_dynamics: simulation", message="running", level=DiagnosticStatus.OK)
        st.values = [KeyValue(key="target_real_time_factor", value="1"),
                     KeyValue(key="measured_real_time_factor", value="0.0421")]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = _stamp(_ns(sim.t))
        rec.record("/diagnostics", arr, _ns(sim.t))


@pytest.fixture(scope="module")
def sim():
    return Simulation("coarse", "calibrated", "left")


@pytest.fixture(scope="module")
def bag(sim, tmp_path_factory):
    """A saccade-like run to the left: LR pulse / MR pause, then a smaller step, given partly as
    per-muscle commands in the same step as an array command (log order matters)."""
    r = [sim.rest_activations[m] for m in sim.muscles]  # LR, MR, SR, IR
    pulse = [r[0] + 0.1, r[1] - 0.075, r[2], r[3]]
    step = [r[0] + 0.04, r[1] - 0.03, r[2], r[3]]
    schedule = {
        PULSE_AT: [("/activations", Float64MultiArray(data=pulse))],
        STEP_AT: [("/activations", Float64MultiArray(data=[r[0], step[1], r[2], r[3]])),
                  ("/activation/LR", Float64(data=step[0]))],
    }
    path = tmp_path_factory.mktemp("bag") / "run.mcap"
    record_run(path, sim, schedule, STEPS)
    return path


def run_cli(*argv):
    return cli.main([str(a) for a in argv])


def test_replay_reproduces_gaze(bag, tmp_path, capsys):
    out = tmp_path / "replay.json"
    code = run_cli("replay", bag, "--json", out)
    text = capsys.readouterr()
    r = json.loads(out.read_text())
    print(text.out)
    assert code == 0, text.out + text.err
    assert r["samples"] == STEPS + 1 and r["steps"] == STEPS
    assert r["commands_applied"] == 3
    assert r["max_difference_rad"] <= 1e-9, r
    assert not r["truncated"]
    assert "largest difference" in text.out and "coarse" in text.out and "calibrated" in text.out
    assert "step" in text.err  # progress


def test_replay_of_a_reduced_model_bag(small_rom, tmp_path, capsys):
    """A bag of backend rom replays on the same reduced-model file bit for bit; a file with other
    contents (its SHA-256 differs from the recorded one) is refused with a clear error."""
    rom_sim = Simulation("coarse", "calibrated", "left", backend="rom", rom=small_rom["path"])
    r = [rom_sim.rest_activations[m] for m in rom_sim.muscles]
    schedule = {2: [("/activations", Float64MultiArray(data=[r[0] - 0.05, r[1] + 0.2, r[2], r[3]]))]}
    path = tmp_path / "rom.mcap"
    record_run(path, rom_sim, schedule, 10)
    out = tmp_path / "replay.json"
    code = run_cli("replay", path, "--json", out)
    text = capsys.readouterr()
    assert code == 0, text.out + text.err
    res = json.loads(out.read_text())
    assert res["backend"] == "rom" and res["rom"] == str(small_rom["path"])
    assert res["max_difference_rad"] == 0.0 and res["steps"] == 10
    other = tmp_path / "other.npz"
    other.write_bytes(small_rom["path"].read_bytes() + b"\0")  # same model, other bytes
    code = run_cli("replay", path, "--rom", other)
    err = capsys.readouterr().err
    assert code == 2 and "SHA-256" in err and "--rom" in err


def _copy_with(src, dst, edit_gaze, until_ns):
    """Re-record `src` into `dst` message by message (same order and times) up to until_ns,
    passing each gaze message through edit_gaze(t_ns, msg)."""
    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message
    md = read_bag(src).metadata["eye_orbit"]
    with open(src, "rb") as f, Recorder(dst, chunk_size=4096) as rec:
        rec.add_metadata("eye_orbit", md)
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if message.log_time > until_ns:
                continue
            if channel.topic.endswith("/gaze"):
                msg = edit_gaze(message.log_time, deserialize_message(message.data, QuaternionStamped))
                rec.record(channel.topic, msg, message.log_time)
            else:
                rec.record(channel.topic, message.data, message.log_time, type_name=schema.name)


def test_tampered_gaze_fails(bag, tmp_path, capsys):
    bad = tmp_path / "tampered.mcap"
    t_bad = _ns(0.006)

    def edit(t, msg):
        if t == t_bad:
            msg.quaternion.z += 1e-6  # a 2e-6 rad rotation, well above the tolerance
        return msg
    _copy_with(bag, bad, edit, until_ns=_ns(0.008))
    code = run_cli("replay", bad)
    text = capsys.readouterr()
    assert code == 1, text.out + text.err
    assert "FAIL" in text.out and "t = 0.0060" in text.out


def test_replay_errors(bag, tmp_path, capsys):
    assert run_cli("replay", tmp_path / "missing.mcap") == 2
    assert "no such file" in capsys.readouterr().err
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not a bag at all")
    assert run_cli("replay", junk) == 2
    assert "not an MCAP file" in capsys.readouterr().err
    # no metadata record
    nometa = tmp_path / "nometa.mcap"
    b = read_bag(bag, decode=False)
    with Recorder(nometa) as rec:
        for topic, msgs in b.topics.items():
            for t, raw in msgs[:3]:
                rec.record(topic, raw, t, type_name=b.types[topic])
    assert run_cli("replay", nometa) == 2
    assert "no 'eye_orbit' metadata" in capsys.readouterr().err
    # another model hash: named, with the model/parameters it used
    other = tmp_path / "otherhash.mcap"
    md = dict(b.metadata["eye_orbit"], model_hash="0123456789abcdef")
    with Recorder(other) as rec:
        rec.add_metadata("eye_orbit", md)
        for topic, msgs in b.topics.items():
            for t, raw in msgs[:3]:
                rec.record(topic, raw, t, type_name=b.types[topic])
    assert run_cli("replay", other) == 2
    err = capsys.readouterr().err
    assert "model hash mismatch" in err and "0123456789abcdef" in err and "'coarse'" in err and "'calibrated'" in err


@pytest.fixture(scope="module")
def truncated(bag, tmp_path_factory):
    """The bag cut in the middle of a chunk half-way through, as a hard kill leaves it (the first
    chunks hold the schemas, so the cut keeps about a third of the state samples)."""
    from mcap.reader import make_reader
    with open(bag, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    k = len(chunks) // 2
    assert k >= 3, len(chunks)
    cut = chunks[k].chunk_start_offset + chunks[k].chunk_length // 2
    path = tmp_path_factory.mktemp("cut") / "cut.mcap"
    path.write_bytes(bag.read_bytes()[:cut])
    return path


def test_truncated_bag_replays_finished_chunks(bag, truncated, tmp_path):
    full = read_bag(bag)
    cut = read_bag(truncated)
    assert cut.truncated and 0 < cut.chunks < read_bag(bag).chunks
    n = len(cut.topics[f"{P}/gaze"])
    assert 5 < n < len(full.topics[f"{P}/gaze"])
    # through the console script, as a user runs it (also checks a fresh process replays exactly)
    exe = Path(sys.executable).parent / "eye-orbit"
    cmd = [str(exe)] if exe.is_file() else [sys.executable, "-m", "eye_orbit_core.cli"]
    out = tmp_path / "r.json"
    p = subprocess.run(cmd + ["replay", str(truncated), "--json", str(out)], capture_output=True, text=True,
                       timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "truncated" in p.stdout.lower() + p.stderr.lower()
    r = json.loads(out.read_text())
    assert r["truncated"] and r["samples"] == n and r["max_difference_rad"] <= 1e-9, r


def test_analyze(bag, tmp_path, capsys):
    out = tmp_path / "an"
    assert run_cli("analyze", bag, "--out", out) == 0
    text = capsys.readouterr().out
    s = json.loads((out / "summary.json").read_text())
    for name in ("gaze_angles", "gaze_speed", "muscle_tensions", "activations"):
        assert (out / f"{name}.png").stat().st_size > 5000, name
    assert len(s["movements"]) == 1, s["movements"]
    m = s["movements"][0]
    assert m["direction"] == "left"
    assert m["amplitude_deg"] > 0.5 and m["peak_velocity_deg_s"] > 20.0
    assert PULSE_AT * 1e-3 <= m["onset_s"] <= PULSE_AT * 1e-3 + 0.004
    assert set(m["peak_force_N"]) == {"LR", "MR", "SR", "IR"}
    assert m["peak_force_N"]["LR"] > m["peak_force_N"]["MR"]
    b = s["bag"]
    assert not b["truncated"] and abs(b["duration_s"] - STEPS * 1e-3) < 1e-12
    assert b["message_counts"][f"{P}/gaze"] == STEPS + 1
    assert b["message_counts"][f"{P}/activations"] == 2
    assert s["model"]["model"] == "coarse" and s["model"]["muscles"] == ["LR", "MR", "SR", "IR"]
    assert s["real_time_factor_measured"] == pytest.approx(0.0421)
    assert "1 movement" in text and "left" in text


def test_analyze_reads_the_activation_state(tmp_path, capsys):
    """A run with activation dynamics (the reduced model, for speed): the commands are the
    neural drive, and analyze reports the activation the node recorded on ~/activation_state,
    which follows the drive by the closed form of the first-order dynamics."""
    sim = Simulation("coarse", "calibrated", "left", backend="rom", activation_dynamics=True)
    tau = sim.activation_dynamics.tau_activation
    drive = dict(sim.rest_activations, LR=0.5)
    path = tmp_path / "drive.mcap"
    record_run(path, sim, {PULSE_AT: [("/activations", Float64MultiArray(data=[drive[m] for m in sim.muscles]))]},
               STEPS)
    out = tmp_path / "an"
    assert run_cli("analyze", path, "--out", out) == 0
    assert "activation dynamics: 31 activation states" in capsys.readouterr().out
    s = json.loads((out / "summary.json").read_text())
    a = s["activation_state"]
    assert a["topic"] == f"{P}/activation_state" and a["samples"] == STEPS + 1
    a0 = sim.rest_activations["LR"]
    expected = drive["LR"] + (a0 - drive["LR"]) * np.exp(-(STEPS - PULSE_AT) * sim.dt / tau)
    assert a["final"]["LR"] == pytest.approx(expected, abs=1e-9)
    assert a0 < a["peak"]["LR"] < drive["LR"]  # it lags the drive
    assert a["final"]["MR"] == pytest.approx(sim.rest_activations["MR"], abs=1e-12)
    assert (out / "activations.png").stat().st_size > 5000


def test_bag_tools_need_no_ros(tmp_path):
    """`eye-orbit analyze` and replay's bag reading (of the shipped seed bag) run in a process
    that never imports rclpy or eye_orbit_ros (the core does not depend on the ROS layer)."""
    bag = ROOT / "bags" / "saccade_paper_ramp_seed_coarse.mcap"
    code = ("import sys, json\n"
            "from eye_orbit_core import bag, cli, node_bag, replay\n"
            f"assert cli.main(['analyze', {str(bag)!r}, '--out', {str(tmp_path / 'an')!r}]) == 0\n"
            f"_, b = bag.open_bag({str(bag)!r})\n"
            f"assert node_bag.read_commands(b.path, node_bag.find_topics(b.topics))\n"
            "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'eye_orbit_ros'))))\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, cwd=str(ROOT))
    assert p.returncode == 0, p.stdout + p.stderr
    assert json.loads(p.stdout.strip().splitlines()[-1]) == []


def test_analyze_truncated(truncated, tmp_path, capsys):
    out = tmp_path / "an"
    assert run_cli("analyze", truncated, "--out", out) == 0
    text = capsys.readouterr()
    assert "TRUNCATED" in text.out
    s = json.loads((out / "summary.json").read_text())
    assert s["bag"]["truncated"] and "truncated" in s["bag"]["message"]
    assert (out / "gaze_angles.png").is_file()


def test_analyze_errors(tmp_path, capsys):
    assert run_cli("analyze", tmp_path / "nope.mcap", "--out", tmp_path / "o") == 2
    assert "no such file" in capsys.readouterr().err
    txt = tmp_path / "bag.csv"
    txt.write_text("time,LR\n0,0.1\n")
    assert run_cli("analyze", txt, "--out", tmp_path / "o") == 2
    assert "not an MCAP file" in capsys.readouterr().err


def test_quaternion_angle():
    from eye_orbit_core.rigid import quaternion
    from eye_orbit_core.gaze import fick_matrix
    R1, R2 = fick_matrix(0.1, -0.05, 0.02), fick_matrix(0.1 + 3e-10, -0.05, 0.02)
    q1, q2 = quaternion(R1), quaternion(R2)
    assert quaternion_angle(q1, q2)[0] == pytest.approx(3e-10, rel=1e-3)
    assert quaternion_angle(q1, -q1)[0] == 0.0  # q and -q are the same rotation


def test_command_timeline_order():
    cmds = [(0, None, [0.1, 0.2]), (5, None, [0.3, 0.4]), (5, "A", 0.9), (7, "B", 0.5)]
    ts, rows = command_timeline(cmds, ["A", "B"], [0.0, 0.0])
    assert ts.tolist() == [0, 5, 7]
    assert rows.tolist() == [[0.1, 0.2], [0.9, 0.4], [0.9, 0.5]]
    with pytest.raises(BagError, match="3 values for 2 muscles"):
        command_timeline([(1, None, [0, 0, 0])], ["A", "B"], [0, 0])
    with pytest.raises(BagError, match="unknown muscle 'C'"):
        command_timeline([(1, "C", 0.2)], ["A", "B"], [0, 0])
