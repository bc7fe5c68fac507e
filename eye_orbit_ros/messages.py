"""Simulation outputs -> the ROS messages of the eye_dynamics interface (ros_interface.md):
state topics, /clock, commands as recorded, markers and diagnostics. The node publishes these;
the offline tools and the tests build the same messages from the same code.
"""
import numpy as np

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, QuaternionStamped, Vector3Stamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Float64, Float64MultiArray, MultiArrayDimension
from visualization_msgs.msg import Marker, MarkerArray

from eye_orbit_core.runner import ns

__all__ = ["ns", "stamp", "clock", "command", "activation_state", "StateMessages", "MusclePaths", "Markers", "diagnostics",
           "STATE_TOPICS"]

# the state topics, relative to the node (~/<name>), in publication order
STATE_TOPICS = ("joint_states", "gaze", "gaze_direction", "muscle_states", "muscle_forces")
_LEVEL = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN, "error": DiagnosticStatus.ERROR}


def stamp(t_ns):
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nsec)


def clock(t_ns):
    return Clock(clock=stamp(t_ns))


def command(value):
    """A command as applied (after clipping): a list -> ~/activations, a float -> ~/activation/<m>."""
    if isinstance(value, (list, tuple, np.ndarray)):
        return Float64MultiArray(data=[float(v) for v in value])
    return Float64(data=float(value))


def activation_state(o, muscles):
    """~/activation_state: the activation of each muscle (Simulation.outputs()["activation"]), in
    `muscles` order, published when the node runs with activation dynamics."""
    n = len(muscles)
    msg = Float64MultiArray(data=[float(o["activation"][m]) for m in muscles])
    msg.layout.dim = [MultiArrayDimension(label="muscle", size=n, stride=n)]
    return msg


class StateMessages:
    """Simulation.outputs() -> {state topic name: message}, all stamped with simulation time."""

    def __init__(self, muscles, joint_names, frame_id):
        self.muscles = list(muscles)
        self.joint_names = list(joint_names)
        self.frame_id = frame_id

    def __call__(self, o, t_ns):
        js = JointState()
        js.header.stamp, js.header.frame_id = stamp(t_ns), self.frame_id
        js.name = self.joint_names
        js.position, js.velocity, js.effort = (np.asarray(o[k], float).tolist()
                                               for k in ("fick", "fick_rate", "joint_effort"))
        q = QuaternionStamped()
        q.header = js.header
        q.quaternion.x, q.quaternion.y, q.quaternion.z, q.quaternion.w = (float(v) for v in o["quaternion_xyzw"])
        d = Vector3Stamped()
        d.header = js.header
        d.vector.x, d.vector.y, d.vector.z = (float(v) for v in o["line_of_sight"])
        ms = JointState()
        ms.header = js.header
        ms.name = self.muscles
        ms.position = [float(o["muscle_length"][m]) for m in self.muscles]
        ms.velocity = [float(o["muscle_length_rate"][m]) for m in self.muscles]
        ms.effort = [float(o["muscle_tension"][m]) for m in self.muscles]
        f = Float64MultiArray()
        n = len(self.muscles)
        f.layout.dim = [MultiArrayDimension(label="muscle", size=n, stride=n)]
        f.data = list(ms.effort)
        return dict(zip(STATE_TOPICS, (js, q, d, ms, f)))


class MusclePaths:
    """Muscle centre lines for the markers: each muscle's nodes binned by their reference position
    between origin and insertion; a line point is the mean current position of one bin."""

    BINS = 12

    def __init__(self, model):
        mesh = model.mesh
        self.bins = {}
        for m in model.meshed_muscles:  # the oblique cables draw their own path
            nodes = np.unique(model._muscle_asm[m].tets)
            o = mesh.nodes[mesh.node_sets[f"{m}_origin"]].mean(axis=0)
            i = mesh.nodes[mesh.node_sets[f"{m}_insertion"]].mean(axis=0)
            do = np.linalg.norm(mesh.nodes[nodes] - o, axis=1)
            di = np.linalg.norm(mesh.nodes[nodes] - i, axis=1)
            s = do / (do + di)
            k = np.minimum((s * self.BINS).astype(int), self.BINS - 1)
            self.bins[m] = [nodes[k == b] for b in range(self.BINS) if np.any(k == b)]

    def points(self, model, state, origin):
        u, _, _ = model.problem.node_fields(state, dynamic=False)
        x = model.mesh.nodes + u - origin
        out = {m: [x[b].mean(axis=0) for b in bins] for m, bins in self.bins.items()}
        bs = state.bodies[0]
        out.update({m: list(c.path_points(bs.c, bs.R) - origin) for m, c in model.cables.items()})
        return {m: out[m] for m in model.muscles}


class Markers:
    """~/markers: the globe (oriented with the eye), the line of sight, one line strip per muscle."""

    def __init__(self, sim, frame_id):
        self.model = sim.model
        self.paths = MusclePaths(sim.model)
        self.origin = np.asarray(sim.model.globe.centre, float)
        self.radius = float(sim.cfg["globe"]["radius"])
        self.frame_id = frame_id

    def _marker(self, mid, kind, ns_, rgba, t_ns):
        mk = Marker()
        mk.header.stamp, mk.header.frame_id = stamp(t_ns), self.frame_id
        mk.ns, mk.id, mk.type, mk.action = ns_, mid, kind, Marker.ADD
        mk.pose.orientation.w = 1.0
        mk.color = ColorRGBA(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])
        return mk

    def __call__(self, o, state, t_ns):
        centre = state.bodies[0].c
        arr = MarkerArray()
        g = self._marker(0, Marker.SPHERE, "globe", (0.95, 0.95, 0.9, 0.6), t_ns)
        g.pose.position = Point(x=float(centre[0]), y=float(centre[1]), z=float(centre[2]))
        qx, qy, qz, qw = (float(v) for v in o["quaternion_xyzw"])
        g.pose.orientation.x, g.pose.orientation.y, g.pose.orientation.z, g.pose.orientation.w = qx, qy, qz, qw
        g.scale.x = g.scale.y = g.scale.z = 2.0 * self.radius
        arr.markers.append(g)
        a = self._marker(1, Marker.ARROW, "line_of_sight", (0.1, 0.8, 0.1, 1.0), t_ns)
        tip = centre + 2.5 * self.radius * np.asarray(o["line_of_sight"])
        a.points = [Point(x=float(centre[0]), y=float(centre[1]), z=float(centre[2])),
                    Point(x=float(tip[0]), y=float(tip[1]), z=float(tip[2]))]
        a.scale.x, a.scale.y, a.scale.z = 0.0008, 0.0016, 0.002
        arr.markers.append(a)
        for i, (m, pts) in enumerate(self.paths.points(self.model, state, self.origin).items()):
            ls = self._marker(2 + i, Marker.LINE_STRIP, "muscle_paths", (0.8, 0.2, 0.2, 1.0), t_ns)
            ls.scale.x = 0.001
            ls.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in pts]
            ls.text = m
            arr.markers.append(ls)
        return arr


def _fmt(value, spec):
    return "n/a" if value is None else format(value, spec)


def diagnostics(status, name, sim, description, log_file=""):
    """A runner Status -> /diagnostics: one DiagnosticStatus `name`, hardware_id
    eye_orbit/<model>/<hash>, stamped with the sim time of the last published output.
    `description` is sim.describe(): the backend that runs and, for rom, its file and hash."""
    c = status.counters
    st = DiagnosticStatus(name=name, hardware_id=f"eye_orbit/{sim.model_name}/{sim.model_hash}",
                          level=_LEVEL[status.level], message=status.message)
    kv = {
        "state": status.state,
        "target_real_time_factor": f"{status.target_rtf:.6g}",
        "measured_real_time_factor": _fmt(status.measured_rtf, ".6g"),
        "sim_time": f"{status.sim_time:.9f}",
        "steps": str(c["steps"]),
        "steps_in_window": str(status.steps_in_window),
        "step_wall_time_mean_ms": _fmt(None if status.step_wall_mean is None else 1e3 * status.step_wall_mean, ".3f"),
        "step_wall_time_max_ms": _fmt(None if status.step_wall_max is None else 1e3 * status.step_wall_max, ".3f"),
        "newton_iterations_mean": _fmt(status.iterations_mean, ".3f"),
        "newton_iterations_last": _fmt(status.iterations_last, "d"),
        "residual_last": _fmt(status.residual_last, ".3e"),
        "substeps_max_in_window": _fmt(status.substeps_max, "d"),
        "messages_received": str(c["received"]),
        "rejected_messages": str(c["rejected_nonfinite"] + c["rejected_length"]),
        "rejected_nonfinite": str(c["rejected_nonfinite"]),
        "rejected_wrong_length": str(c["rejected_length"]),
        "clipped_messages": str(c["clipped"]),
        "superseded_messages": str(c["superseded"]),
        "applied_commands": str(c["applied"]),
        "command_timeouts": str(c["timeouts"]),
        "solver_failures": str(c["solver_failures"]),
        "nonfinite_outputs_dropped": str(c["nonfinite_outputs"]),
        "model": sim.model_name,
        "model_hash": sim.model_hash,
        "parameter_set": sim.parameter_set,
        "dt": repr(sim.dt),
        "backend": description["backend"],
        "rom_file": str(description.get("rom_file", "")),
        "rom_sha256": str(description.get("rom_sha256", "")),
        "envelope_warnings": "; ".join(status.envelope_warnings),
        "log_file": log_file,
    }
    st.values = [KeyValue(key=k, value=v) for k, v in kv.items()]
    arr = DiagnosticArray(status=[st])
    arr.header.stamp = stamp(status.last_output_ns)
    return arr
