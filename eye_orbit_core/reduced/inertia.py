"""The FE's consistent mass, projected exactly once onto the reduced unknowns.

Tissue nodes move with u = u_rest + V q, nodes a rigid body carries with x = X_c + c + R X.
Their accelerations (plus alpha_M times their velocities, for mass-proportional damping) are
a_f = V (q'' + alpha_M q') and a_k = E + R G X_k with E = c'' + alpha_M c' and
G = hat(W' + alpha_M W) + hat(W)^2 (body-frame angular velocity W). The inertial forces
M a projected with the same map therefore need only a few constant tensors, computed here
from the mesh once:

    M_r = V^T M_ff V                          (r, r)
    B_i = sum_{j, k in i} m_jk V_j            (r, 3)   tissue-body coupling
    D_i = sum_{j, k in i} m_jk V_j (x) X_k    (r, 3, 3) its first moment
    m_ij, S1_ij, S2_ij, J_ij                  zeroth, first and second moments of the mass
                                              between the carried nodes of bodies i and j

(the nodal mass is m_jk I_3, so each tensor is a sum over node pairs). They reproduce the
FE's inertial residual, its mass tangent T^T M T and kinetic energy to round-off, whatever
the rotation.
"""
import numba as nb
import numpy as np
import scipy.sparse as sp

from ..rigid import hat

EPS = np.zeros((3, 3, 3))
EPS[0, 1, 2] = EPS[1, 2, 0] = EPS[2, 0, 1] = 1.0
EPS[0, 2, 1] = EPS[2, 1, 0] = EPS[1, 0, 2] = -1.0


def axial(Z):
    """sum_bc e_abc Z[c, b], the contraction the moments of carried nodes need."""
    return np.array([Z[2, 1] - Z[1, 2], Z[0, 2] - Z[2, 0], Z[1, 0] - Z[0, 1]])


def node_mass_matrix(assembler, n_nodes):
    """Scalar consistent node mass (n, n) sparse: rho V / 20 (1 + delta_ab) per element pair."""
    t = assembler.tets
    mm = assembler.rho * assembler.V0 / 20.0
    rows = np.repeat(t, 4, axis=1).ravel()
    cols = np.tile(t, (1, 4)).ravel()
    vals = (mm[:, None] * (1.0 + np.eye(4).ravel()[None, :])).ravel()
    return sp.csr_matrix((vals, (rows, cols)), shape=(n_nodes, n_nodes))


class ReducedInertia:
    """Inertial terms of the reduced model. Vn: (n, 3, r) basis as a node field (zero rows
    where a component is not free); bodies: the problem's RigidBody list; offsets: (n, 3)."""

    ARRAYS = ("Mr", "B", "D", "m", "S1", "S2", "J")

    def __init__(self, problem, Vn):
        asm = problem.assembler
        n, r = Vn.shape[0], Vn.shape[2]
        Ms = node_mass_matrix(asm, n)
        self.r = r
        self.nb = len(problem.bodies)
        self.Mr = sum(Vn[:, i, :].T @ (Ms @ Vn[:, i, :]) for i in range(3))
        self.Mr = 0.5 * (self.Mr + self.Mr.T)
        X = problem.offsets
        self.B, self.D = [], []
        for b in problem.bodies:
            Msb = Ms[:, b.nodes]
            ones, Xb = Msb @ np.ones(len(b.nodes)), Msb @ X[b.nodes]
            self.B.append(np.stack([Vn[:, a, :].T @ ones for a in range(3)], axis=1))          # (r, 3)
            self.D.append(np.stack([Vn[:, a, :].T @ Xb for a in range(3)], axis=1))            # (r, 3, 3)
        self.m = np.zeros((self.nb, self.nb))
        self.S1 = np.zeros((self.nb, self.nb, 3))
        self.S2 = np.zeros((self.nb, self.nb, 3))
        self.J = np.zeros((self.nb, self.nb, 3, 3))
        for i, bi in enumerate(problem.bodies):
            for j, bj in enumerate(problem.bodies):
                Mij = Ms[bi.nodes][:, bj.nodes]
                Xi, Xj = X[bi.nodes], X[bj.nodes]
                self.m[i, j] = Mij.sum()
                self.S1[i, j] = Xi.T @ (Mij @ np.ones(len(bj.nodes)))
                self.S2[i, j] = Xj.T @ (Mij.T @ np.ones(len(bi.nodes)))
                self.J[i, j] = Xi.T @ (Mij @ Xj)
        self._stack()

    def _stack(self):
        self.D9 = [D.reshape(self.r, 9) for D in self.D]
        self._B = np.ascontiguousarray(np.array(self.B).reshape(self.nb, self.r, 3))
        self._D9 = np.ascontiguousarray(np.array(self.D).reshape(self.nb, self.r, 9))

    def arrays(self):
        """The projected mass as named arrays (what a ReducedModel file keeps)."""
        return {"Mr": self.Mr, "B": np.array(self.B).reshape(self.nb, self.r, 3),
                "D": np.array(self.D).reshape(self.nb, self.r, 3, 3), "m": self.m, "S1": self.S1, "S2": self.S2,
                "J": self.J}

    @classmethod
    def from_arrays(cls, arrays):
        self = cls.__new__(cls)
        self.Mr, self.m, self.S1, self.S2, self.J = (np.asarray(arrays[k], float) for k in ("Mr", "m", "S1", "S2", "J"))
        self.r, self.nb = self.Mr.shape[0], self.m.shape[0]
        self.B, self.D = list(np.asarray(arrays["B"], float)), list(np.asarray(arrays["D"], float))
        self._stack()
        return self

    def forces(self, qe, bR, bv, bvd, aM, out, moments):
        """Inertial forces: out[:r] += tissue rows, out[r + 6 i:] += body i rows; moments[i] +=
        sum_k f_k X_k^T over the body's carried nodes (for its geometric stiffness).
        qe = q'' + aM q'; bR (nb, 3, 3) rotations, bv and bvd (nb, 6) the bodies' velocities
        and their rates (centre, body-frame angular)."""
        _inertial_forces(qe, bR, bv, bvd, aM, self.Mr, self._B, self._D9, self.m, self.S1, self.S2, self.J, out,
                         moments)

    def tangent(self, Rs, scale, K):
        """K += scale W^T T^T M T W (the FE's mass tangent, reduced)."""
        r = self.r
        K[:r, :r] += scale * self.Mr
        for j in range(self.nb):
            d = r + 6 * j
            K[:r, d:d + 3] += scale * self.B[j]
            K[d:d + 3, :r] += scale * self.B[j].T
            rot = np.einsum("bcm,ab,iam->ic", EPS, Rs[j], self.D[j])
            K[:r, d + 3:d + 6] += scale * rot
            K[d + 3:d + 6, :r] += scale * rot.T
        for i in range(self.nb):
            di = r + 6 * i
            for j in range(self.nb):
                dj = r + 6 * j
                Q = Rs[i].T @ Rs[j]
                K[di:di + 3, dj:dj + 3] += scale * self.m[i, j] * np.eye(3)
                K[di:di + 3, dj + 3:dj + 6] -= scale * Rs[j] @ hat(self.S2[i, j])
                K[di + 3:di + 6, dj:dj + 3] += scale * hat(self.S1[i, j]) @ Rs[i].T
                K[di + 3:di + 6, dj + 3:dj + 6] -= scale * np.einsum("abm,cdn,bc,mn->ad", EPS, EPS, Q, self.J[i, j])

    def kinetic_energy(self, qdot, Vs, motions):
        """1/2 v^T M v of the tissue and carried nodes (the bodies' own inertia excluded).
        Vs[i]: centre velocity of body i; motions[i][2] = R hat W of body i."""
        ke = 0.5 * qdot @ self.Mr @ qdot
        for j, (_, _, RW) in enumerate(motions):
            ke += qdot @ (self.B[j] @ Vs[j] + self.D9[j] @ RW.ravel())
        for i, (_, _, RWi) in enumerate(motions):
            for j, (_, _, RWj) in enumerate(motions):
                ke += 0.5 * (self.m[i, j] * Vs[i] @ Vs[j] + Vs[i] @ RWj @ self.S2[i, j]
                             + (RWi @ self.S1[i, j]) @ Vs[j] + np.sum((RWi.T @ RWj) * self.J[i, j]))
        return float(ke)


@nb.njit(cache=True, error_model="numpy")
def _inertial_forces(qe, bR, bv, bvd, aM, Mr, B, D9, m, S1, S2, J, out, moments):
    """ReducedInertia.forces in one call. A carried node's acceleration (+ aM velocity) is
    E_j + (R G)_j X with E = c'' + aM c', G = hat(W' + aM W) + hat(W)^2."""
    r, nbod = qe.shape[0], bR.shape[0]
    E = np.empty((nbod, 3))
    RG = np.empty((nbod, 3, 3))
    for j in range(nbod):
        w = bv[j, 3:]
        G = np.zeros((3, 3))
        ww = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
        for a in range(3):
            E[j, a] = bvd[j, a] + aM * bv[j, a]
            for b in range(3):
                G[a, b] = w[a] * w[b] - (ww if a == b else 0.0)  # hat(w)^2 = w w^T - |w|^2 I
        z = bvd[j, 3:] + aM * w
        G[0, 1] -= z[2]
        G[0, 2] += z[1]
        G[1, 2] -= z[0]
        G[1, 0] += z[2]
        G[2, 0] -= z[1]
        G[2, 1] += z[0]
        RG[j] = bR[j] @ G
    for c in range(r):
        s = 0.0
        for k in range(r):
            s += Mr[c, k] * qe[k]
        for j in range(nbod):
            for a in range(3):
                s += B[j, c, a] * E[j, a]
                for b in range(3):
                    s += D9[j, c, 3 * a + b] * RG[j, a, b]
        out[c] += s
    Y = np.empty((3, 3))
    Z = np.empty((3, 3))
    for i in range(nbod):
        d = r + 6 * i
        Ri = bR[i]
        Y[:, :] = 0.0  # sum_k (M_kf V qe)_k (x) X_k, plus the carried nodes' own inertia moments
        for c in range(r):
            for a in range(3):
                out[d + a] += B[i, c, a] * qe[c]
                for b in range(3):
                    Y[a, b] += qe[c] * D9[i, c, 3 * a + b]
        for j in range(nbod):
            for a in range(3):
                out[d + a] += m[i, j] * E[j, a]
                for b in range(3):
                    out[d + a] += RG[j, a, b] * S2[i, j, b]
                    # + E (x) S1 + RG J^T (whose torque axial(R^T E S1^T) is S1 x R^T E)
                    y = E[j, a] * S1[i, j, b]
                    for k in range(3):
                        y += RG[j, a, k] * J[i, j, b, k]
                    Y[a, b] += y
        for a in range(3):  # the torque of everything in Y: axial(R^T Y)
            for b in range(3):
                Z[a, b] = Ri[0, a] * Y[0, b] + Ri[1, a] * Y[1, b] + Ri[2, a] * Y[2, b]
        out[d + 3] += Z[2, 1] - Z[1, 2]
        out[d + 4] += Z[0, 2] - Z[2, 0]
        out[d + 5] += Z[1, 0] - Z[0, 1]
        for a in range(3):
            for b in range(3):
                moments[i, a, b] += Y[a, b]
