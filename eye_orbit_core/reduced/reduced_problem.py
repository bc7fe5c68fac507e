"""The reduced FE problem: tissue u = u_rest + V q, rigid bodies exact, internal forces
summed over sampled, weighted units (ECSW), mass projected once.

Unknowns: q (r), then 6 per rigid body (centre translation, body-frame rotation increment),
as in ``Problem``. It offers what ``integrators.newton`` and ``GeneralizedAlpha`` ask of a
problem (evaluate, displace, apply_dirichlet, matrix, length_scale), so the reduced system
is stepped by the same generalized-alpha and Newton as the FE (``integrator``).
"""
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from ..problem import BodyState, State
from ..rigid import exp_so3, hat, log_so3, right_jacobian_inv
from . import kernels
from .inertia import ReducedInertia


@dataclass
class ReducedState:
    """Reduced coordinates q of the tissue, exact body poses, and the reduced velocity,
    acceleration and pseudo-acceleration (r + 6 per body each)."""
    t: float
    q: np.ndarray
    bodies: list
    v: np.ndarray
    vdot: np.ndarray
    a: np.ndarray

    def copy(self):
        return ReducedState(self.t, self.q.copy(), [b.copy() for b in self.bodies], self.v.copy(),
                            self.vdot.copy(), self.a.copy())


@dataclass
class Sampling:
    """The units a reduced model sums, with their non-negative weights: elements (indices into
    the assembler's elements) and averaged-nodal-volume groups (indices into its groups)."""
    elements: np.ndarray
    element_weights: np.ndarray
    groups: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    group_weights: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self):
        self.elements = np.asarray(self.elements, np.int64)
        self.element_weights = np.asarray(self.element_weights, float)
        self.groups = np.asarray(self.groups, np.int64)
        self.group_weights = np.asarray(self.group_weights, float)
        for what, idx, w in (("element", self.elements, self.element_weights),
                             ("group", self.groups, self.group_weights)):
            if idx.shape != w.shape:
                raise ValueError(f"{len(idx)} sampled {what}s but {len(w)} weights")
            if np.any(w < 0) or not np.all(np.isfinite(w)):
                raise ValueError(f"{what} weights must be finite and non-negative")

    @classmethod
    def full(cls, problem):
        """Every unit at weight 1: the projection without hyper-reduction."""
        asm = problem.assembler
        m, ng = len(asm.elements), len(asm.gV)
        return cls(np.arange(m), np.ones(m), np.arange(ng), np.ones(ng))


class Lift:
    """Node displacement and velocity of a few nodes from a reduced state: basis rows for the
    tissue, the exact pose for nodes a body carries (markers, outputs, sampled units)."""

    def __init__(self, problem, Vn, u_rest, nodes):
        self.nodes = np.asarray(nodes, np.int64)
        self.V = np.ascontiguousarray(Vn[self.nodes])
        self.V2 = self.V.reshape(-1, Vn.shape[2])  # one 2-D product per call, not a batch of 3x r ones
        self.u0 = u_rest[self.nodes].copy()
        of = problem.node_body[self.nodes]
        self.carried = [np.flatnonzero(of == i) for i in range(len(problem.bodies))]
        self.X = [problem.offsets[self.nodes[c]] for c in self.carried]
        self.hatX = [_hats(X) for X in self.X]
        self.r = Vn.shape[2]
        # the same per node for the kernels (kernels.lift_nodes): basis rows, rest values,
        # carrying body (-1: none) and offset from its centre
        self.rows = (self.V, self.u0, np.ascontiguousarray(of, dtype=np.int64),
                     np.ascontiguousarray(problem.offsets[self.nodes]))

    @staticmethod
    def bodies_of(state, r):
        """Body centres (nb, 3), rotations (nb, 3, 3), velocities (nb, 6) for the kernels."""
        bc = np.array([b.c for b in state.bodies]).reshape(-1, 3)
        bR = np.array([b.R for b in state.bodies]).reshape(-1, 3, 3)
        return bc, bR, state.v[r:].reshape(-1, 6)

    def __call__(self, state, dynamic=True, W=None):
        """(u, v) of the nodes (v = 0 unless dynamic); with W (nodes, 3, n_red), also set the
        carried nodes' projection rows dx = dc - R hat(X) dtheta."""
        r = self.r
        u = self.u0 + (self.V2 @ state.q).reshape(-1, 3)
        v = (self.V2 @ state.v[:r]).reshape(-1, 3) if dynamic else np.zeros_like(u)
        for i, (c, X) in enumerate(zip(self.carried, self.X)):
            if not len(c):
                continue
            bs, d = state.bodies[i], r + 6 * i
            u[c] = bs.c + X @ (bs.R - _I3).T
            if dynamic:
                v[c] = state.v[d:d + 3] + X @ (bs.R @ hat(state.v[d + 3:d + 6])).T
            if W is not None:
                W[c, :, d + 3:d + 6] = -(bs.R @ self.hatX[i])
        return u, v


def basis_node_field(problem, V):
    """The basis as a node field (n, 3, r): rows of V at free components, zero elsewhere."""
    Vn = np.zeros((problem.mesh.n_nodes, 3, V.shape[1]))
    Vn[problem._free_mask] = V[problem._free_red]
    return Vn


class ReducedProblem:
    def __init__(self, problem, V, u_rest, sampling=None, inertia=None, volume_hessian=True):
        """problem: the FE Problem; V: (n_free, r) orthonormal basis of the free components;
        u_rest: (n, 3) node displacement the tissue is expanded about (it carries the
        prescribed values, which must be constants); sampling: Sampling (default: all units);
        inertia: a ReducedInertia already projected for V (default: project it now);
        volume_hessian: the tangent includes U'(J_g) times the Hessian of each nodal-volume
        group's volume (the exact tangent, default). Without it the tangent keeps the groups'
        rank-one U'' term only, and a tangent evaluation costs a fraction: on the coarse eye
        Newton converges as fast (docs/rom.md, "Online cost"), on the strongly loaded test
        block it does not. The residual is exact either way. Can be changed on an instance."""
        self.problem = problem.finalize()
        V = np.ascontiguousarray(V, dtype=float)
        if V.ndim != 2 or V.shape[0] != problem.n_free:
            raise ValueError(f"basis must be (n_free={problem.n_free}, r), got {V.shape}")
        if not np.allclose(V.T @ V, np.eye(V.shape[1]), atol=1e-10):
            raise ValueError("basis columns must be orthonormal")
        for nodes, comps, fn in problem._dirichlet:
            if not getattr(fn, "constant", False):
                raise ValueError("the reduced model needs constant prescribed displacements")
            if not np.allclose(u_rest[np.ix_(nodes, comps)], fn(0.0)):
                raise ValueError("u_rest does not meet the prescribed displacements")
        self.V = V
        self.u_rest = np.asarray(u_rest, float).copy()
        self.r = V.shape[1]
        self.nb = len(problem.bodies)
        self.n_dofs = self.r + 6 * self.nb
        self.body_dof0 = self.r + 6 * np.arange(self.nb)
        self.length_scale = problem.length_scale
        self.bodies = problem.bodies
        self.sampling = sampling or Sampling.full(problem)
        self.Vn = Vn = basis_node_field(problem, V)
        self.inertia = inertia if inertia is not None else ReducedInertia(problem, Vn)
        if self.inertia.Mr.shape != (self.r, self.r) or self.inertia.nb != self.nb:
            raise ValueError("the projected mass does not belong to this basis and these bodies")
        self._held = None
        self.volume_hessian = bool(volume_hessian)
        self._build_local(Vn)
        self._build_loads(Vn)
        # a constant generalized force added to the residual (see set_rest_equilibrium)
        self.force_offset = np.zeros(self.n_dofs)
        self._offset_R = [np.eye(3) for _ in self.bodies]
        # the force level Newton's residual tolerance is relative to (set_rest_equilibrium)
        self.force_scale = None

    # ------------------------------------------------------------------ set-up
    def _build_local(self, Vn):
        """Local mesh of the sampled units: their elements, nodes, projection rows."""
        asm, s = self.problem.assembler, self.sampling
        if np.any(s.elements >= len(asm.elements)) or np.any(s.groups >= len(asm.gV)):
            raise ValueError("sampled units out of range for this problem")
        patch = [asm.nv_elems[asm.inc_elem[asm.inc_ptr[g]:asm.inc_ptr[g + 1]]] for g in s.groups]
        L = np.unique(np.concatenate([s.elements] + patch)).astype(np.int64)
        self.local_elements = L
        nodes, ltets = np.unique(asm.tets[L], return_inverse=True)
        self.local_nodes = nodes
        self.tets = ltets.reshape(-1, 4).astype(np.int64)
        take = lambda a: np.ascontiguousarray(a[L])  # noqa: E731
        self.dN, self.V0, self.code, self.params = take(asm.dN), take(asm.V0), take(asm.code), take(asm.params)
        self.fibre, self.eta, self.nodal_vol = take(asm.fibre), take(asm.eta), take(asm.nodal_vol)
        self.el_sel = np.searchsorted(L, s.elements).astype(np.int64)
        self.el_w = s.element_weights.copy()
        ptr = [0]
        for p in patch:
            ptr.append(ptr[-1] + len(p))
        self.g_ptr = np.array(ptr, np.int64)
        self.g_el = np.searchsorted(L, np.concatenate(patch)).astype(np.int64) if patch else np.zeros(0, np.int64)
        self.gV = asm.gV[s.groups].copy() if len(s.groups) else np.zeros(0)
        self.gcode = asm.gcode[s.groups].copy() if len(s.groups) else np.zeros(0, np.int64)
        self.gparams = asm.gparams[s.groups].copy() if len(s.groups) else np.zeros((0, self.params.shape[1]))
        self.g_pel = np.unique(self.g_el)  # the local elements the groups read
        # staged element tangents and projection rows, projected by one matrix product
        n_st = len(self.el_sel) + len(self.g_pel)
        self._KB, self._WB = np.zeros((n_st, 12, 12)), np.zeros((n_st, 12, self.n_dofs))
        self._YB = np.zeros_like(self._WB)
        self.g_sel = np.arange(len(s.groups), dtype=np.int64)
        self.g_w = s.group_weights.copy()
        # projection rows: basis rows for free components, body columns for carried nodes
        self.W = np.zeros((len(nodes), 3, self.n_dofs))
        self.W[:, :, :self.r] = Vn[nodes]
        self.lift_local = Lift(self.problem, Vn, self.u_rest, nodes)
        self.carried = self.lift_local.carried
        for i, c in enumerate(self.carried):
            d = self.body_dof0[i]
            self.W[c, 0, d], self.W[c, 1, d + 1], self.W[c, 2, d + 2] = 1.0, 1.0, 1.0
        self._Vloc, self._u0, self._node_body, self._X = self.lift_local.rows
        self._u, self._v, self._fnode = (np.zeros((len(nodes), 3)) for _ in range(3))
        self._K0 = np.zeros((0, 0))
        # activations of the local elements
        self._act = []
        for idx, fn in self.problem._activations:
            pos = np.flatnonzero(np.isin(L, idx))
            if len(pos):
                self._act.append((pos, fn))

    def _build_loads(self, Vn):
        """Dead node loads (gravity on the node masses, tractions, node forces) as
        (nodes, weights or None, fn): node force = weight x fn(t), or fn(t) itself."""
        pb = self.problem
        loads = []
        if np.any(pb.gravity):
            nodes = np.flatnonzero(pb._node_mass > 0)
            g = pb.gravity.copy()
            loads.append((nodes, pb._node_mass[nodes], lambda t: g))
        for k, (tri, fn) in enumerate(pb._tractions):
            w = pb._traction_weights(k, tri)
            nodes = np.flatnonzero(w > 0)
            loads.append((nodes, w[nodes], fn))
        for nodes, fn in pb._node_forces:
            loads.append((nodes, None, fn))
        self._loads = [(nodes, w, fn, np.ascontiguousarray(Vn[nodes]), pb.node_body[nodes],
                        pb.offsets[nodes]) for nodes, w, fn in loads]

    # ------------------------------------------------------------------ states
    def reduce(self, state):
        """A full State -> ReducedState (orthogonal projection of the tissue displacement)."""
        pb, r = self.problem, self.r
        du = state.u[pb._free_mask] - self.u_rest[pb._free_mask]
        proj = lambda x: np.concatenate([self.V.T @ x[:pb.n_free], x[pb.n_free:]])  # noqa: E731
        return ReducedState(state.t, self.V.T @ du, [b.copy() for b in state.bodies], proj(state.v),
                            proj(state.vdot), proj(state.a))

    def lift(self, rs):
        """A ReducedState -> the full State it stands for (markers, export, checks)."""
        pb = self.problem
        u = self.u_rest.copy()
        u[pb._free_mask] += self.V @ rs.q
        up = lambda x: np.concatenate([self.V @ x[:self.r], x[self.r:]])  # noqa: E731
        return State(rs.t, u, [b.copy() for b in rs.bodies], up(rs.v), up(rs.vdot), up(rs.a))

    def initial_state(self, t=0.0):
        """At u_rest, bodies at rest in their reference pose."""
        z = np.zeros(self.n_dofs)
        return ReducedState(t, np.zeros(self.r), [BodyState() for _ in self.bodies], z.copy(), z.copy(), z.copy())

    def finalize(self):
        return self

    def apply_dirichlet(self, state, t):
        """Prescribed values are constants carried by u_rest: nothing to do."""

    def displace(self, state, dd):
        state.q = state.q + dd[:self.r]
        for i, bs in enumerate(state.bodies):
            d = self.body_dof0[i]
            bs.c = bs.c + dd[d:d + 3]
            bs.R = bs.R @ exp_so3(dd[d + 3:d + 6])

    def matrix(self, data):
        return data

    # ---------------------------------------------------------------- residual
    def _local_fields(self, state, dynamic):
        """Local node displacement and velocity (n_local, 3); sets the carried rows of W."""
        return self.lift_local(state, dynamic, self.W)

    @contextmanager
    def holding_time(self, t):
        """Within the block (one time step's Newton solve) the activations and loads at t are
        evaluated once: they are functions of time, and the step evaluates its residual at
        the same t many times."""
        self._held = (t, {})
        try:
            yield self
        finally:
            self._held = None

    def _once(self, key, t, compute):
        """compute(), or its value from earlier in the held time step."""
        if self._held is None or self._held[0] != t:
            return compute()
        cache = self._held[1]
        if key not in cache:
            cache[key] = compute()
        return cache[key]

    def activation_at(self, t):
        def compute():
            act = np.zeros(len(self.local_elements))
            for pos, fn in self._act:
                act[pos] = fn(t)
            return act
        return self._once("activation", t, compute)

    def evaluate(self, state, cM=0.0, cV=0.0, dynamic=True, want_K=True):
        """Reduced residual r = W^T (f_int + inertia + damping - f_ext) + body terms and its
        dense tangent (for dv/dd = cV, dvdot/dd = cM), as Problem.evaluate."""
        pb, r = self.problem, self.r
        aM = pb.mass_damping if dynamic else 0.0
        if not dynamic:
            cM = cV = 0.0
        res = np.zeros(self.n_dofs)
        K = np.zeros((self.n_dofs, self.n_dofs)) if want_K else self._K0
        moments = np.zeros((self.nb, 3, 3))
        bc, bR, bv = Lift.bodies_of(state, r)
        energy = kernels.reduced_internal(
            state.q, state.v[:r], bc, bR, bv, self._Vloc, self._u0, self._node_body, self._X, self.body_dof0,
            dynamic, self.tets, self.dN, self.V0, self.code, self.params, self.fibre, self.activation_at(state.t),
            self.nodal_vol, self.eta, float(cV), self.el_sel, self.el_w, self.g_ptr, self.g_el, self.gV, self.gcode,
            self.gparams, self.g_w, self.g_pel, want_K, self.volume_hessian, self._u, self._v, self._fnode, self.W,
            self._KB, self._WB, K, res, moments)
        if want_K:  # K += sum_e W_e^T (w K_e) W_e as one product: 12 (r + 6)^2 flops per element in BLAS
            n = len(self._KB) if self.volume_hessian else len(self.el_sel)
            KB, WB, YB = self._KB[:n], self._WB[:n], self._YB[:n]
            np.matmul(KB, WB, out=YB)
            K += WB.reshape(-1, self.n_dofs).T @ YB.reshape(-1, self.n_dofs)
        Rs = list(bR)
        if dynamic:
            bvd = state.vdot[r:].reshape(-1, 6)
            self.inertia.forces(state.vdot[:r] + aM * state.v[:r], bR, bv, bvd, aM, res, moments)
            if want_K:
                self.inertia.tangent(Rs, cM + aM * cV, K)
        energy += self._add_offset(state, res)
        scale = res.copy()
        energy += self._body_element_terms(state, res, K, cV, dynamic, want_K)  # not in scale, as in Problem
        self._external(state, Rs, res, moments)
        for i, (b, bs) in enumerate(zip(self.bodies, state.bodies)):
            self._body_terms(i, b, bs, state, moments[i], res, K, cM, cV, aM, dynamic, want_K)
        info = {"energy": energy, "node_forces": scale}
        if self.force_scale is not None:
            info["force_scale"] = max(self.force_scale, float(np.linalg.norm(scale)))
        return res, (0.5 * (K + K.T) if want_K else None), info

    def _external(self, state, Rs, res, moments):
        """res -= W^T f_ext of the dead node loads; moments -= their moments on carried nodes."""
        r = self.r
        for k, (nodes, w, fn, Vrows, body, X) in enumerate(self._loads):
            F = np.broadcast_to(self._once(("load", k), state.t, lambda: fn(state.t)), (len(nodes), 3))  # noqa: B023
            if w is not None:
                F = w[:, None] * F
            res[:r] -= np.einsum("nic,ni->c", Vrows, F)
            for i in range(self.nb):
                sel = body == i
                if np.any(sel):
                    d = self.body_dof0[i]
                    Fs, Xs = F[sel], X[sel]
                    res[d:d + 3] -= Fs.sum(axis=0)
                    res[d + 3:d + 6] -= np.cross(Xs, Fs @ Rs[i]).sum(axis=0)
                    moments[i] -= Fs.T @ Xs

    def _body_terms(self, i, b, bs, state, moment, res, K, cM, cV, aM, dynamic, want_K):
        """A body's own inertia, loads and spring, and the geometric stiffness of the forces on
        its carried nodes (moment = sum_k f_k X_k^T): Problem._body_terms in reduced indices."""
        pb = self.problem
        d = self.body_dof0[i]
        t = state.t
        V, W = state.v[d:d + 3], state.v[d + 3:d + 6]
        Vd, Wd = state.vdot[d:d + 3], state.vdot[d + 3:d + 6]
        J = b.inertia
        if dynamic:
            res[d:d + 3] += b.mass * (Vd + aM * V)
            res[d + 3:d + 6] += J @ (Wd + aM * W) + hat(W) @ (J @ W)
        res[d:d + 3] -= b.mass * pb.gravity
        Rt = bs.R.T
        G = np.zeros((3, 3))
        for k, (bi, fn, off) in enumerate(pb._body_forces):
            if bi != i:
                continue
            F = self._once(("body force", k), t, lambda: np.asarray(fn(t), float))  # noqa: B023
            res[d:d + 3] -= F
            if off is not None:
                g = Rt @ F
                res[d + 3:d + 6] -= np.cross(off, g)
                G -= 0.5 * (np.outer(g, off) + np.outer(off, g)) - np.dot(g, off) * np.eye(3)
        for k, (bi, fn) in enumerate(pb._body_torques):
            if bi == i:
                torque = self._once(("body torque", k), t, lambda: np.asarray(fn(t), float))  # noqa: B023
                res[d + 3:d + 6] -= Rt @ torque
        k_s = pb._body_springs.get(i, np.zeros(3))
        res[d:d + 3] += k_s * bs.c
        if not want_K:
            return
        Kb = K[d:d + 6, d:d + 6]
        Kb[:3, :3] += np.diag(k_s)
        if dynamic:
            Kb[:3, :3] += (cM + aM * cV) * b.mass * np.eye(3)
            Kb[3:, 3:] += (cM + aM * cV) * J
        gX = Rt @ moment
        G += 0.5 * (gX + gX.T) - np.trace(gX) * np.eye(3)
        Kb[3:, 3:] += G

    def _body_element_terms(self, state, res, K, cV, dynamic, want_K):
        """Body elements (Problem.add_body_element, e.g. the oblique cables) act on a body's 6 DOFs
        only, which the reduced problem keeps exact: Problem._element_terms in reduced body
        indices (K is symmetrized with the rest at the end of evaluate). Returns their energy."""
        energy = 0.0
        for i, element in self.problem._body_elements:
            d, bs = self.body_dof0[i], state.bodies[i]
            load = element.load(state.t, bs.c, bs.R, state.v[d:d + 6] if dynamic else None, want_K)
            res[d:d + 6] += load.force
            if want_K:
                K[d:d + 6, d:d + 6] += load.stiffness + (cV * load.damping if dynamic else 0.0)
            energy += load.energy
        return energy

    # ------------------------------------------------------------------ energy
    def kinetic_energy(self, state):
        r = self.r
        motions, Vs = [], []
        ke = 0.0
        for i, (b, bs) in enumerate(zip(self.bodies, state.bodies)):
            d = self.body_dof0[i]
            V, W = state.v[d:d + 3], state.v[d + 3:d + 6]
            motions.append((None, None, bs.R @ hat(W)))
            Vs.append(V)
            ke += 0.5 * b.mass * V @ V + 0.5 * W @ b.inertia @ W
        return ke + self.inertia.kinetic_energy(state.v[:r], Vs, motions)

    def set_rest_equilibrium(self, rest):
        """Make `rest` (a ReducedState of an FE equilibrium, e.g. q = 0 at the FE's rest, with the
        activations that hold it set) an exact equilibrium: the sampled units' residual there,
        the fit error of the hyper-reduction, is subtracted from every later residual. A
        constant force is the gradient of a linear potential (q and the centres; for the
        rotations a torque fixed in the body), so the model stays Lagrangian; without it a
        1e-4 fit of two large, nearly cancelling force families leaves a rest torque that
        turns the resting eye by tenths of a degree.

        Also sets force_scale, the force level Newton's tolerances are relative to, to the FE's
        node-force norm at rest (reactions at the fixed nodes included, as the FE's Newton
        measures it). The projected forces alone balance to nearly zero at any equilibrium, so
        a tolerance relative to them asks a hold step for a 1e-5 reduction of an already tiny
        predictor residual: five iterations where the FE's criterion needs one or two."""
        self.force_offset = np.zeros(self.n_dofs)
        self.force_scale = None
        self.force_offset = -self.evaluate(rest, dynamic=False, want_K=False)[0]
        self._offset_R = [bs.R.copy() for bs in rest.bodies]
        info = self.problem.evaluate(self.lift(rest), dynamic=False, want_K=False)[2]
        self.force_scale = float(np.linalg.norm(info["node_forces"]))

    def _add_offset(self, state, res):
        """res += the gradient of the offset's potential f0 . (q, c) + tau0 . log(R0^T R); returns
        that potential. (Its tangent, of the order of the fit error, is left out.)"""
        f0, r = self.force_offset, self.r
        res[:r] += f0[:r]
        energy = f0[:r] @ state.q
        for d, bs, R0 in zip(self.body_dof0, state.bodies, self._offset_R):
            phi = log_so3(R0.T @ bs.R)
            res[d:d + 3] += f0[d:d + 3]
            res[d + 3:d + 6] += right_jacobian_inv(phi).T @ f0[d + 3:d + 6]
            energy += f0[d:d + 3] @ bs.c + f0[d + 3:d + 6] @ phi
        return energy

    def strain_energy(self, state):
        """The (weighted) stored energy of the tissue."""
        return self.evaluate(state, dynamic=False, want_K=False)[2]["energy"]

    def potential_energy(self, state, info):
        """Total potential of a static state (the weighted stored energy and the bodies' springs),
        the merit of a static solve's line search; None when dead loads act (not expressed here)."""
        pb = self.problem
        if self._loads or pb._body_forces or pb._body_torques or np.any(pb.gravity):
            return None
        springs = sum(0.5 * np.sum(pb._body_springs.get(i, np.zeros(3)) * bs.c * bs.c)
                      for i, bs in enumerate(state.bodies))
        return info["energy"] + springs


_I3 = np.eye(3)


def _hats(x):
    """hat() of each row of x (k, 3) -> (k, 3, 3)."""
    H = np.zeros((len(x), 3, 3))
    H[:, 0, 1], H[:, 0, 2], H[:, 1, 2] = -x[:, 2], x[:, 1], -x[:, 0]
    H[:, 1, 0], H[:, 2, 0], H[:, 2, 1] = x[:, 2], -x[:, 1], x[:, 0]
    return H
