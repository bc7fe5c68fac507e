"""Rigid bodies coupled to node sets, and the SO(3) helpers they need.

A body's configuration is its centre displacement c and rotation R (body frame
= reference frame at R = 1). Slaved nodes follow x = X_c + c + R (X - X_c).
Velocities are the centre velocity and the body-frame angular velocity Omega.
"""
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation


def hat(w):
    """Skew matrix with hat(w) @ v = w x v."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def exp_so3(phi):
    """Rotation matrix of a rotation vector (Rodrigues)."""
    phi = np.asarray(phi, dtype=float)
    th = np.linalg.norm(phi)
    K = hat(phi)
    if th < 1e-8:
        return np.eye(3) + K + 0.5 * K @ K
    return np.eye(3) + np.sin(th) / th * K + (1.0 - np.cos(th)) / th ** 2 * K @ K


def log_so3(R):
    """Rotation vector of a rotation matrix (angle < pi)."""
    c = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    th = np.arccos(c)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if th < 1e-8:
        return 0.5 * w
    return th / (2.0 * np.sin(th)) * w


def right_jacobian_inv(phi):
    """J_r^-1(phi): log(exp(phi) exp(d)) = phi + J_r^-1(phi) d + O(d^2)."""
    phi = np.asarray(phi, float)
    th = float(np.linalg.norm(phi))
    P = hat(phi)
    c = 1.0 / 12.0 + th * th / 720.0 if th < 1e-3 else \
        1.0 / th ** 2 - (1.0 + np.cos(th)) / (2.0 * th * np.sin(th))
    return np.eye(3) + 0.5 * P + c * (P @ P)


def quaternion(R):
    """Unit quaternion (x, y, z, w) of a rotation matrix, w >= 0 (at w = 0 the first nonzero
    component is positive). scipy's from_matrix takes the largest of the four squared
    components first (Shepperd/Markley), so it is accurate to rounding at every angle; going
    through the arccos of the trace loses digits near pi."""
    return Rotation.from_matrix(np.asarray(R, dtype=float)).as_quat(canonical=True)


@dataclass
class RigidBody:
    """A rigid body: mass (kg), inertia about its centre in the body frame (kg m^2),
    reference centre (m), and the mesh nodes it carries."""
    name: str
    nodes: np.ndarray
    mass: float
    inertia: np.ndarray
    centre: np.ndarray
    offsets: np.ndarray = field(init=False)

    def __post_init__(self):
        self.nodes = np.unique(np.asarray(self.nodes, dtype=np.int64))
        self.inertia = np.asarray(self.inertia, dtype=float) * np.ones((1, 1))
        if self.inertia.shape == (1, 1):
            self.inertia = self.inertia[0, 0] * np.eye(3)
        if self.inertia.shape != (3, 3) or not np.allclose(self.inertia, self.inertia.T):
            raise ValueError(f"inertia of body {self.name!r} must be a symmetric 3x3 matrix or a scalar")
        if np.any(np.linalg.eigvalsh(self.inertia) <= 0) or not self.mass > 0:
            raise ValueError(f"body {self.name!r} needs mass > 0 and a positive definite inertia")
        self.centre = np.asarray(self.centre, dtype=float)

    @classmethod
    def sphere(cls, name, nodes, radius, density, centre=(0.0, 0.0, 0.0)):
        mass = density * 4.0 / 3.0 * np.pi * radius ** 3
        return cls(name, nodes, mass, 0.4 * mass * radius ** 2 * np.eye(3), np.asarray(centre, float))
