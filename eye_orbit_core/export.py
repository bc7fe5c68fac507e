"""Results for ParaView: XDMF time series (meshio) of displacement, stress, activation and region.

Cells are the assembled elements (the tissues; the rigid globe is not meshed). Point data:
displacement (m). Cell data: region id, activation w_a, fibre direction, Cauchy stress (Pa,
3x3 flattened) and von Mises stress (Pa).
"""
import meshio
import numpy as np

from .material_kernels import full_stress


def cauchy_stress(problem, state):
    """Cauchy stress (m, 3, 3) of the assembled elements at a state (elastic part, element J)."""
    asm = problem.assembler
    asm.activation = problem.activation_at(state.t)
    u, _, _ = problem.node_fields(state, dynamic=False)
    ue = u[asm.tets]  # (m, 4, 3)
    F = np.eye(3)[None] + np.einsum("mai,maJ->miJ", ue, asm.dN)
    sigma = np.empty_like(F)
    for e in range(len(F)):
        _, P, _ = full_stress(asm.code[e], asm.params[e], F[e], asm.fibre[e], asm.activation[e], False)
        sigma[e] = P @ F[e].T / np.linalg.det(F[e])
    return sigma


def von_mises(sigma):
    s = sigma - np.trace(sigma, axis1=1, axis2=2)[:, None, None] / 3.0 * np.eye(3)
    return np.sqrt(1.5 * np.einsum("mij,mij->m", s, s))


class SeriesWriter:
    """with SeriesWriter("run.xdmf", problem) as w: w.write(state) per frame."""

    def __init__(self, path, problem):
        self.problem = problem.finalize()
        asm = problem.assembler
        self._writer = meshio.xdmf.TimeSeriesWriter(path)
        self._points = problem.mesh.nodes
        self._cells = [("tetra", asm.tets)]

    def __enter__(self):
        self._writer.__enter__()
        self._writer.write_points_cells(self._points, self._cells)
        return self

    def __exit__(self, *exc):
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
        self._writer.write_data(state.t, point_data={"displacement": u}, cell_data=cell)
