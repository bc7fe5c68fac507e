"""Rigid bodies coupled to node sets, and the SO(3) helpers they need.

A body's configuration is its centre displacement c and rotation R (body frame
= reference frame at R = 1). Slaved nodes follow x = X_c + c + R (X - X_c).
Velocities are the centre velocity and the body-frame angular velocity Omega.
"""
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation


def hat(w):
    """Skew matrix with hat(w) @ v = w x v."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def exp_so3(phi):
    """Rotation matrix of a rotation vector (Rodrigues). Scalar arithmetic: called per Newton
    iteration and per body, where numpy's per-call overhead on 3-vectors is most of the cost."""
    x, y, z = np.asarray(phi, dtype=float).reshape(3).tolist()
    th2 = x * x + y * y + z * z
    if th2 < 1e-16:
        a, b = 1.0, 0.5
    else:
        th = math.sqrt(th2)
        a, b = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    # I + a K + b K^2, with K^2 = phi phi^T - th^2 I
    return np.array([[1.0 - b * (y * y + z * z), b * x * y - a * z, b * x * z + a * y],
                     [b * x * y + a * z, 1.0 - b * (x * x + z * z), b * y * z - a * x],
                     [b * x * z - a * y, b * y * z + a * x, 1.0 - b * (x * x + y * y)]])


def log_so3(R):
    """Rotation vector of a rotation matrix (angle < pi)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(R, dtype=float).tolist()
    th = math.acos(min(1.0, max(-1.0, (r00 + r11 + r22 - 1.0) / 2.0)))
    s = 0.5 if th < 1e-8 else th / (2.0 * math.sin(th))
    return np.array([s * (r21 - r12), s * (r02 - r20), s * (r10 - r01)])


def right_jacobian_inv(phi):
    """J_r^-1(phi): log(exp(phi) exp(d)) = phi + J_r^-1(phi) d + O(d^2)."""
    x, y, z = np.asarray(phi, dtype=float).reshape(3).tolist()
    th2 = x * x + y * y + z * z
    th = math.sqrt(th2)
    c = 1.0 / 12.0 + th2 / 720.0 if th < 1e-3 else 1.0 / th2 - (1.0 + math.cos(th)) / (2.0 * th * math.sin(th))
    # I + P / 2 + c P^2, P = hat(phi), P^2 = phi phi^T - th^2 I
    return np.array([[1.0 - c * (y * y + z * z), c * x * y - 0.5 * z, c * x * z + 0.5 * y],
                     [c * x * y + 0.5 * z, 1.0 - c * (x * x + z * z), c * y * z - 0.5 * x],
                     [c * x * z - 0.5 * y, c * y * z + 0.5 * x, 1.0 - c * (x * x + y * y)]])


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
