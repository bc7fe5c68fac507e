"""Gaze from the globe's rotation: quaternion, Fick angles, line of sight (orbit frame, REP-103).

Fick angles (what a pan-tilt eye head uses): R = Rz(yaw) Ry(pitch) Rx(roll). Positive yaw
turns the gaze to the left (+y), positive pitch turns it down (right-hand rule about y).
"""
import numpy as np

from .rigid import quaternion


def fick_angles(R):
    """(yaw, pitch, roll) in radians of a rotation matrix."""
    yaw = np.arctan2(R[1, 0], R[0, 0])
    pitch = np.arcsin(np.clip(-R[2, 0], -1.0, 1.0))
    roll = np.arctan2(R[2, 1], R[2, 2])
    return np.array([yaw, pitch, roll])


def fick_matrix(yaw, pitch, roll):
    cy, sy, cp, sp, cr, sr = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return Rz @ Ry @ Rx


def line_of_sight(R):
    return R[:, 0].copy()


def gaze(R):
    """Dictionary of the gaze outputs of a globe rotation."""
    return {"quaternion_xyzw": quaternion(R), "fick_rad": fick_angles(R), "line_of_sight": line_of_sight(R)}
