"""Muscle outputs from a reduced state without a full assembly.

Tension (``SectionForce``): the force a muscle pulls its globe-wrapping part with is the sum of
the muscle's internal forces on the nodes of that part (``EyeModel.muscle_forces``). Each
element's node forces sum to zero, so only the elements straddling the section contribute:
the sum over those (and the nodal-volume patches of their corners, for the pressures) is the
FE's value exactly, for a few dozen elements.

Path length (``StretchWeights``): reference length times the volume mean of the fibre stretch
|F m| over the whole muscle, a smooth sum over many elements. It is hyper-reduced like the
forces: an ECSW fit (tolerance-driven NNLS) of the volume and of the stretch changes of the
training snapshots, so a few weighted elements give it.
"""
import numpy as np

from ..assembly import fibre_stretch
from . import kernels
from .nnls import nnls
from .reduced_problem import Lift


def region_elements(problem, region):
    """Assembler indices of a region's elements."""
    asm = problem.assembler
    return np.searchsorted(asm.elements, problem.mesh.region_elements(region))


class SectionForce:
    """Internal force across a section of a region: its elements' forces on `distal` nodes, from
    the elements that have nodes on both sides (exact), or from a trained, weighted subset of
    them (``train``: tens of elements instead of hundreds, for the node's 1 kHz outputs)."""

    def __init__(self, rp, elements, distal, cut=None, weights=None):
        """cut, weights: a subset of the straddling elements (assembler indices) and their
        non-negative weights (default: all straddling elements at weight 1, the exact force)."""
        pb, asm = rp.problem, rp.problem.assembler
        elements = np.asarray(elements, np.int64)
        is_distal = np.zeros(pb.mesh.n_nodes, bool)
        is_distal[distal] = True
        d = is_distal[asm.tets[elements]]
        straddling = elements[d.any(axis=1) & ~d.all(axis=1)]
        if cut is None:
            cut, weights = straddling, np.ones(len(straddling))
        else:
            cut, weights = np.asarray(cut, np.int64), np.asarray(weights, float)
            if cut.shape != weights.shape or not np.all(np.isin(cut, straddling)) or np.any(weights < 0):
                raise ValueError("section weights must be non-negative, one per element, on elements that "
                                 "straddle the section")
        self.cut_elements, self.weights = cut, weights
        q = np.searchsorted(asm.nv_elems, cut)
        nodal = asm.nodal_vol[cut]
        groups = np.unique(asm.corner_g[q[nodal]]) if nodal.any() else np.zeros(0, np.int64)
        patch = [asm.nv_elems[asm.inc_elem[asm.inc_ptr[g]:asm.inc_ptr[g + 1]]] for g in groups]
        L = np.unique(np.concatenate([cut] + patch)).astype(np.int64)
        nodes, ltets = np.unique(asm.tets[L], return_inverse=True)
        self.tets = ltets.reshape(-1, 4).astype(np.int64)
        take = lambda a: np.ascontiguousarray(a[L])  # noqa: E731
        self.dN, self.V0, self.code, self.params = take(asm.dN), take(asm.V0), take(asm.code), take(asm.params)
        self.fibre, self.eta, self.nodal_vol = take(asm.fibre), take(asm.eta), take(asm.nodal_vol)
        self.cut = np.searchsorted(L, cut).astype(np.int64)
        corner = np.zeros((len(cut), 4), np.int64)
        corner[nodal] = np.searchsorted(groups, asm.corner_g[q[nodal]])
        self.corner_g = corner
        self.g_ptr = np.concatenate([[0], np.cumsum([len(p) for p in patch])]).astype(np.int64)
        self.g_el = np.searchsorted(L, np.concatenate(patch)).astype(np.int64) if patch else np.zeros(0, np.int64)
        self.gV, self.gcode, self.gparams = asm.gV[groups], asm.gcode[groups], asm.gparams[groups]
        self.distal = is_distal[nodes]
        self.lift = Lift(pb, rp.Vn, rp.u_rest, nodes)
        self.n_elements = len(L)
        self._no_parts = np.zeros((0, 3))

    def __call__(self, state, activation, parts=None):
        """Force (N) of the section's far side on the distal side, at a per-element (or scalar)
        activation of the Hill or Ehret term. parts (len(cut), 3), if given, receives each cut
        element's own contribution."""
        r = self.lift.r
        act = np.broadcast_to(np.asarray(activation, float), (len(self.V0),)).copy()
        return kernels.section_force(state.q, state.v[:r], *Lift.bodies_of(state, r), *self.lift.rows, self.tets,
                                     self.dN, self.V0, self.code, self.params, self.fibre, act, self.nodal_vol,
                                     self.eta, self.cut, self.corner_g, self.g_ptr, self.g_el, self.gV, self.gcode,
                                     self.gparams, self.distal, self.weights,
                                     self._no_parts if parts is None else parts)

    @classmethod
    def train(cls, rp, elements, distal, states, activations, tol=1e-3):
        """A weighted subset of the straddling elements whose force matches the exact one on
        every training state (reduced states, with the muscle's w_a of each): an ECSW fit of
        the three force components, each state scaled by its own force (floored at 1e-2 of the
        largest) so that quiet and pulling states count alike. Raises ValueError when tol
        cannot be met."""
        exact = cls(rp, elements, distal)
        blocks, norms = [], []
        for s, a in zip(states, activations):
            parts = np.zeros((len(exact.cut_elements), 3))
            norms.append(np.linalg.norm(exact(s, a, parts)))
            blocks.append(parts.T)
        floor = 1e-2 * max(max(norms), 1e-300)
        G = np.vstack([b / max(n, floor) for b, n in zip(blocks, norms)])
        res = nnls(G, G.sum(axis=1), tol)
        if not res.converged:
            raise ValueError(f"section weights cannot meet tolerance {tol:g} (reached {res.residual:.3g})")
        keep = np.flatnonzero(res.x > 0)
        return cls(rp, elements, distal, exact.cut_elements[keep], res.x[keep])


class StretchWeights:
    """Volume-mean fibre stretch of a region from a few weighted elements (ECSW-trained)."""

    def __init__(self, rp, elements, weights):
        asm = rp.problem.assembler
        self.elements = np.asarray(elements, np.int64)
        self.weights = np.asarray(weights, float)
        nodes, ltets = np.unique(asm.tets[self.elements], return_inverse=True)
        self.tets = ltets.reshape(-1, 4).astype(np.int64)
        self.dN, self.fibre = asm.dN[self.elements], asm.fibre[self.elements]
        self.wV = self.weights * asm.V0[self.elements]
        self.lift = Lift(rp.problem, rp.Vn, rp.u_rest, nodes)

    def __call__(self, state):
        bc, bR, _ = Lift.bodies_of(state, self.lift.r)
        return float(kernels.stretch_mean(state.q, bc, bR, *self.lift.rows, self.tets, self.dN, self.fibre, self.wV))

    @classmethod
    def train(cls, rp, elements, states, tol=1e-3):
        """Weights such that sum w_e V_e = sum V_e and sum w_e V_e (lambda_e - 1) matches on every
        training state (reduced states); raises ValueError when tol cannot be met."""
        asm = rp.problem.assembler
        elements = np.asarray(elements, np.int64)
        lift = Lift(rp.problem, rp.Vn, rp.u_rest, np.arange(rp.problem.mesh.n_nodes))
        V0 = asm.V0[elements]
        rows = [V0 / V0.sum()]
        for s in states:
            u, _ = lift(s, False)
            d = V0 * (fibre_stretch(u, asm.tets[elements], asm.dN[elements], asm.fibre[elements]) - 1.0)
            rows.append(d)
        dev = np.array(rows[1:])
        scale = max(np.abs(dev.sum(axis=1)).max(), 1e-300)
        G = np.vstack([rows[0][None, :], dev / scale])
        res = nnls(G, G.sum(axis=1), tol)
        if not res.converged:
            raise ValueError(f"stretch weights cannot meet tolerance {tol:g} (reached {res.residual:.3g})")
        keep = np.flatnonzero(res.x > 0)
        return cls(rp, elements[keep], res.x[keep])
