"""The package as a ROS user installs it: the repo in a fresh workspace's src/, a plain
`colcon build` (files copied, no --symlink-install), each executable started from the workspace's
install/eye_orbit_ros/lib/eye_orbit_ros/ in the sourced workspace; and `pip install --target`.
Both installs hold copies of the package, so they only work when the parameter sets and the
meshes ship as package data (nothing may be read from the source tree).

The copies are made of the files git tracks plus untracked, not ignored ones (what a clone of
this checkout would hold), with one extra file in a nested folder under eye_orbit_core/data/
that shows that data subfolders ship too. The resting equilibrium is read from (or computed
into) the usual cache ($EYE_ORBIT_CACHE): it is keyed by the model, so sharing it is safe.
"""
import os
import queue
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from conftest import ros_test_node
from test_packaging import in_ci

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
PKG = "eye_orbit_ros"
DATA = Path("eye_orbit_core") / "data"
PROBE = DATA / "_probe" / "nested" / "probe.txt"  # only in the copies: a data subfolder ships
DOMAIN = 215 + os.getpid() % 17  # own ROS domain: no cross-talk with other tests on this machine
FOREIGN = ("PYTHONPATH", "AMENT_PREFIX_PATH", "COLCON_PREFIX_PATH")  # this run's own packages


def clean_env(**extra):
    """This process's environment without paths to its own copy of the packages."""
    env = {k: v for k, v in os.environ.items() if k not in FOREIGN}
    env.update(PYTHONUNBUFFERED="1", **extra)
    return env


def copy_checkout(dest):
    """Copy the checkout's files (tracked + untracked, not ignored; symlinks stay symlinks) and
    add PROBE; returns {path relative to dest: content} of the package data the copy holds."""
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.fail(f"{ROOT} is not a git checkout (or git is missing): cannot tell its files")
    names = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-co", "--exclude-standard", "-z"],
                           capture_output=True, check=True).stdout.decode().split("\0")
    for name in filter(None, names):
        src, dst = ROOT / name, dest / name
        if not src.is_symlink() and not src.exists():
            continue  # deleted in the working tree
        dst.parent.mkdir(parents=True, exist_ok=True)
        if src.is_symlink():
            os.symlink(os.readlink(src), dst)
        else:
            shutil.copy2(src, dst)
    (dest / PROBE).parent.mkdir(parents=True)
    (dest / PROBE).write_text("a file in a nested data folder\n")
    data = {}
    for d, _, files in os.walk(dest / DATA, followlinks=True):  # through the config link
        data.update({Path(d, f).relative_to(dest): Path(d, f).read_bytes() for f in files})
    assert PROBE in data and DATA / "config" / "calibrated.yaml" in data, sorted(data)
    return data


def expect_copies(site, data):
    """Every package-data file is a regular file in `site` with the source's content."""
    for rel, content in data.items():
        got = site / rel
        assert got.is_file() and not got.is_symlink(), f"{rel} missing (or a link) in {site}"
        assert got.read_bytes() == content, f"{got} differs from the source's {rel}"


# what a user runs first: the shipped parameter sets and the coarse mesh, from the installed copy
LOAD_CHECK = """
import eye_orbit_core
from eye_orbit_core import config, mesh_io
print(eye_orbit_core.__file__)
assert config.known_sets() == {sets!r}, config.known_sets()
for name in config.known_sets():
    config.load(name)
print(len(mesh_io.load("coarse").nodes), "nodes")
"""


def check_loads(python, env, cwd, prefix):
    sets = sorted(p.stem for p in (ROOT / "config").glob("*.yaml"))
    r = subprocess.run([python, "-c", LOAD_CHECK.format(sets=sets)], env=env, cwd=cwd,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    module_file, nodes = r.stdout.splitlines()
    assert Path(module_file).resolve().is_relative_to(Path(prefix).resolve()), \
        f"imported {module_file}, not the copy in {prefix}"
    assert int(nodes.split()[0]) > 0


# ---------------------------------------------------------------- pip install --target


def test_pip_target_install_ships_package_data(tmp_path):
    src, target = tmp_path / "src", tmp_path / "target"
    data = copy_checkout(src)
    r = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                        "--target", str(target), str(src)], env=clean_env(), capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    expect_copies(target, data)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    shutil.rmtree(src)  # nothing may be read from the sources
    check_loads(sys.executable, clean_env(PYTHONPATH=str(target)), elsewhere, target)


# ---------------------------------------------------------------- plain colcon build


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """(workspace, package data of its sources) after a plain `colcon build`."""
    colcon = Path(sys.executable).with_name("colcon")
    if not colcon.is_file():
        msg = f"no colcon next to {sys.executable}"
        if in_ci():
            pytest.fail(msg + " -- in CI the set-up must have installed it")
        pytest.skip(msg)
    ws = tmp_path_factory.mktemp("ws")
    data = copy_checkout(ws / "src" / "eye_orbit")
    r = subprocess.run([str(colcon), "build"], cwd=ws, env=clean_env(), capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    shutil.rmtree(ws / "src")  # nothing may be read from the sources
    return ws, data


@pytest.fixture(scope="module")
def workspace(built):
    return built[0]


@pytest.fixture(scope="module")
def ws_env(workspace):
    """The environment of a shell that sourced the workspace's install/setup.bash."""
    r = subprocess.run(["bash", "-c", 'source install/setup.bash && env -0'], cwd=workspace, env=clean_env(),
                       capture_output=True, check=True, timeout=60)
    env = dict(line.split("=", 1) for line in r.stdout.decode().split("\0") if "=" in line)
    assert str(workspace / "install" / PKG) in env.get("AMENT_PREFIX_PATH", ""), env.get("AMENT_PREFIX_PATH")
    return env


def exe(workspace, name):
    path = workspace / "install" / PKG / "lib" / PKG / name
    assert os.access(path, os.X_OK), f"{path} missing"
    return path


def shebang_python(path):
    return path.read_text().splitlines()[0][2:].split()[0]


def test_colcon_build_ships_package_data(built):
    workspace, data = built
    sites = list((workspace / "install" / PKG / "lib").glob("python3*/site-packages"))
    assert len(sites) == 1, sites
    expect_copies(sites[0], data)


def test_workspace_imports_its_own_copy(workspace, ws_env, tmp_path):
    python = shebang_python(exe(workspace, "eye-orbit"))
    check_loads(python, ws_env, tmp_path, workspace / "install" / PKG)


def test_eye_orbit_cli_runs(workspace, ws_env, tmp_path):
    cli = str(exe(workspace, "eye-orbit"))
    r = subprocess.run([cli, "--help"], env=ws_env, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.startswith("usage: eye-orbit"), r.stdout + r.stderr
    # a command that reads a shipped parameter set
    out = tmp_path / "curve.json"
    r = subprocess.run([cli, "material-curve", "--parameter-set", "calibrated", "--json", str(out)],
                       env=ws_env, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert out.stat().st_size > 0


class Child:
    """A started executable whose merged stdout/stderr lines are read as they come."""

    def __init__(self, cmd, env, cwd):
        self.proc = subprocess.Popen(cmd, env=env, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True)
        self.lines, self._new = [], queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())
            self._new.put(line)
        self._new.put(None)  # end of output

    @property
    def output(self):
        return "\n".join(self.lines)

    def wait_for(self, text, timeout):
        """Block until a line contains `text`; fail on timeout or when the process ends first."""
        end = time.monotonic() + timeout
        while True:
            try:
                line = self._new.get(timeout=max(0.0, end - time.monotonic()))
            except queue.Empty:
                pytest.fail(f"no {text!r} within {timeout} s:\n{self.output}")
            if line is None:
                pytest.fail(f"exited ({self.proc.wait()}) before {text!r}:\n{self.output}")
            if text in line:
                return line

    def stop(self, timeout=60):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            pytest.fail(f"did not exit within {timeout} s after SIGINT:\n{self.output}")


def test_eye_dynamics_starts(workspace, ws_env, tmp_path):
    env = dict(ws_env, ROS_DOMAIN_ID=str(DOMAIN))
    node = Child([str(exe(workspace, "eye_dynamics"))], env, tmp_path)
    try:
        ready = node.wait_for("ready:", timeout=900)  # the first start on a machine computes the rest
    finally:
        rc = node.stop()
    assert "coarse / calibrated" in ready, ready
    assert rc == 0, node.output
    assert "Traceback" not in node.output, node.output


@pytest.fixture(scope="module")
def ros():
    yield from ros_test_node("workspace_install_test", DOMAIN)


def test_saccade_generator_plans_and_publishes(workspace, ws_env, tmp_path, ros):
    """One small saccade planned on the FE model (search:=false: the static step solves, without
    the minutes-long dynamic search of the pulse), published on the /clock this test plays."""
    rclpy, ctx, node = ros
    from builtin_interfaces.msg import Time
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64MultiArray
    topic, dt = "/workspace_test/activations", 0.001
    got = []
    clock = node.create_publisher(Clock, "/clock", QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
    sub = node.create_subscription(Float64MultiArray, topic, lambda m: got.append(list(m.data)),
                                   QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    gen = Child([str(exe(workspace, "saccade_generator")), "--ros-args", "-p", f"topic:={topic}",
                 "-p", "targets_deg:=[-2.0]", "-p", "search:=false", "-p", "start_delay:=0.005"],
                dict(ws_env, ROS_DOMAIN_ID=str(DOMAIN)), tmp_path)
    try:
        gen.wait_for("ready: 1 movement(s)", timeout=900)
        end = time.monotonic() + 120
        while not (clock.get_subscription_count() and node.count_publishers(topic)):
            assert time.monotonic() < end, "the generator's /clock subscription and publisher never matched"
            ex.spin_once(timeout_sec=0.01)
        t, end = 0.0, time.monotonic() + 300
        while gen.proc.poll() is None:  # it exits by itself 0.1 s after its sequence
            assert time.monotonic() < end, f"no 'sequence finished' by t = {t:.3f} s:\n{gen.output}"
            t = round(t + dt, 6)
            clock.publish(Clock(clock=Time(sec=int(t), nanosec=int(round((t - int(t)) * 1e9)))))
            n, wait = len(got), time.monotonic() + 0.5  # one tick at a time: wait for its answer
            while len(got) == n and gen.proc.poll() is None and time.monotonic() < wait:
                ex.spin_once(timeout_sec=0.002)
    finally:
        rc = gen.stop()
        ex.remove_node(node)
        node.destroy_subscription(sub)
        node.destroy_publisher(clock)
    assert rc == 0, gen.output
    assert "planning 2.0 deg right from +0.0 deg" in gen.output and "sequence finished" in gen.output, gen.output
    assert len(got) >= 100 and all(len(a) == 4 for a in got), (len(got), got[:3])
    # muscle order LR, MR, SR, IR: a burst of the MR with the LR silenced, then a lower MR step
    peak = max(got, key=lambda a: a[1])
    assert peak[0] == 0.0 and peak[1] > got[-1][1] > got[0][1], (got[0], peak, got[-1])
