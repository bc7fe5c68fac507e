"""An FE problem: mesh + materials + constraints + rigid bodies + loads, and its
residual and tangent in the solver's unknowns.

Unknowns ("reduced DOFs"): the free components of deformable nodes, then 6 per
rigid body (centre translation, then body-frame rotation). Fixed components
follow prescribed functions of time; nodes that no element touches and no
body carries are inactive.
"""
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from . import assembly_kernels as ak
from .assembly import Assembler
from .rigid import RigidBody, exp_so3


def _as_fn(value, shape):
    """A constant or a function of time -> a function of time returning `shape`."""
    if callable(value):
        return lambda t: np.broadcast_to(np.asarray(value(t), dtype=float), shape)
    arr = np.broadcast_to(np.asarray(value, dtype=float), shape).copy()
    fn = lambda t: arr  # noqa: E731
    fn.constant = True  # lets the rate and load code skip it
    return fn


@dataclass
class BodyState:
    c: np.ndarray = field(default_factory=lambda: np.zeros(3))
    R: np.ndarray = field(default_factory=lambda: np.eye(3))

    def copy(self):
        return BodyState(self.c.copy(), self.R.copy())


@dataclass
class State:
    """Configuration (node displacements, body poses) and reduced velocity,
    acceleration and the generalized-alpha pseudo-acceleration."""
    t: float
    u: np.ndarray
    bodies: list
    v: np.ndarray
    vdot: np.ndarray
    a: np.ndarray

    def copy(self):
        return State(self.t, self.u.copy(), [b.copy() for b in self.bodies], self.v.copy(),
                     self.vdot.copy(), self.a.copy())


class Problem:
    def __init__(self, mesh, materials, gravity=None, mass_damping=0.0):
        """materials: region -> Material. gravity: (3,) m/s^2 or None.
        mass_damping: Rayleigh mass-proportional coefficient alpha_M (1/s)."""
        self.mesh = mesh
        self.assembler = Assembler(mesh, materials)
        self.gravity = np.zeros(3) if gravity is None else np.asarray(gravity, float)
        if mass_damping < 0:
            raise ValueError(f"mass_damping must be >= 0 1/s, got {mass_damping}")
        self.mass_damping = float(mass_damping)
        self.length_scale = float(np.linalg.norm(np.ptp(mesh.nodes, axis=0)))  # bounding-box diagonal
        self.bodies = []
        self._dirichlet = []      # (nodes, comps, fn)
        self._tractions = []      # (triangles, fn)
        self._node_forces = []    # (nodes, fn)
        self._body_forces = []    # (body, fn, offset or None)
        self._body_torques = []   # (body, fn)
        self._body_springs = {}   # body -> translational stiffness (N/m) toward its reference centre
        self._body_elements = []  # (body, element): force elements with their own tangent (cable.py)
        self._activations = []    # (elements (assembler indices), fn)
        self._final = False

    # ------------------------------------------------------------- definition
    def _check_open(self):
        if self._final:
            raise RuntimeError("the problem is finalized; define constraints and bodies before solving")

    def fix(self, nodes, components=(0, 1, 2), value=0.0):
        """Prescribe displacement components of nodes (constant or function of time)."""
        self._check_open()
        nodes = np.unique(np.asarray(nodes, dtype=np.int64))
        comps = np.atleast_1d(np.asarray(components, dtype=np.int64))
        if np.any((comps < 0) | (comps > 2)):
            raise ValueError(f"components must be 0, 1 or 2, got {comps.tolist()}")
        self._dirichlet.append((nodes, comps, _as_fn(value, (len(nodes), len(comps)))))

    def add_rigid_body(self, body: RigidBody):
        self._check_open()
        for other in self.bodies:
            if np.intersect1d(other.nodes, body.nodes).size:
                raise ValueError(f"bodies {other.name!r} and {body.name!r} share nodes")
        self.bodies.append(body)
        return len(self.bodies) - 1

    def body_index(self, name):
        for i, b in enumerate(self.bodies):
            if b.name == name:
                return i
        raise KeyError(f"no rigid body {name!r}")

    def add_traction(self, triangles, traction):
        """Dead surface traction (Pa per reference area), constant or function of time."""
        self._tractions.append((np.asarray(triangles, np.int64).reshape(-1, 3), _as_fn(traction, (3,))))

    def add_node_force(self, nodes, force):
        """Dead force (N) on each of the given nodes."""
        nodes = np.asarray(nodes, np.int64)
        self._node_forces.append((nodes, _as_fn(force, (len(nodes), 3))))

    def add_body_force(self, body, force, point=None):
        """Force (N, fixed spatial direction) on a body, at its centre or at a point given
        in reference coordinates (it moves with the body)."""
        b = self.body_index(body) if isinstance(body, str) else body
        off = None if point is None else np.asarray(point, float) - self.bodies[b].centre
        load = (b, _as_fn(force, (3,)), off)
        self._body_forces.append(load)
        return load

    def remove_body_force(self, load):
        """Remove a force added by add_body_force (pass what it returned)."""
        self._body_forces = [x for x in self._body_forces if x is not load]

    def add_body_torque(self, body, torque):
        """Torque (N m, spatial frame) on a body."""
        b = self.body_index(body) if isinstance(body, str) else body
        self._body_torques.append((b, _as_fn(torque, (3,))))

    def add_body_spring(self, body, stiffness):
        """A linear spring (N/m) pulling a body's centre back to its reference position: a
        suspension that resists translation only (the globe's Tenon capsule and ligaments).
        stiffness: a number (all directions) or 3 numbers (along x, y, z)."""
        b = self.body_index(body) if isinstance(body, str) else body
        k = np.broadcast_to(np.asarray(stiffness, float), (3,)).copy()
        if not np.all(k >= 0):
            raise ValueError(f"spring stiffness must be >= 0 N/m, got {stiffness}")
        self._body_springs[b] = k

    def add_body_element(self, body, element):
        """A force element acting on a body with its own tangent and energy (e.g. a
        cable.MuscleCable): element.load(t, c, R, v, want_tangent) gives its residual force in the
        body's 6 DOFs, d force/d increment, d force/d velocity and its elastic energy, which join
        the residual, the (symmetrized) tangent and info["energy"]."""
        b = self.body_index(body) if isinstance(body, str) else body
        if not np.allclose(element.centre, self.bodies[b].centre, rtol=0.0, atol=1e-12):
            raise ValueError(f"element {element.name!r} is built for a body centred at {element.centre}, "
                             f"body {self.bodies[b].name!r} is centred at {self.bodies[b].centre}")
        self._body_elements.append((b, element))
        return element

    def set_activation(self, region, value):
        """Activation w_a of a region's elements: a constant or a function of time."""
        el = self.mesh.region_elements(region)
        idx = np.searchsorted(self.assembler.elements, el)
        if len(el) == 0 or np.any(idx >= len(self.assembler.elements)) or \
                np.any(self.assembler.elements[np.minimum(idx, len(self.assembler.elements) - 1)] != el):
            raise KeyError(f"region {region!r} has no material")
        self._activations.append((idx, _as_fn(value, ())))

    # --------------------------------------------------------------- DOF map
    def finalize(self):
        if self._final:
            return self
        n = self.mesh.n_nodes
        asm = self.assembler
        active = np.zeros(n, bool)
        active[asm.tets.ravel()] = True
        self.node_body = -np.ones(n, np.int64)
        for i, b in enumerate(self.bodies):
            self.node_body[b.nodes] = i
        slaved = self.node_body >= 0
        fixed = np.zeros((n, 3), bool)
        for nodes, comps, _ in self._dirichlet:
            if np.any(slaved[nodes]):
                raise ValueError("a rigid-body node cannot also have a prescribed displacement")
            fixed[np.ix_(nodes, comps)] = True
        free = active[:, None] & ~slaved[:, None] & ~fixed
        self.red = -np.ones((n, 3), np.int64)
        self.n_free = int(free.sum())
        self.red[free] = np.arange(self.n_free)
        self.body_dof0 = self.n_free + 6 * np.arange(len(self.bodies))
        self.n_dofs = self.n_free + 6 * len(self.bodies)
        self.slaved_nodes = np.flatnonzero(slaved & active)
        self.slaved_all = np.flatnonzero(slaved)
        self.offsets = np.zeros((n, 3))
        for b in self.bodies:
            self.offsets[b.nodes] = self.mesh.nodes[b.nodes] - b.centre
        # targets: reduced DOFs each node moves with
        self.targets_idx = -np.ones((n, 6), np.int64)
        self.targets_idx[:, :3] = self.red
        for i, b in enumerate(self.bodies):
            self.targets_idx[b.nodes] = self.body_dof0[i] + np.arange(6)
        # reduced pattern from node blocks
        br, bc = asm.block_rows, asm.block_cols
        ti_r = self.targets_idx[br]  # (nb, 6)
        ti_c = self.targets_idx[bc]
        R = np.repeat(ti_r, 6, axis=1)
        C = np.tile(ti_c, (1, 6))
        ok = (R >= 0) & (C >= 0)
        keys = np.unique(R[ok] * self.n_dofs + C[ok])
        # body-body diagonal blocks always exist (inertia)
        bb = [(d0 + np.repeat(np.arange(6), 6)) * self.n_dofs + d0 + np.tile(np.arange(6), 6) for d0 in self.body_dof0]
        keys = np.unique(np.concatenate([keys] + bb)) if bb else keys
        rows = keys // self.n_dofs
        self.indices = (keys % self.n_dofs).astype(np.int32)
        self.indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=self.n_dofs))]).astype(np.int32)
        self._keys = keys
        both_free = ~slaved[br] & ~slaved[bc]
        self.free_pairs = np.flatnonzero(both_free).astype(np.int64)
        fr = np.repeat(self.red[br[self.free_pairs]], 3, axis=1)
        fc = np.tile(self.red[bc[self.free_pairs]], (1, 3))
        self.free_pos = self._positions(fr, fc)
        self.sl_pairs = np.flatnonzero(~both_free).astype(np.int64)
        self.sl_rows = br[self.sl_pairs].astype(np.int64)
        self.sl_cols = bc[self.sl_pairs].astype(np.int64)
        self.sl_pos = self._positions(np.repeat(self.targets_idx[self.sl_rows], 6, axis=1),
                                      np.tile(self.targets_idx[self.sl_cols], (1, 6)))
        self.body_pos = [self._positions(d0 + np.repeat(np.arange(6), 6)[None], d0 + np.tile(np.arange(6), 6)[None])[0]
                         for d0 in self.body_dof0]
        # constant load data
        self._gravity_nodes = np.zeros((n, 3))
        rho_v = asm.rho * asm.V0 / 4.0
        self._node_mass = np.bincount(asm.tets.ravel(), np.repeat(rho_v, 4), n)
        self._free_mask = self.red >= 0
        self._free_red = self.red[self._free_mask]
        self._T0 = np.zeros((n, 3, 6))
        self._T0[:, 0, 0] = self._T0[:, 1, 1] = self._T0[:, 2, 2] = 1.0
        self._rates_cache = (None, None, None)
        self._final = True
        return self

    def _positions(self, rows, cols):
        """Positions in the CSR data of (rows, cols) pairs; -1 where either index is -1."""
        ok = (rows >= 0) & (cols >= 0)
        pos = -np.ones(rows.shape, np.int64)
        k = rows[ok] * self.n_dofs + cols[ok]
        p = np.searchsorted(self._keys, k)
        if np.any(self._keys[np.minimum(p, len(self._keys) - 1)] != k):
            raise RuntimeError("internal error: reduced sparsity pattern is missing an entry")
        pos[ok] = p
        return pos

    # ---------------------------------------------------------------- states
    def initial_state(self, t=0.0):
        self.finalize()
        n = self.mesh.n_nodes
        z = np.zeros(self.n_dofs)
        s = State(t, np.zeros((n, 3)), [BodyState() for _ in self.bodies], z.copy(), z.copy(), z.copy())
        self.apply_dirichlet(s, t)
        return s

    def apply_dirichlet(self, state, t):
        for nodes, comps, fn in self._dirichlet:
            state.u[np.ix_(nodes, comps)] = fn(t)

    def dirichlet_increment(self, state, t):
        """Node field (n, 3): prescribed values at t minus the current ones (0 elsewhere)."""
        du = np.zeros_like(state.u)
        for nodes, comps, fn in self._dirichlet:
            du[np.ix_(nodes, comps)] = fn(t) - state.u[np.ix_(nodes, comps)]
        return du

    def tangent_times(self, state, du):
        """Reduced static tangent force K du for a node displacement field du (n, 3)."""
        u, v, acc = self.node_fields(state, False)
        f, blocks, _ = self.assembler.assemble(u, v, acc, 0.0, 0.0, True)
        y = np.zeros_like(du)
        ak.block_matvec(self.assembler.block_rows, self.assembler.block_cols, blocks, du, y)
        r = np.zeros(self.n_dofs)
        self._reduce_vector(y, self._node_targets(state), r)
        return r

    def _reduce_vector(self, y, Tn, r):
        """r += T^T y for a node field y (n, 3): free components, and slaved nodes to their body."""
        r[self._free_red] += y[self._free_mask]  # each free component has its own DOF
        ak.reduce_slaved(y, np.zeros((0, 3, 3)), self.targets_idx, Tn, self.slaved_nodes, np.zeros(0, np.int64),
                         self.sl_rows[:0], self.sl_cols[:0], self.sl_pos[:0], r, np.zeros(0))

    def _dirichlet_rates(self, t, h=1e-6):
        """Prescribed node velocity and acceleration (central differences of the functions).

        Constant values have zero rates; the last time's result is cached, since Newton
        asks for the same t at every iteration (prescribed values are functions of t only).
        """
        n = self.mesh.n_nodes
        if self._final and self._rates_cache[0] == t:
            return self._rates_cache[1].copy(), self._rates_cache[2].copy()
        v = np.zeros((n, 3))
        a = np.zeros((n, 3))
        for nodes, comps, fn in self._dirichlet:
            if getattr(fn, "constant", False):
                continue
            up, u0, um = fn(t + h), fn(t), fn(t - h)
            v[np.ix_(nodes, comps)] = (up - um) / (2 * h)
            a[np.ix_(nodes, comps)] = (up - 2 * u0 + um) / h ** 2
        if self._final:
            self._rates_cache = (t, v.copy(), a.copy())
        return v, a

    def activation_at(self, t):
        act = np.zeros(len(self.assembler.elements))
        for idx, fn in self._activations:
            act[idx] = fn(t)
        return act

    def node_fields(self, state, dynamic=True):
        """Full node displacement, velocity and acceleration (n, 3)."""
        u = state.u.copy()
        n = self.mesh.n_nodes
        if dynamic and self._dirichlet:
            v, a = self._dirichlet_rates(state.t)
        else:
            v, a = np.zeros((n, 3)), np.zeros((n, 3))
        if dynamic:
            free = self._free_mask if self._final else self.red >= 0
            red = self._free_red if self._final else self.red[free]
            v[free] = state.v[red]
            a[free] = state.vdot[red]
        for i, (b, bs) in enumerate(zip(self.bodies, state.bodies)):
            X = self.offsets[b.nodes]
            u[b.nodes] = bs.c + X @ bs.R.T - X
            if dynamic:
                d = self.body_dof0[i]
                V, W = state.v[d:d + 3], state.v[d + 3:d + 6]
                Vd, Wd = state.vdot[d:d + 3], state.vdot[d + 3:d + 6]
                wX = np.cross(W, X)
                v[b.nodes] = V + wX @ bs.R.T
                a[b.nodes] = Vd + (np.cross(Wd, X) + np.cross(W, wX)) @ bs.R.T
        return u, v, a

    def external_node_forces(self, t):
        n = self.mesh.n_nodes
        f = self._node_mass[:, None] * self.gravity[None, :]
        for k, (tri, fn) in enumerate(self._tractions):
            w = self._traction_weights(k, tri)
            f += w[:, None] * fn(t)[None, :]
        for nodes, fn in self._node_forces:
            val = np.broadcast_to(fn(t), (len(nodes), 3))
            for i in range(3):
                f[:, i] += np.bincount(nodes, val[:, i], n)
        return f

    def _traction_weights(self, k, tri):
        """Node shares (m^2) of the reference area of traction k's triangles, computed once."""
        cache = self.__dict__.setdefault("_traction_w", {})
        if k not in cache or cache[k][0] is not tri:
            p = self.mesh.nodes[tri]
            area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
            cache[k] = (tri, np.bincount(tri.ravel(), np.repeat(area / 3.0, 3), self.mesh.n_nodes))
        return cache[k][1]

    # -------------------------------------------------------------- residual
    def evaluate(self, state, cM=0.0, cV=0.0, dynamic=True, want_K=True):
        """Residual r = f_int + inertia + damping - f_ext in reduced DOFs, and the
        tangent dr/dd (CSR arrays, symmetric) for dv/dd = cV, dvdot/dd = cM.

        Returns (r, data, info) where info has the elastic energy and node forces.
        """
        self.finalize()
        asm = self.assembler
        asm.activation = self.activation_at(state.t)
        u, v, acc = self.node_fields(state, dynamic)
        aM = self.mass_damping if dynamic else 0.0
        if not dynamic:
            cM = cV = 0.0
            v = np.zeros_like(v)
            acc = np.zeros_like(acc)
        # mass-proportional damping: M (acc + aM v), tangent (cM + aM cV) M
        f, blocks, energy = asm.assemble(u, v, acc + aM * v, cM + aM * cV, cV, want_K)
        f_ext = self.external_node_forces(state.t)
        net = f - f_ext
        r = np.zeros(self.n_dofs)
        data = np.zeros(len(self.indices)) if want_K else None
        Tn = self._node_targets(state)
        if want_K:
            ak.reduce_free(net, blocks, self.red, self.free_pairs, self.free_pos, r, data)
            ak.reduce_slaved(net, blocks, self.targets_idx, Tn, self.slaved_nodes, self.sl_pairs, self.sl_rows,
                             self.sl_cols, self.sl_pos, r, data)
        else:
            self._reduce_vector(net, Tn, r)
        for i, (b, bs) in enumerate(zip(self.bodies, state.bodies)):
            self._body_terms(i, b, bs, state, net, r, data, cM, cV, aM, dynamic, want_K)
        for i, element in self._body_elements:
            energy += self._element_terms(i, element, state, r, data, cV, dynamic, want_K)
        return r, data, {"energy": energy, "node_forces": f, "u": u}

    def _element_terms(self, i, element, state, r, data, cV, dynamic, want_K):
        """Add a body element's force and symmetrized tangent; return its energy."""
        d = self.body_dof0[i]
        bs = state.bodies[i]
        load = element.load(state.t, bs.c, bs.R, state.v[d:d + 6] if dynamic else None, want_K)
        r[d:d + 6] += load.force
        if want_K:
            K = load.stiffness + (cV * load.damping if dynamic else 0.0)
            data[self.body_pos[i]] += (0.5 * (K + K.T)).ravel()
        return load.energy

    def _node_targets(self, state):
        """dx_node = T dd per node (n, 3, 6): identity for free nodes, [I, -R hat(X)] for slaved."""
        T = self._T0.copy()
        for b, bs in zip(self.bodies, state.bodies):
            X = self.offsets[b.nodes]
            # dx = dc - R hat(X) dtheta, and R hat(X) = hat(R X) R
            RX = X @ bs.R.T
            Hx = np.zeros((len(X), 3, 3))
            Hx[:, 0, 1], Hx[:, 0, 2], Hx[:, 1, 2] = -RX[:, 2], RX[:, 1], -RX[:, 0]
            Hx[:, 1, 0], Hx[:, 2, 0], Hx[:, 2, 1] = RX[:, 2], -RX[:, 1], RX[:, 0]
            T[b.nodes, :, 3:] = -(Hx @ bs.R)
        return T

    def _body_terms(self, i, b, bs, state, net, r, data, cM, cV, aM, dynamic, want_K):
        d = self.body_dof0[i]
        t = state.t
        # rigid-body inertia, damping, gravity
        V, W = state.v[d:d + 3], state.v[d + 3:d + 6]
        Vd, Wd = state.vdot[d:d + 3], state.vdot[d + 3:d + 6]
        J = b.inertia
        if dynamic:
            r[d:d + 3] += b.mass * (Vd + aM * V)
            r[d + 3:d + 6] += J @ (Wd + aM * W) + np.cross(W, J @ W)
        r[d:d + 3] -= b.mass * self.gravity
        K = np.zeros((6, 6))
        Rt = bs.R.T
        G = np.zeros((3, 3))
        for bi, fn, off in self._body_forces:
            if bi != i:
                continue
            F = fn(t)
            r[d:d + 3] -= F
            if off is not None:
                g = Rt @ F
                r[d + 3:d + 6] -= np.cross(off, g)
                G -= 0.5 * (np.outer(g, off) + np.outer(off, g)) - np.dot(g, off) * np.eye(3)
        for bi, fn in self._body_torques:
            if bi == i:
                r[d + 3:d + 6] -= Rt @ fn(t)
        k_s = self._body_springs.get(i, np.zeros(3))
        r[d:d + 3] += k_s * bs.c
        if not want_K:
            return
        K[:3, :3] += np.diag(k_s)
        if dynamic:
            K[:3, :3] += (cM + aM * cV) * b.mass * np.eye(3)
            K[3:, 3:] += (cM + aM * cV) * J
        # geometric stiffness of the slaved nodes' forces (symmetric part)
        X = self.offsets[b.nodes]
        g = net[b.nodes] @ bs.R  # R^T f per node
        gx = np.einsum("ni,ni->", g, X)
        G += 0.5 * (g.T @ X + X.T @ g) - gx * np.eye(3)
        K[3:, 3:] += G
        data[self.body_pos[i]] += K.ravel()  # 36 distinct positions

    def matrix(self, data):
        """The tangent as a scipy CSR matrix."""
        return sp.csr_matrix((data, self.indices, self.indptr), shape=(self.n_dofs, self.n_dofs))

    # ------------------------------------------------------------ updates
    def displace(self, state, dd):
        """Apply an increment of the reduced DOFs: u += dd, c += dd, R <- R exp(dd_rot)."""
        free = self.red >= 0
        state.u[free] += dd[self.red[free]]
        for i, bs in enumerate(state.bodies):
            d = self.body_dof0[i]
            bs.c = bs.c + dd[d:d + 3]
            bs.R = bs.R @ exp_so3(dd[d + 3:d + 6])

    def kinetic_energy(self, state):
        _, v, _ = self.node_fields(state, True)
        ke = self.assembler.kinetic_energy(v)
        for i, b in enumerate(self.bodies):
            d = self.body_dof0[i]
            V, W = state.v[d:d + 3], state.v[d + 3:d + 6]
            ke += 0.5 * b.mass * V @ V + 0.5 * W @ b.inertia @ W
        return ke

    def external_work_potential(self, state, u=None):
        """Potential of the loads, -f_ext . u: dead node loads, tractions, gravity, and forces on
        bodies (fixed spatial direction, at their point). None when a torque load is present
        (a constant spatial torque has no potential under finite rotations)."""
        if self._body_torques:
            return None
        if u is None:
            u, _, _ = self.node_fields(state, False)
        pot = -np.sum(self.external_node_forces(state.t) * u)
        for i, (b, bs) in enumerate(zip(self.bodies, state.bodies)):
            pot -= b.mass * self.gravity @ bs.c
            pot += 0.5 * np.sum(self._body_springs.get(i, np.zeros(3)) * bs.c * bs.c)
        for bi, fn, off in self._body_forces:
            bs = state.bodies[bi]
            x = bs.c if off is None else bs.c + bs.R @ off - off
            pot -= fn(state.t) @ x
        return pot

    def potential_energy(self, state, info):
        """Total potential (elastic energy + load potential) of a static state, or None when
        the loads have no potential; info is what evaluate() returned for this state."""
        ext = self.external_work_potential(state, info["u"])
        return None if ext is None else info["energy"] + ext
