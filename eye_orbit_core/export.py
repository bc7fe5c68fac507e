"""Results for ParaView: XDMF time series (meshio) of displacement, stress, activation and region.

Cells are the assembled elements (the tissues; the rigid globe is not meshed). Point data:
displacement (m). Cell data: region id, activation w_a, fibre direction, Cauchy stress (Pa,
3x3 flattened) and von Mises stress (Pa).
"""
import contextlib
import os

import meshio
import numpy as np

from .assembly import deformation_gradients
from .material_kernels import element_part, full_stress, volumetric


def cauchy_stress(problem, state):
    """Cauchy stress (m, 3, 3) of the assembled elements at a state (elastic part), with the
    pressure of averaged-nodal-volume materials taken from their nodal volumes, as in the FE."""
    asm = problem.assembler
    asm.activation = problem.activation_at(state.t)
    u, _, _ = problem.node_fields(state, dynamic=False)
    F = deformation_gradients(u, asm.tets, asm.dN)
    J = np.linalg.det(F)
    pbar = np.zeros(len(F))
    if len(asm.nv_elems):
        q = asm.nv_elems
        Jg = np.bincount(asm.corner_g.ravel(), np.repeat(asm.V0[q] * J[q] / 4.0, 4), len(asm.gV)) / asm.gV
        dU = np.array([volumetric(c, p, j)[1] for c, p, j in zip(asm.gcode, asm.gparams, Jg)])
        pbar[q] = dU[asm.corner_g].mean(axis=1)
    sigma = np.empty_like(F)
    for e in range(len(F)):
        args = (asm.code[e], asm.params[e], F[e], asm.fibre[e], asm.activation[e], False)
        if asm.nodal_vol[e]:
            _, P, _ = element_part(*args)
            P = P + pbar[e] * J[e] * np.linalg.inv(F[e]).T  # p dJ/dF = p cof F
        else:
            _, P, _ = full_stress(*args)
        sigma[e] = P @ F[e].T / J[e]
    return sigma


def von_mises(sigma):
    s = sigma - np.trace(sigma, axis1=1, axis2=2)[:, None, None] / 3.0 * np.eye(3)
    return np.sqrt(1.5 * np.einsum("mij,mij->m", s, s))


class SeriesWriter:
    """with SeriesWriter("run.xdmf", problem) as w: w.write(state) per frame."""

    def __init__(self, path, problem):
        self.problem = problem.finalize()
        asm = problem.assembler
        path = os.path.abspath(path)
        # meshio opens the .h5 beside the *working directory*, and the .xdmf refers to it by its
        # bare name: open it from the output directory so the pair stays together
        self._dir = os.path.dirname(path)
        with contextlib.chdir(self._dir):
            self._writer = meshio.xdmf.TimeSeriesWriter(path)
        self._points = problem.mesh.nodes
        self._cells = [("tetra", asm.tets)]

    def __enter__(self):
        with contextlib.chdir(self._dir):
            self._writer.__enter__()
            self._writer.write_points_cells(self._points, self._cells)
        return self

    def __exit__(self, *exc):
        with contextlib.chdir(self._dir):
            return self._writer.__exit__(*exc)

    def write(self, state):
        pb = self.problem
        u, _, _ = pb.node_fields(state, dynamic=False)
        sigma = cauchy_stress(pb, state)
        asm = pb.assembler
        cell = {
            "region": [asm.region_of.astype(np.int32)],
            "activation": [asm.activation.copy()],
            "fibre": [asm.fibre],
            "cauchy_stress": [sigma.reshape(-1, 9)],
            "von_mises": [von_mises(sigma)],
        }
        with contextlib.chdir(self._dir):
            self._writer.write_data(state.t, point_data={"displacement": u}, cell_data=cell)
