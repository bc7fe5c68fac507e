"""Node-space assembly: precomputed geometry, sparse pattern and scatter maps.

The assembler owns what depends only on the mesh and its materials: shape
function gradients, reference volumes, per-element material data, the
averaged-nodal-volume groups, and the pattern of 3x3 node blocks. It returns
node forces (n, 3) and node blocks (n_blocks, 3, 3); ``dofs`` reduces them to
the solver's unknowns.
"""
import numba as nb
import numpy as np

from . import assembly_kernels as ak
from . import material_kernels as mk


def shape_gradients(mesh):
    """Reference gradients dN (m, 4, 3) and volumes V0 (m,) of linear tets."""
    p = mesh.nodes[mesh.tets]
    D = np.transpose(p[:, 1:] - p[:, :1], (0, 2, 1))  # columns: edges from node 0
    V0 = np.linalg.det(D) / 6.0
    if np.any(V0 <= 0):
        raise ValueError(f"{np.sum(V0 <= 0)} inverted or degenerate elements")
    Dinv = np.linalg.inv(D)  # rows: gradients of N1..N3
    dN = np.empty((len(p), 4, 3))
    dN[:, 1:] = Dinv
    dN[:, 0] = -Dinv.sum(axis=1)
    return dN, V0


def deformation_gradients(u, tets, dN):
    """F = I + grad u (m, 3, 3) of linear tets for node displacements u (n, 3)."""
    return np.eye(3)[None] + np.einsum("mai,maJ->miJ", u[tets], dN)


def fibre_stretch(u, tets, dN, fibre):
    """|F m| per element for node displacements u (fibre m of each element)."""
    return np.linalg.norm(np.einsum("miJ,mJ->mi", deformation_gradients(u, tets, dN), fibre), axis=1)


class Assembler:
    """Internal, inertial and viscous forces and tangents of a mesh with materials.

    materials: region name -> Material; regions without one are not assembled
    (e.g. the inside of a rigid globe). activation: per-element array, set by
    the caller between steps.
    """

    def __init__(self, mesh, materials):
        unknown = set(materials) - set(mesh.region_names)
        if unknown:
            raise KeyError(f"materials given for unknown regions {sorted(unknown)}; "
                           f"mesh regions are {sorted(mesh.region_names)}")
        self.mesh = mesh
        self.materials = dict(materials)
        elems = np.concatenate([mesh.region_elements(r) for r in materials]) if materials else np.zeros(0, int)
        self.elements = np.sort(elems)
        self.tets = mesh.tets[self.elements]
        self.dN, self.V0 = shape_gradients(type(mesh)(mesh.nodes, self.tets))
        m = len(self.elements)
        self.code = np.zeros(m, np.int64)
        self.params = np.zeros((m, mk.N_PARAMS))
        self.rho = np.zeros(m)
        self.eta = np.zeros(m)
        self.nodal_vol = np.zeros(m, np.bool_)
        self.region_of = mesh.regions[self.elements]
        inv = {v: k for k, v in mesh.region_names.items()}
        for rid in np.unique(self.region_of):
            mat = self.materials[inv[rid]]
            sel = self.region_of == rid
            self.code[sel] = mat.code
            self.params[sel] = mat.param_vector
            self.rho[sel] = mat.density
            self.eta[sel] = mat.viscosity
            self.nodal_vol[sel] = mat.volumetric == "nodal"
        self.fibre = np.ascontiguousarray(mesh.fibres[self.elements])
        needs = np.zeros(m, bool)
        for rid in np.unique(self.region_of):
            needs[self.region_of == rid] = self.materials[inv[rid]].has_fibres
        norms = np.linalg.norm(self.fibre, axis=1)
        if np.any(needs & (np.abs(norms - 1.0) > 1e-6)):
            raise ValueError("fibre directions must be unit vectors in every muscle element")
        self.activation = np.zeros(m)
        self._build_nodal_groups()
        self._build_pattern()

    # ------------------------------------------------------------------ setup
    def _build_nodal_groups(self):
        """One group per region with nodal volumetric integration; a node shared by two
        such regions gets one nodal volume in each (no averaging across materials)."""
        q_elems = np.flatnonzero(self.nodal_vol)
        self.nv_elems = q_elems
        n = self.mesh.n_nodes
        if len(q_elems) == 0:
            self.corner_g = np.zeros((0, 4), np.int64)
            self.gV = np.zeros(0)
            self.gnode = np.zeros(0, np.int64)
            return
        reg = self.region_of[q_elems]
        keys = reg[:, None] * n + self.tets[q_elems]  # (q, 4)
        ukeys, inv = np.unique(keys.ravel(), return_inverse=True)
        self.corner_g = inv.reshape(-1, 4).astype(np.int64)
        self.gnode = (ukeys % n).astype(np.int64)
        ng = len(ukeys)
        self.gV = np.bincount(self.corner_g.ravel(), np.repeat(self.V0[q_elems] / 4.0, 4), ng)
        first = np.zeros(ng, np.int64)
        first[self.corner_g.ravel()] = np.repeat(q_elems, 4)
        self.gcode = self.code[first].copy()
        self.gparams = self.params[first].copy()
        # incidence gnode -> (element in nv_elems, corner)
        flat_g = self.corner_g.ravel()
        order = np.argsort(flat_g, kind="stable")
        self.inc_elem = (order // 4).astype(np.int64)
        self.inc_corner = (order % 4).astype(np.int64)
        self.inc_ptr = np.concatenate([[0], np.cumsum(np.bincount(flat_g, minlength=ng))]).astype(np.int64)
        # patches: the nodes of the elements around each gnode
        patch_nodes, patch_ptr = [], [0]
        loc = np.zeros((len(q_elems), 4, 4), np.int64)
        tq = self.tets[q_elems]
        for g in range(ng):
            inc = self.inc_elem[self.inc_ptr[g]:self.inc_ptr[g + 1]]
            nodes = np.unique(tq[inc])
            patch_nodes.append(nodes)
            patch_ptr.append(patch_ptr[-1] + len(nodes))
            corners = self.inc_corner[self.inc_ptr[g]:self.inc_ptr[g + 1]]
            loc[inc, corners] = np.searchsorted(nodes, tq[inc])
        self.patch_ptr = np.array(patch_ptr, np.int64)
        self.patch_nodes = np.concatenate(patch_nodes).astype(np.int64)
        self.loc = loc

    def _build_pattern(self):
        n = self.mesh.n_nodes
        t = self.tets
        rows = [np.repeat(t, 4, axis=1).ravel()]
        cols = [np.tile(t, (1, 4)).ravel()]
        pair_rows, pair_cols, self.pair_ptr = [], [], [0]
        if len(self.nv_elems):
            for g in range(len(self.gV)):
                nodes = self.patch_nodes[self.patch_ptr[g]:self.patch_ptr[g + 1]]
                pair_rows.append(np.repeat(nodes, len(nodes)))
                pair_cols.append(np.tile(nodes, len(nodes)))
                self.pair_ptr.append(self.pair_ptr[-1] + len(nodes) ** 2)
            rows += pair_rows
            cols += pair_cols
        keys = np.unique(np.concatenate(rows) * n + np.concatenate(cols))
        self.block_rows = (keys // n).astype(np.int64)
        self.block_cols = (keys % n).astype(np.int64)
        self.n_blocks = len(keys)
        el_keys = (np.repeat(t, 4, axis=1) * n + np.tile(t, (1, 4)))
        self.blockpos = np.searchsorted(keys, el_keys).astype(np.int64)
        self.pair_ptr = np.array(self.pair_ptr, np.int64)
        if pair_rows:
            self.pair_pos = np.searchsorted(keys, np.concatenate(pair_rows) * n + np.concatenate(pair_cols))
        else:
            self.pair_pos = np.zeros(0, np.int64)
        self.pair_pos = self.pair_pos.astype(np.int64)
        m = len(self.elements)
        self._energy = np.zeros(m)
        self._pbar = np.zeros(m)
        self._hg = np.zeros((len(self.nv_elems), 4, 3))
        self._d2U = np.zeros(len(self.gV))
        if len(self.nv_elems):
            # work of the patch term per block row, to split the rows evenly between threads
            npn = np.diff(self.patch_ptr)
            w = np.bincount(self.patch_nodes, np.repeat(npn, npn).astype(float), n)
            self._row_work = np.cumsum(w)
        self._row_bounds = {}
        self._parts = {}

    def _partition(self):
        """Per-thread node ranges (balanced by element incidences) and element lists for
        ``element_assemble``: (part_elems, part_ptr, slot, node_bounds). Elements with nodes
        in two ranges get a buffer slot and are shared out evenly between the threads."""
        k = max(1, nb.get_num_threads())
        if k not in self._parts:
            n = self.mesh.n_nodes
            cum = np.cumsum(np.bincount(self.tets.ravel(), minlength=n))
            bounds = np.concatenate([[0], np.searchsorted(cum, cum[-1] * np.arange(1, k) / k) if len(cum) else
                                     np.zeros(k - 1, int), [n]]).astype(np.int64)
            node_part = np.searchsorted(bounds, np.arange(n), side="right") - 1
            ep = node_part[self.tets]
            inner = np.all(ep == ep[:, :1], axis=1)
            iface = np.flatnonzero(~inner)
            slot = -np.ones(len(self.tets), np.int64)
            slot[iface] = np.arange(len(iface))
            lists = [np.flatnonzero(inner & (ep[:, 0] == j)) for j in range(k)]
            share = np.array_split(iface, k)
            lists = [np.concatenate([a, b]) for a, b in zip(lists, share)]
            ptr = np.concatenate([[0], np.cumsum([len(x) for x in lists])]).astype(np.int64)
            self._parts[k] = (np.concatenate(lists).astype(np.int64), ptr, slot, bounds)
        return self._parts[k]

    def _patch_row_bounds(self):
        """Node-id bounds of the block rows each thread owns in the patch term."""
        k = max(1, nb.get_num_threads())
        if k not in self._row_bounds:
            cuts = np.searchsorted(self._row_work, self._row_work[-1] * np.arange(1, k) / k)
            self._row_bounds[k] = np.concatenate([[0], cuts, [self.mesh.n_nodes]]).astype(np.int64)
        return self._row_bounds[k]

    # --------------------------------------------------------------- evaluate
    def assemble(self, u, v, acc, cM=0.0, cV=0.0, want_K=True):
        """Node forces (n, 3), node blocks (n_blocks, 3, 3) and stored elastic energy.

        u, v, acc: node displacement, velocity, acceleration (n, 3). The tangent is
        dK/dd + cV dC/dd + cM M for an integrator with dv/dd = cV, da/dd = cM.
        """
        n = self.mesh.n_nodes
        f = np.zeros((n, 3))
        blocks = np.zeros((self.n_blocks if want_K else 0, 3, 3))
        u, v, acc = (np.ascontiguousarray(x, dtype=float) for x in (u, v, acc))
        energy = 0.0
        if len(self.nv_elems):
            energy += ak.nodal_pressures(u, self.tets, self.dN, self.V0, self.nv_elems, self.corner_g,
                                         self.inc_ptr, self.inc_elem, self.gV, self.gcode, self.gparams,
                                         want_K, self._pbar, self._hg, self._d2U)
        ak.element_assemble(u, v, acc, self.tets, self.dN, self.V0, self.code, self.params, self.fibre,
                            np.ascontiguousarray(self.activation, dtype=float), self.nodal_vol, self._pbar,
                            self.eta, self.rho, float(cM), float(cV), want_K, self.blockpos,
                            *self._partition(), f, blocks, self._energy)
        energy += float(self._energy.sum())
        if len(self.nv_elems) and want_K:
            ak.nodal_patch(self._hg, self._d2U, self.gV, self.loc, self.inc_ptr, self.inc_elem,
                           self.inc_corner, self.patch_ptr, self.patch_nodes, self.pair_ptr, self.pair_pos,
                           self._patch_row_bounds(), blocks)
        return f, blocks, energy

    def kinetic_energy(self, v):
        """1/2 v^T M v with the consistent mass, for a node velocity field (n, 3)."""
        ve = v[self.tets]  # (m, 4, 3)
        s = ve.sum(axis=1)
        # sum_ab (1 + delta_ab) v_a.v_b = |sum v|^2 + sum |v_a|^2
        q = np.einsum("ij,ij->i", s, s) + np.einsum("ijk,ijk->i", ve, ve)
        return 0.5 * float(np.sum(self.rho * self.V0 / 20.0 * q))
