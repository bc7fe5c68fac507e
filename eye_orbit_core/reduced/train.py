"""Training a reduced model from FE states: POD of their tissue displacements, ECSW weights
from their projections (forces, and the muscles' stretch means), the mass projected once."""
from dataclasses import asdict

import numpy as np

from . import ecsw
from .basis import pod
from .outputs import StretchWeights, region_elements
from .reduced_model import ReducedModel
from .reduced_problem import ReducedProblem


def train(problem, states, rest, energy_tol=1e-6, max_modes=None, ecsw_tol=1e-3, ecsw_every=1, metadata=None,
          stretch_regions=(), stretch_tol=1e-4, progress=None):
    """A ReducedModel from FE states (e.g. every step of a few trajectories).

    rest: the FE State the tissue is expanded about (it must meet the prescribed values);
    ecsw_every: use every k-th state for the weights (the basis uses all);
    stretch_regions: regions (muscles) whose fibre-stretch mean gets ECSW weights too.
    """
    problem.finalize()
    states = list(states)
    if not states:
        raise ValueError("no training states")
    free = problem._free_mask
    S = np.stack([s.u[free] - rest.u[free] for s in states], axis=1)
    V, sigma = pod(S, energy_tol, max_modes)
    full = ReducedProblem(problem, V, rest.u)
    snaps = [full.reduce(s) for s in states[::ecsw_every]]
    sampling, report = ecsw.train(full, snaps, ecsw_tol, progress)
    energy_left = float(1.0 - np.sum(sigma[:V.shape[1]] ** 2) / np.sum(sigma ** 2))
    meta = dict(metadata or {})
    meta.update({"n_states": len(states), "energy_tol": energy_tol, "modes": V.shape[1],
                 "energy_discarded": energy_left, "ecsw_tol": ecsw_tol, "ecsw_states": len(snaps),
                 "ecsw": asdict(report)})
    stretch = {}
    for region in stretch_regions:
        sw = StretchWeights.train(full, region_elements(problem, region), snaps, stretch_tol)
        stretch[region] = (sw.elements, sw.weights)
    meta["stretch_tol"] = stretch_tol
    model = ReducedModel(V, rest.u.copy(), [b.copy() for b in rest.bodies], sampling, full.inertia.arrays(), meta,
                         stretch)
    return model
