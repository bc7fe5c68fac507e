"""The `eye_dynamics` node's parameters, written once: name, default, description, range or
choices, read-only. The node declares exactly these; both launch files build their arguments
from them. Plain Python (no rclpy), so a launch file can import it without starting anything.

Defaults of None are computed at start: `dt` from the model, `joint_names` and `frame_id` from
`eye`, `muscle_names` and `rest_activations` from the model and its resting equilibrium.
"""
from dataclasses import dataclass

__all__ = ["Parameter", "PARAMETERS", "BY_NAME", "defaults_for_eye", "check", "launch_arguments",
           "launch_text"]


@dataclass(frozen=True)
class Parameter:
    name: str
    default: object          # None: computed at start (see the module docstring)
    description: str
    read_only: bool = True
    range: tuple = None      # (low, high) for doubles, both included unless low_open
    low_open: bool = False
    choices: tuple = None    # allowed values of a string

    @property
    def launch_argument(self):
        """The launch argument of this parameter ('log.enabled' -> 'log_enabled'), or None when
        its default is computed at start (a launch file cannot leave it unset)."""
        return None if self.default is None else self.name.replace(".", "_")

    def range_text(self):
        if self.range is not None:
            lo, hi = self.range
            return f"{'(' if self.low_open else '['}{lo:g}, {hi:g}]"
        if self.choices is not None:
            return " | ".join(self.choices)
        return ""


PARAMETERS = (
    Parameter("model", "coarse", "preset name (coarse, paper; coarse6, paper6 with the obliques) or path to a model YAML"),
    Parameter("parameter_set", "calibrated", "calibrated, seed, or a parameter YAML path"),
    Parameter("backend", "rom", "rom (the hyper-reduced model trained from the FE model: real time) or fe "
                                "(the full FE model)", choices=("rom", "fe")),
    Parameter("rom", "", "path of a trained reduced model (backend rom); '' = the one shipped for the model"),
    Parameter("eye", "left", "left or right (right mirrors the geometry)", choices=("left", "right")),
    Parameter("dt", None, "integrator step, s (default: the model's)", range=(1e-5, 1e-2)),
    Parameter("real_time_factor", 1.0, "simulated s per wall s; 0 = as fast as possible",
              read_only=False, range=(0.0, 100.0)),
    Parameter("output_rate_hz", 200.0, "state topics rate in simulated time, Hz", read_only=False,
              range=(0.0, 1000.0), low_open=True),
    Parameter("publish_clock", True, "publish /clock (the node is the time source)"),
    Parameter("start_paused", False, "start paused (use ~/pause false or ~/step)"),
    Parameter("joint_names", None, "Fick yaw, pitch, roll joint names (default <eye>_eye_yaw, ...)"),
    Parameter("frame_id", None, "orbit frame of all stamped outputs (default <eye>_orbit)"),
    Parameter("activation_dynamics", False, "true: the command topics are the neural drive (excitation) and the "
                                            "activation follows it by first-order dynamics with the parameter set's "
                                            "time constants, published on ~/activation_state; false: they are the "
                                            "activation itself"),
    Parameter("command_timeout", 0.0, "simulated s without a command before timeout_behavior; 0 = never",
              read_only=False, range=(0.0, 3600.0)),
    Parameter("timeout_behavior", "hold", "hold (keep the last command) or rest (resting activations)",
              read_only=False, choices=("hold", "rest")),
    Parameter("log.enabled", False, "built-in MCAP recorder"),
    Parameter("log.path", "", "bag file, or a directory (ends with '/') for a timestamped file; "
                              "'' = bags/eye_dynamics_<timestamp>.mcap"),
    Parameter("log.compression", "zstd", "chunk compression of the bag", choices=("zstd", "lz4", "none")),
    Parameter("publish_markers", False, "publish ~/markers (globe, line of sight, muscle paths)", read_only=False),
    Parameter("progress_period", 3.0, "wall s between the running node's progress log lines; 0 = none",
              read_only=False, range=(0.0, 3600.0)),
    Parameter("muscle_names", None, "from the model"),
    Parameter("rest_activations", None, "activations of the resting equilibrium (computed from the model)"),
)
BY_NAME = {p.name: p for p in PARAMETERS}


def defaults_for_eye(eye):
    """The defaults that follow from `eye`."""
    return {"joint_names": [f"{eye}_eye_yaw", f"{eye}_eye_pitch", f"{eye}_eye_roll"], "frame_id": f"{eye}_orbit"}


def check(name, value):
    """None if `value` is allowed for parameter `name`, else the reason (names the parameter)."""
    p = BY_NAME[name]
    if p.range is not None:
        lo, hi = p.range
        if not isinstance(value, (int, float)) or not (lo < value if p.low_open else lo <= value) or not value <= hi:
            return f"parameter {name} must be in {p.range_text()}, got {value!r}"
    if p.choices is not None and value not in p.choices:
        return f"parameter {name} must be one of {', '.join(repr(c) for c in p.choices)}, got {value!r}"
    return None


def launch_text(value):
    """A default as a launch argument string (launch arguments are text: 'true', '1.0')."""
    return str(value).lower() if isinstance(value, bool) else str(value)


def launch_arguments():
    """[(launch argument, parameter name, Python type, default text, description)] for every
    parameter a launch file can set."""
    return [(p.launch_argument, p.name, type(p.default), launch_text(p.default),
             p.description + (f" ({p.range_text()})" if p.range_text() else ""))
            for p in PARAMETERS if p.launch_argument is not None]
