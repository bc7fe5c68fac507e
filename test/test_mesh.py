"""Mesh construction, geometry and validation; the mesh files and the mirror of mesh_io."""
import numpy as np
import pytest

from eye_orbit_core import mesh_io
from eye_orbit_core.mesh import Mesh, box, perturb


@pytest.mark.parametrize("dims,cells", [((1.0, 2.0, 3.0), (2, 3, 4)), ((0.02, 0.004, 0.004), (10, 2, 2))])
@pytest.mark.parametrize("irregular", [False, True])
def test_box_geometry(dims, cells, irregular):
    mesh = box(*dims, *cells, origin=(0.5, -1.0, 2.0))
    if irregular:
        mesh = perturb(mesh, 0.25, seed=5)
    V = mesh.volumes()
    assert np.all(V > 0)
    vol = np.prod(dims)
    assert abs(V.sum() / vol - 1) < 1e-12, f"volume {V.sum()} vs {vol}"
    assert mesh.n_elements == 6 * np.prod(cells) and mesh.n_nodes == np.prod(np.array(cells) + 1)
    q = mesh.quality()
    assert np.all(q > 0) and np.all(q <= 1 + 1e-12), f"quality range {q.min()}..{q.max()}"
    # outward boundary faces: divergence theorem on the fields 1 and x
    f = mesh.boundary_faces()
    assert len(f) == 4 * (cells[0] * cells[1] + cells[1] * cells[2] + cells[0] * cells[2])
    p = mesh.nodes[f]
    an = 0.5 * np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])  # area-weighted normals
    centroid = p.mean(axis=1)
    assert np.abs(an.sum(axis=0)).max() < 1e-12 * vol ** (2 / 3)
    for ax in range(3):
        # int div(x_ax e_ax) = V = sum over faces of x_ax(centroid) n_ax A (exact for linear fields)
        assert abs((centroid[:, ax] * an[:, ax]).sum() / vol - 1) < 1e-12
    # face sets sit on their faces and cover them
    lo = np.array([0.5, -1.0, 2.0])
    hi = lo + dims
    for ax, name in enumerate("xyz"):
        for side, val in (("min", lo[ax]), ("max", hi[ax])):
            nodes = mesh.node_sets[name + side]
            assert np.allclose(mesh.nodes[nodes, ax], val)
            tri = mesh.surface_sets[name + side]
            other = [d for d in range(3) if d != ax]
            area = np.linalg.norm(0.5 * np.cross(*(mesh.nodes[tri][:, k] - mesh.nodes[tri][:, 0] for k in (1, 2))),
                                  axis=1).sum()
            assert abs(area - dims[other[0]] * dims[other[1]]) < 1e-12 * vol ** (2 / 3)


def test_regular_tet_quality_is_one():
    nodes = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float)
    m = Mesh(nodes, np.array([[0, 1, 2, 3]]))
    if m.volumes()[0] < 0:
        m = Mesh(nodes, np.array([[0, 2, 1, 3]]))
    assert abs(m.quality()[0] - 1) < 1e-12
    flat = Mesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.3, 0.3, 1e-3]]), np.array([[0, 1, 2, 3]]))
    assert 0 < flat.quality()[0] < 0.05


def test_perturb_keeps_boundary_and_is_deterministic():
    m = box(1.0, 1.0, 1.0, 3, 3, 3)
    p1, p2 = perturb(m, 0.25, seed=1), perturb(m, 0.25, seed=1)
    assert np.array_equal(p1.nodes, p2.nodes)
    b = np.unique(m.boundary_faces())
    assert np.array_equal(p1.nodes[b], m.nodes[b])
    assert np.abs(p1.nodes - m.nodes).max() > 0.01


@pytest.mark.parametrize("kwargs,message", [
    (dict(nodes=np.zeros((4, 2)), tets=np.array([[0, 1, 2, 3]])), "nodes must be"),
    (dict(nodes=np.zeros((4, 3)), tets=np.array([[0, 1, 2]])), "tets must be"),
    (dict(nodes=np.zeros((4, 3)), tets=np.array([[0, 1, 2, 4]])), "do not exist"),
    (dict(nodes=np.zeros((4, 3)), tets=np.array([[0, 1, 2, -1]])), "do not exist"),
])
def test_mesh_validation(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Mesh(**kwargs)


def test_check_rejects_inverted_elements():
    nodes = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    Mesh(nodes, np.array([[0, 1, 2, 3]])).check()
    with pytest.raises(ValueError, match="inverted or degenerate"):
        Mesh(nodes, np.array([[0, 2, 1, 3]])).check()


def test_region_lookup_error_names_the_regions():
    m = box(1.0, 1.0, 1.0, 1, 1, 1)
    with pytest.raises(KeyError, match="no region 'fat'"):
        m.region_elements("fat")


def _labelled_box():
    """A small box mesh with two regions, fibres, node and surface sets and meta, like the eye's."""
    m = perturb(box(0.02, 0.01, 0.01, 3, 2, 2, origin=(0.0, 0.002, -0.005)), 0.2, seed=3)
    x = m.nodes
    m.regions = (m.nodes[m.tets].mean(axis=1)[:, 0] > 0.01).astype(np.int64)
    m.region_names = {"muscle": 0, "fat": 1}
    m.fibres = np.zeros((m.n_elements, 3))
    m.fibres[m.regions == 0] = [1.0, 0.0, 0.0]
    m.node_sets["wall"] = np.flatnonzero(x[:, 0] == 0.0)
    m.surface_sets["wall"] = m.faces_where(lambda p: p[:, 0] == 0.0)
    m.meta = {"preset": "test", "eye": "left"}
    return m.check()


def test_npz_roundtrip_is_exact(tmp_path):
    m = _labelled_box()
    mesh_io.save_npz(m, tmp_path / "m.npz")
    back = mesh_io.load_npz(tmp_path / "m.npz")
    assert back.nodes.dtype == np.float64 and back.tets.dtype == np.int64
    assert np.array_equal(back.nodes, m.nodes) and np.array_equal(back.tets, m.tets)
    assert np.array_equal(back.regions, m.regions) and back.region_names == m.region_names
    assert np.array_equal(back.fibres, m.fibres)
    assert back.node_sets.keys() == m.node_sets.keys() and back.surface_sets.keys() == m.surface_sets.keys()
    assert np.array_equal(back.node_sets["wall"], m.node_sets["wall"])
    assert np.array_equal(back.surface_sets["wall"], m.surface_sets["wall"])
    assert back.meta == m.meta


def test_mirror_is_an_orientation_keeping_reflection():
    m = _labelled_box()
    r = mesh_io.mirror(m)
    assert np.array_equal(r.nodes, m.nodes * [1.0, -1.0, 1.0])
    assert np.allclose(r.volumes(), m.volumes(), rtol=1e-14) and r.volumes().min() > 0
    assert np.array_equal(r.fibres, m.fibres * [1.0, -1.0, 1.0])
    # surface triangles stay outward: their area-weighted normals mirror too
    def normals(mesh, tri):
        p = mesh.nodes[tri]
        return np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    n, nr = normals(m, m.surface_sets["wall"]), normals(r, r.surface_sets["wall"])
    assert np.all(n[:, 0] < 0) and np.allclose(nr, n * [1.0, -1.0, 1.0], rtol=1e-12, atol=0)
    back = mesh_io.mirror(r)
    assert np.array_equal(back.nodes, m.nodes) and np.array_equal(back.tets, m.tets)


def test_write_vtu(tmp_path):
    meshio = pytest.importorskip("meshio")
    m = _labelled_box()
    mesh_io.write_vtu(m, tmp_path / "m.vtu")
    v = meshio.read(tmp_path / "m.vtu")
    assert np.array_equal(v.cells_dict["tetra"], m.tets)
    assert np.array_equal(v.cell_data["region"][0], m.regions)
    assert np.allclose(v.cell_data["radius_ratio"][0], m.quality())


@pytest.mark.parametrize("preset", mesh_io.SHIPPED)
def test_shipped_mesh_found_as_package_data(preset):
    f = mesh_io.shipped(preset)
    assert f.is_file()
    m = mesh_io.load(preset)
    assert m.meta["preset"] == preset and m.volumes().min() > 0
    with pytest.raises(ValueError, match="unknown preset 'fine'; known: coarse, paper"):
        mesh_io.shipped("fine")
