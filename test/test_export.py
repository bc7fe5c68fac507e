"""XDMF time series that ParaView opens: read back with meshio and check the fields."""
import meshio
import numpy as np
import pytest

from eye_orbit_core.export import SeriesWriter, cauchy_stress, von_mises
from eye_orbit_core.integrators import StaticSolver
from eye_orbit_core.materials import neo_hooke_from_E_nu
from eye_orbit_core.mesh import box
from eye_orbit_core.problem import Problem


@pytest.mark.parametrize("volumetric", ["element", "nodal"])
def test_series_round_trip_and_uniaxial_stress(tmp_path, monkeypatch, volumetric):
    elsewhere = tmp_path / "cwd"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # writing from another working directory keeps .xdmf and .h5 together
    mesh = box(0.01, 0.01, 0.01, 2, 2, 2)
    pb = Problem(mesh, {"all": neo_hooke_from_E_nu(1000.0, 0.3, volumetric=volumetric)})
    pb.fix(mesh.node_sets["xmin"], [0])
    pb.fix(mesh.node_sets["ymin"], [1])
    pb.fix(mesh.node_sets["zmin"], [2])
    pb.fix(mesh.node_sets["xmax"], [0], value=lambda t: 1e-4 * t)
    solver = StaticSolver(pb)
    path = tmp_path / "run.xdmf"
    states = []
    with SeriesWriter(str(path), pb) as w:
        s = pb.initial_state()
        for t in (0.5, 1.0):
            s = solver.solve(s, t)
            states.append(s)
            w.write(s)
    assert (tmp_path / "run.h5").exists() and not list(elsewhere.iterdir())
    monkeypatch.chdir(tmp_path)  # meshio's reader opens the .h5 relative to the working directory
    with meshio.xdmf.TimeSeriesReader(str(path)) as r:
        points, cells = r.read_points_cells()
        assert np.allclose(points, mesh.nodes) and cells[0].data.shape == (48, 4)
        times = []
        for k in range(r.num_steps):
            t, pd, cd = r.read_data(k)
            times.append(t)
            assert np.allclose(pd["displacement"], states[k].u, atol=1e-15)
            sig = cd["cauchy_stress"][0].reshape(-1, 3, 3)
            # homogeneous uniaxial state: only sigma_xx, the same in every element, and positive
            assert np.allclose(sig[:, 0, 0], sig[0, 0, 0], rtol=1e-9) and sig[0, 0, 0] > 0
            others = sig.reshape(-1, 9)[:, 1:]
            assert np.abs(others).max() < 1e-8 * sig[0, 0, 0]
            assert np.allclose(cd["von_mises"][0], sig[:, 0, 0], rtol=1e-8)
        assert times == [0.5, 1.0]
    # small strain: sigma_xx ~ E * strain
    sig = cauchy_stress(pb, states[-1])
    assert abs(sig[0, 0, 0] / (1000.0 * 1e-2) - 1) < 0.02
    assert von_mises(np.eye(3)[None] * 5.0)[0] == 0.0
