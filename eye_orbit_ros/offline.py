"""The offline bag tools, for ROS-side callers (``make demo`` analyses its bag): the code is
ROS-free and lives in :mod:`eye_orbit_core.replay` and :mod:`eye_orbit_core.analysis`."""
from eye_orbit_core.analysis import analyze
from eye_orbit_core.replay import replay

__all__ = ["analyze", "replay"]
