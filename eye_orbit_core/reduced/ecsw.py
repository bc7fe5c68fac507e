"""Energy-conserving sampling and weighting (ECSW; Farhat, Avery, Chapman & Cortial 2014,
Farhat, Chapman & Avery 2015): a few units with non-negative weights whose weighted sum of
projected forces matches the sum over all units on training snapshots.

Units are local energies: elements (their element part, Kelvin-Voigt viscosity and the Hill
term with its force-velocity factor) and averaged-nodal-volume groups (V_g U(J_g), which
couples the elements of a node patch). A weighted sum of local energies stays an energy, so
the reduced model keeps the FE's structure: conservative without damping, dissipative with.
The two families are fitted separately, each to its own tolerance relative to its own total:
their totals are large and nearly cancel in a nearly incompressible tissue, so one fit of the
sum would let the error of either hide in the other's round-off.

The rows are the projected force components of every snapshot (body torques over the
problem's length, so all rows are forces), each snapshot scaled by its total's norm so that
quiet and violent snapshots count alike.
"""
from dataclasses import dataclass

import numpy as np

from . import kernels
from .nnls import nnls
from .reduced_problem import ReducedProblem, Sampling


@dataclass
class ECSWReport:
    element_residual: float
    group_residual: float
    element_iterations: int
    group_iterations: int
    n_elements: int
    n_groups: int
    skipped_snapshots: int = 0  # with non-finite unit forces (an element inverted by the projection)


def unit_contributions(full, rstate):
    """Projected forces (n_elements, n_red) and (n_groups, n_red) of every unit of `full` (a
    ReducedProblem sampling all units at weight 1) at a reduced state."""
    u, v = full._local_fields(rstate, True)
    act = full.activation_at(rstate.t)
    Ce = np.zeros((len(full.el_sel), full.n_dofs))
    kernels.element_contributions(u, v, full.tets, full.dN, full.V0, full.code, full.params, full.fibre, act,
                                  full.nodal_vol, full.eta, full.el_sel, full.W, Ce)
    Cg = np.zeros((len(full.g_sel), full.n_dofs))
    if len(full.g_sel):
        kernels.group_contributions(u, full.tets, full.dN, full.V0, full.g_ptr, full.g_el, full.gV, full.gcode,
                                    full.gparams, full.g_sel, full.W, Cg)
    return Ce, Cg


def snapshot_divisors(norms):
    """What each snapshot's rows are divided by: its total's norm, so that quiet and violent
    snapshots count alike, floored at 1e-3 of the median norm so that a snapshot whose total
    nearly vanishes is not blown up. The floor is relative to the median, not the largest: a few
    snapshots with forces orders above the rest (crushed patches of the thin contact layer)
    would otherwise floor all the others, whose rows then hardly count, and the fit would
    sample just the few units those few need (7 nodal-volume groups of 8000 on the full coarse
    training set, and static positions off by 5 deg)."""
    norms = np.asarray(norms, float)
    med = float(np.median(norms)) if len(norms) else 0.0
    floor = 1e-3 * med if med > 0 else (1e-3 * norms.max() if len(norms) and norms.max() > 0 else 1.0)
    return np.maximum(norms, floor)


def train(full, snapshots, tol=1e-3, progress=None):
    """Weights for the units of `full` (a ReducedProblem with Sampling.full) from reduced
    snapshot states (ReducedProblem.reduce of FE states). Returns (Sampling, ECSWReport);
    raises ValueError when a family cannot meet tol (too few snapshots for the basis, or a
    target outside the cone of the contributions)."""
    if not isinstance(full, ReducedProblem) or len(full.el_sel) != len(full.problem.assembler.elements):
        raise ValueError("train() needs the reduced problem of all units (Sampling.full)")
    if not snapshots:
        raise ValueError("no training snapshots")
    row_scale = np.ones(full.n_dofs)
    for d in full.body_dof0:
        row_scale[d + 3:d + 6] = 1.0 / full.length_scale
    blocks_e, blocks_g = [], []
    skipped = 0
    for k, s in enumerate(snapshots):
        Ce, Cg = unit_contributions(full, s)
        if not (np.all(np.isfinite(Ce)) and np.all(np.isfinite(Cg))):
            # the projection of an FE state can invert an element the FE state did not (the basis
            # is truncated): such a snapshot says nothing about the forces the model will meet
            skipped += 1
            continue
        blocks_e.append(Ce.T * row_scale[:, None])
        blocks_g.append(Cg.T * row_scale[:, None])
        if progress:
            progress(k + 1, len(snapshots))
    if not blocks_e:
        raise ValueError(f"ECSW: all {len(snapshots)} snapshots have non-finite unit forces")
    sampling, fits = {}, {}
    for name, blocks in (("element", blocks_e), ("group", blocks_g)):
        n_units = blocks[0].shape[1]
        if n_units == 0:
            sampling[name] = (np.zeros(0, np.int64), np.zeros(0))
            fits[name] = None
            continue
        norms = np.array([np.linalg.norm(B.sum(axis=1)) for B in blocks])
        G = np.vstack([B / d for B, d in zip(blocks, snapshot_divisors(norms))])
        res = nnls(G, G.sum(axis=1), tol)
        if not res.converged:
            raise ValueError(f"ECSW: the {name} units cannot meet tolerance {tol:g} (reached {res.residual:.3g} "
                             f"after {res.iterations} iterations)")
        keep = np.flatnonzero(res.x > 0)
        sampling[name] = (keep, res.x[keep])
        fits[name] = res
    report = ECSWReport(*(fits[k].residual if fits[k] else 0.0 for k in ("element", "group")),
                        *(fits[k].iterations if fits[k] else 0 for k in ("element", "group")),
                        len(sampling["element"][0]), len(sampling["group"][0]), skipped)
    return Sampling(*sampling["element"], *sampling["group"]), report
