"""Listing's law: the torsion-free orientation of a line of sight, and how far an orientation is
from it.

Listing's law (Helmholtz 1867; Tweed & Vilis 1990): every eye position is reached from primary
position by a single rotation about an axis in Listing's plane, the plane perpendicular to the
primary line of sight. Its rotation vector (axis x angle) therefore has no component along the
primary line of sight; that component is what a Listing check measures ("torsion" below).

Orbit frame and angles as in gaze.py: the primary line of sight is +x, Fick R = Rz(yaw) Ry(pitch)
Rx(roll), +yaw = left, +pitch = down. A Listing orientation at oblique gaze has a non-zero Fick
roll although it has no torsion ("false torsion"): the Fick roll is a coordinate artefact of the
gimbal order. In closed form (quaternion of Rz Ry Rx with no x component):

    tan(roll / 2) = tan(yaw / 2) tan(pitch / 2).

Angles in radians.
"""
import numpy as np

from .gaze import fick_angles, fick_matrix
from .rigid import exp_so3, log_so3

__all__ = ["line_of_sight_of", "listing_rotation", "listing_fick_roll", "listing_fick", "torsion", "fick_of_listing",
           "fick_torsion"]

PRIMARY = np.array([1.0, 0.0, 0.0])


def line_of_sight_of(yaw, pitch):
    """Unit line of sight of Fick yaw and pitch (independent of roll): (cy cp, sy cp, -sp)."""
    return np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), -np.sin(pitch)])


def listing_rotation(yaw, pitch):
    """The rotation from primary that points the line of sight at Fick (yaw, pitch) about an axis
    in Listing's plane: axis primary x target (normalized), angle between them."""
    los = line_of_sight_of(yaw, pitch)
    axis = np.cross(PRIMARY, los)
    s = np.linalg.norm(axis)
    if s < 1e-15:
        if los[0] < 0:
            raise ValueError("a line of sight opposite to the primary one has no unique Listing rotation")
        return np.eye(3)
    return exp_so3(axis / s * np.arctan2(s, los[0]))


def listing_fick_roll(yaw, pitch):
    """Fick roll of the Listing orientation at (yaw, pitch): 2 atan(tan(yaw/2) tan(pitch/2))."""
    return 2.0 * np.arctan(np.tan(0.5 * yaw) * np.tan(0.5 * pitch))


def listing_fick(yaw, pitch):
    """Fick (yaw, pitch, roll) of the Listing orientation at (yaw, pitch)."""
    return np.array([yaw, pitch, listing_fick_roll(yaw, pitch)])


def torsion(R, primary=None):
    """Torsional component of the rotation vector from primary to R: the rotation Q = R P^T
    (P the primary orientation, default identity), log(Q) projected on the primary line of sight
    P e_x. Zero exactly when R obeys Listing's law; positive = counter-clockwise about +x."""
    R = np.asarray(R, float)
    if primary is None:
        return float(log_so3(R)[0])
    P = np.asarray(primary, float)
    return float(log_so3(R @ P.T) @ P[:, 0])


def fick_of_listing(yaw, pitch):
    """Fick angles of listing_rotation (the same as listing_fick, from the matrix; for checks)."""
    return fick_angles(listing_rotation(yaw, pitch))


def fick_torsion(yaw, pitch, roll):
    """torsion() of the Fick orientation (yaw, pitch, roll)."""
    return torsion(fick_matrix(yaw, pitch, roll))
