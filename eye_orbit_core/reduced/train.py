"""Training a reduced model from FE states: POD of their tissue displacements, ECSW weights
from their projections (forces, and the muscles' stretch means), the mass projected once."""
from dataclasses import asdict

import numpy as np

from ..assembly import deformation_gradients
from . import ecsw
from .basis import pod
from .outputs import SectionForce, StretchWeights, region_elements
from .reduced_model import ReducedModel
from .reduced_problem import ReducedProblem


def train(problem, states, rest, energy_tol=1e-6, max_modes=None, ecsw_tol=1e-3, ecsw_every=1, metadata=None,
          stretch_regions=(), stretch_tol=1e-4, progress=None, ecsw_states=None, activations=None, sections=None,
          section_tol=1e-3):
    """A ReducedModel from FE states (e.g. every step of a few trajectories).

    rest: the FE State the tissue is expanded about (it must meet the prescribed values);
    ecsw_every: use every k-th state for the weights (the basis uses all); or ecsw_states: the
    indices of the states to use (ECSW holds one row block per snapshot: memory bounds it);
    stretch_regions: regions (muscles) whose fibre-stretch mean gets ECSW weights too;
    sections: {region: (elements, distal nodes, w_a of each state)}: regions (muscles) whose
    section force (tension) gets trained weights too (SectionForce.train, to section_tol);
    activations: the {muscle: a} of each state, for the envelope (metadata "envelope": the range
    of q = V^T (d - u_rest) and of each activation over the training states).
    """
    problem.finalize()
    states = list(states)
    if not states:
        raise ValueError("no training states")
    free = problem._free_mask
    S = np.stack([s.u[free] - rest.u[free] for s in states], axis=1)
    V, sigma = pod(S, energy_tol, max_modes)
    full = ReducedProblem(problem, V, rest.u)
    pick = list(range(0, len(states), ecsw_every)) if ecsw_states is None else list(ecsw_states)
    pick, snaps, distorted = _faithful(full, states, pick)
    sampling, report = ecsw.train(full, snaps, ecsw_tol, progress)
    energy_left = float(1.0 - np.sum(sigma[:V.shape[1]] ** 2) / np.sum(sigma ** 2))
    meta = dict(metadata or {})
    meta.update({"n_states": len(states), "energy_tol": energy_tol, "modes": V.shape[1],
                 "ecsw_distorted_snapshots": distorted,
                 "energy_discarded": energy_left, "ecsw_tol": ecsw_tol, "ecsw_states": len(snaps),
                 "ecsw": asdict(report), "envelope": envelope(V, S, activations)})
    stretch = {}
    for region in stretch_regions:
        sw = StretchWeights.train(full, region_elements(problem, region), snaps, stretch_tol)
        stretch[region] = (sw.elements, sw.weights)
    meta["stretch_tol"] = stretch_tol
    section_weights = {}
    for region, (elements, distal, w_a) in (sections or {}).items():
        sf = SectionForce.train(full, elements, distal, snaps, [w_a[i] for i in pick], section_tol)
        section_weights[region] = (sf.cut_elements, sf.weights)
    if sections:
        meta["section_tol"] = section_tol
    model = ReducedModel(V, rest.u.copy(), [b.copy() for b in rest.bodies], sampling, full.inertia.arrays(), meta,
                         stretch, section_weights)
    return model


MIN_VOLUME_RATIO = 0.5  # a projection whose most compressed element keeps less than this of the FE's J


def min_volume_ratio(problem, state):
    """The smallest element volume ratio det F of an FE state (nodes a body carries at its pose)."""
    asm = problem.assembler
    u = problem.node_fields(state, dynamic=False)[0]
    return float(np.linalg.det(deformation_gradients(u, asm.tets, asm.dN)).min())


def _faithful(full, states, pick):
    """The picked states whose projection onto the basis does not distort an element far beyond
    the FE state itself (its smallest det F at least MIN_VOLUME_RATIO of the FE's): their
    indices, their reduced states, and how many were left out. A truncated basis can take a large-rotation state close to inverting a
    thin element; such a projection has unit forces orders of magnitude above the others, and
    one such snapshot outweighs all the rest in the fit (and says nothing about the states the
    model will meet: they are its own solutions, not projections)."""
    pb = full.problem
    keep, reduced = [], []
    for i in pick:
        s, rs = states[i], full.reduce(states[i])
        if min_volume_ratio(pb, full.lift(rs)) >= MIN_VOLUME_RATIO * min_volume_ratio(pb, s):
            keep.append(i)
            reduced.append(rs)
    if not keep:
        raise ValueError(f"every training state's projection onto the {full.r}-mode basis distorts an element "
                         "beyond MIN_VOLUME_RATIO of the FE's: more modes are needed")
    return keep, reduced, len(pick) - len(keep)


def envelope(V, S, activations=None):
    """Range of the reduced coordinates q = V^T (d - u_rest) of the snapshots S (columns), and of
    each muscle's activation: what the model was trained on (outside it, it extrapolates)."""
    q = V.T @ S
    env = {"q_min": q.min(axis=1).tolist(), "q_max": q.max(axis=1).tolist()}
    if activations:
        muscles = sorted({m for a in activations for m in a})
        env["activation_min"] = {m: float(min(a[m] for a in activations if m in a)) for m in muscles}
        env["activation_max"] = {m: float(max(a[m] for a in activations if m in a)) for m in muscles}
    return env
