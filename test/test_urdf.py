"""The shipped robot descriptions (urdf/): their joints are the node's joint_states, and the
chain of those joints, posed with the angles the node publishes, is the orientation the node
publishes on ~/gaze, so RViz's robot model shows the eye where it is. Plain XML, no ROS."""
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from eye_orbit_core.gaze import fick_angles, fick_matrix, line_of_sight
from eye_orbit_core.rigid import quaternion
from eye_orbit_ros.parameters import defaults_for_eye

ROOT = Path(__file__).resolve().parents[1]
URDF = ROOT / "urdf"
GLOBE_RADIUS = 0.012  # m, config globe.radius
HALF_IPD = 0.032      # m, head link to each globe centre


def load(name):
    robot = ET.parse(URDF / name).getroot()
    assert robot.tag == "robot"
    return robot


def joints(robot):
    return {j.get("name"): j for j in robot.findall("joint")}


def vec(element, attr, default="0 0 0"):
    return np.array([float(v) for v in (element.get(attr) if element is not None else default).split()])


def rpy_matrix(r, p, y):
    """URDF origin rpy: fixed-axis roll about x, then pitch about y, then yaw about z."""
    return fick_matrix(y, p, r)


def axis_rotation(axis, angle):
    """Rotation by `angle` about the unit `axis` (Rodrigues)."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def chain(robot, root, leaf):
    """The joints from link `root` to link `leaf`, in order (each joint's parent is the previous child)."""
    by_child = {j.find("child").get("link"): j for j in robot.findall("joint")}
    out, link = [], leaf
    while link != root:
        assert link in by_child, f"link {link} is not below {root}"
        j = by_child[link]
        out.append(j)
        link = j.find("parent").get("link")
    return out[::-1]


def pose(robot, root, leaf, positions):
    """(rotation, translation) of `leaf` in `root`'s frame with joint `positions` {name: rad}."""
    R, x = np.eye(3), np.zeros(3)
    for j in chain(robot, root, leaf):
        origin = j.find("origin")
        x = x + R @ vec(origin, "xyz")
        R = R @ rpy_matrix(*vec(origin, "rpy"))
        if j.get("type") == "revolute":
            R = R @ axis_rotation(vec(j.find("axis"), "xyz", "1 0 0"), positions[j.get("name")])
        else:
            assert j.get("type") == "fixed", j.get("name")
    return R, x


def eye_rotations(rng, n=20):
    """Globe rotations inside the oculomotor range: random Fick angles, and the axes alone."""
    angles = [(0.3, 0.0, 0.0), (0.0, 0.3, 0.0), (0.0, 0.0, 0.2), (-0.5, 0.4, -0.1)]
    angles += [tuple(rng.uniform([-0.8, -0.7, -0.4], [0.8, 0.7, 0.4])) for _ in range(n)]
    return [fick_matrix(*a) for a in angles]


@pytest.mark.parametrize("eye", ["left", "right"])
def test_single_eye_joints_are_the_nodes(eye):
    robot = load(f"{eye}_eye.urdf")
    want = defaults_for_eye(eye)
    js = joints(robot)
    assert sorted(js) == sorted(want["joint_names"])
    globe = f"{eye}_globe"
    path = chain(robot, want["frame_id"], globe)
    assert [j.get("name") for j in path] == want["joint_names"]  # yaw, then pitch, then roll
    assert [j.get("type") for j in path] == ["revolute"] * 3
    assert [tuple(vec(j.find("axis"), "xyz")) for j in path] == [(0, 0, 1), (0, 1, 0), (1, 0, 0)]
    for j in path:
        limit = j.find("limit")
        assert float(limit.get("lower")) < 0 < float(limit.get("upper")), j.get("name")
    # the node's frame_id is the tree's root: no joint has it as a child
    assert want["frame_id"] not in {j.find("child").get("link") for j in js.values()}
    radius = robot.find(f"link[@name='{globe}']/visual/geometry/sphere").get("radius")
    assert float(radius) == GLOBE_RADIUS


@pytest.mark.parametrize("name, eye", [("left_eye.urdf", "left"), ("right_eye.urdf", "right"),
                                       ("eyes.urdf", "left"), ("eyes.urdf", "right")])
def test_chain_at_the_published_angles_is_the_published_orientation(name, eye, rng):
    """Pose the URDF with the joint_states the node publishes for a globe rotation R (its Fick
    angles, in joint_names order, built by the node's own message code) and compare with what it
    publishes on ~/gaze and ~/gaze_direction for R."""
    messages = pytest.importorskip("eye_orbit_ros.messages")  # ROS message types
    robot = load(name)
    d = defaults_for_eye(eye)
    root = d["frame_id"]
    state = messages.StateMessages(["LR", "MR", "SR", "IR"], d["joint_names"], d["frame_id"])
    for R in eye_rotations(rng):
        outputs = {"fick": fick_angles(R), "fick_rate": np.zeros(3), "joint_effort": np.zeros(3),
                   "quaternion_xyzw": quaternion(R), "line_of_sight": line_of_sight(R),
                   "muscle_length": dict.fromkeys("LR MR SR IR".split(), 0.04),
                   "muscle_length_rate": dict.fromkeys("LR MR SR IR".split(), 0.0),
                   "muscle_tension": dict.fromkeys("LR MR SR IR".split(), 0.1)}
        msgs = state(outputs, 0)
        js = msgs["joint_states"]
        R_urdf, x = pose(robot, root, f"{eye}_globe", dict(zip(js.name, js.position)))
        assert np.allclose(x, 0.0)  # the globe centre is the orbit frame's origin
        q = msgs["gaze"].quaternion
        q_urdf = quaternion(R_urdf)
        assert min(np.linalg.norm(q_urdf - s * np.array([q.x, q.y, q.z, q.w])) for s in (1, -1)) < 1e-12
        v = msgs["gaze_direction"].vector
        assert np.allclose(R_urdf[:, 0], [v.x, v.y, v.z], atol=1e-12)  # the globe link's x is the line of sight


def test_positive_yaw_looks_left_positive_pitch_looks_down():
    """ros_interface.md's signs, through the URDF: +yaw turns the line of sight to +y, +pitch to -z."""
    robot = load("left_eye.urdf")
    R, _ = pose(robot, "left_orbit", "left_globe", {"left_eye_yaw": 0.2, "left_eye_pitch": 0.0, "left_eye_roll": 0.0})
    assert R[1, 0] > 0.19
    R, _ = pose(robot, "left_orbit", "left_globe", {"left_eye_yaw": 0.0, "left_eye_pitch": 0.2, "left_eye_roll": 0.0})
    assert R[2, 0] < -0.19


def test_two_eyes_hang_from_the_head_at_their_orbits():
    robot = load("eyes.urdf")
    names = set(joints(robot))
    for eye, side in (("left", 1.0), ("right", -1.0)):
        d = defaults_for_eye(eye)
        assert set(d["joint_names"]) <= names
        R, x = pose(robot, "head", d["frame_id"], {})
        assert np.allclose(R, np.eye(3))  # orbits parallel to the head: one gaze vector serves both
        assert np.allclose(x, [0.0, side * HALF_IPD, 0.0])  # the left eye on the subject's left (+y)
        assert [j.get("name") for j in chain(robot, "head", f"{eye}_globe")] == [f"head_to_{eye}_orbit"] + d["joint_names"]
    assert names == {"head_to_left_orbit", "head_to_right_orbit"} | {
        n for eye in ("left", "right") for n in defaults_for_eye(eye)["joint_names"]}


def test_the_descriptions_are_installed():
    """colcon installs every description where the launch files look (share/eye_orbit_ros/urdf)."""
    from conftest import INSTALLED, require_installed
    share = INSTALLED.parents[1] / "share" / "eye_orbit_ros" / "urdf"
    shipped = sorted(p.name for p in URDF.glob("*.urdf"))
    assert shipped == ["eyes.urdf", "left_eye.urdf", "right_eye.urdf"]
    for name in shipped:
        require_installed(share / name)
        assert (share / name).read_bytes() == (URDF / name).read_bytes(), name
