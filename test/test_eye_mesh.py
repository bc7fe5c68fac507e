"""The eye-orbit mesh generator (eye_orbit_core.eye_geometry): geometry, sets, quality, determinism.

Generation takes ~11 s (coarse) and ~18 s (paper) with gmsh 4.15.2; each mesh is generated once per
module (fixtures) and compared with the shipped copy in eye_orbit_core/data/.
"""
import numpy as np
import pytest

gmsh = pytest.importorskip("gmsh")

from eye_orbit_core import eye_geometry as eg  # noqa: E402
from eye_orbit_core.cli import main as cli_main  # noqa: E402

R = 0.012
REGIONS = ["LR", "MR", "SR", "IR", "globe_contact", "intraconal_fat", "extraconal_fat"]


@pytest.fixture(scope="module")
def coarse():
    return eg.generate("coarse")


@pytest.fixture(scope="module")
def coarse_right():
    return eg.generate("coarse", eye="right")


@pytest.fixture(scope="module")
def paper():
    return eg.generate("paper")


def _same_gmsh(shipped):
    return shipped.meta.get("gmsh") == gmsh.__version__


def test_regions_and_counts(coarse):
    assert list(coarse.region_names) == REGIONS
    counts = {n: len(coarse.region_elements(n)) for n in REGIONS}
    # coarse preset: ~8.1k tets (see docs/mesh.md; the thin layers set the floor)
    assert 5000 <= coarse.n_elements <= 9000
    for n in ("LR", "MR", "SR", "IR"):
        assert 300 <= counts[n] <= 1500, (n, counts[n])
    assert counts["globe_contact"] >= 500
    assert counts["intraconal_fat"] >= 100 and counts["extraconal_fat"] >= 1000


def test_positive_volumes_and_quality(coarse):
    V = coarse.volumes()
    assert V.min() > 0
    coarse.check()
    q = coarse.quality()
    assert q.min() > 0.05          # coarse: 0.055 achieved (paper preset: > 0.1, tested below)
    assert q.mean() > 0.5
    assert np.mean(q < 0.2) < 0.1


def test_globe_surface_on_sphere(coarse):
    g = coarse.node_sets["globe_surface"]
    assert len(g) > 100
    r = np.linalg.norm(coarse.nodes[g], axis=1)
    assert np.abs(r - R).max() < 1e-9
    # only the part inside the orbit (behind the anterior opening) touches tissue: the opening
    # meets the globe on the circle x = R cos(theta_c), theta_c = atan(7.5 mm / 11 mm)
    x_c = R * np.cos(np.arctan2(7.5, 11.0))
    assert coarse.nodes[g, 0].max() <= x_c + 1e-12
    assert coarse.nodes[g, 0].min() < -0.011
    # the whole globe surface inside the orbit is covered by tissue: area of the triangles
    tri = coarse.nodes[coarse.surface_sets["globe_surface"]]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    exact = 2 * np.pi * R * (R + x_c)
    assert abs(area / exact - 1) < 0.03


def test_insertions_and_origins(coarse):
    paths = eg.muscle_paths(eye="left")
    glob = set(coarse.node_sets["globe_surface"].tolist())
    for n, d in eg.MUSCLES.items():
        ins = coarse.node_sets[f"{n}_insertion"]
        assert len(ins) >= 4
        assert set(ins.tolist()) <= glob
        ref = eg._to_orbit(d["insertion"], "left")
        ref = R * ref / np.linalg.norm(ref)
        dist = np.linalg.norm(coarse.nodes[ins] - ref, axis=1)
        assert dist.max() < 5e-3, (n, dist.max())          # footprint: width/2 and 2 mm of arc
        assert dist.min() < 2.5e-3
        # insertion nodes belong to the muscle
        mus_nodes = np.unique(coarse.tets[coarse.region_elements(n)])
        assert np.isin(ins, mus_nodes).all()
        org = coarse.node_sets[f"{n}_origin"]
        assert len(org) >= 4 and np.isin(org, mus_nodes).all()
        O = eg._to_orbit(d["origin"], "left")
        assert np.linalg.norm(coarse.nodes[org] - O, axis=1).max() < 3e-3
        assert len(coarse.surface_sets[f"{n}_origin"]) >= 2
        # origin face lies in the plane through the origin normal to the origin->pulley line
        t1 = paths[n].t1
        assert np.abs((coarse.nodes[org] - O) @ t1).max() < 1e-9


def test_fibres(coarse):
    f = coarse.fibres
    for n, d in eg.MUSCLES.items():
        e = coarse.region_elements(n)
        assert np.allclose(np.linalg.norm(f[e], axis=1), 1.0, atol=1e-12)
        O = eg._to_orbit(d["origin"], "left")
        I = eg._to_orbit(d["insertion"], "left")
        u = (I - O) / np.linalg.norm(I - O)
        c = np.abs(f[e] @ u)
        # LR bends ~35 deg at its pulley and wraps ~44 deg on the globe: 69 % (coarse) / 83 % (paper)
        # of its elements are within |cos| > 0.7 of the chord; MR, SR, IR >= 99 %
        assert np.mean(c > 0.7) > 0.65, (n, np.mean(c > 0.7))
        assert np.median(c) > 0.9 and c.min() > 0.4
    other = np.setdiff1d(np.arange(coarse.n_elements),
                         np.concatenate([coarse.region_elements(n) for n in eg.MUSCLES]))
    assert np.all(f[other] == 0)


def test_orbit_volume_and_sets(coarse):
    s = eg.summary(coarse)
    assert 25.0 <= s["orbit_volume_ml"] <= 35.0
    assert 20.0 <= s["tissue_volume_ml"] <= 30.0
    for n in ("LR", "MR", "SR", "IR"):
        assert 0.3 <= s["region_volume_ml"][n] <= 0.9
        assert 35.0 <= s["muscles"][n]["path_length_mm"] <= 55.0
        assert 8.0 <= s["muscles"][n]["mean_cross_section_mm2"] <= 18.0
    assert 0.8 <= s["region_volume_ml"]["globe_contact"] <= 2.0
    bnodes = np.unique(coarse.boundary_faces())
    for k in ("orbit_wall", "anterior", "globe_surface"):
        assert len(coarse.node_sets[k]) > 10 and np.isin(coarse.node_sets[k], bnodes).all()
        assert len(coarse.surface_sets[k]) > 10
    # conforming: every tet face is shared by at most two tets
    faces = np.sort(coarse.tets[:, [[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]]].reshape(-1, 3), axis=1)
    assert np.unique(faces, axis=0, return_counts=True)[1].max() == 2
    # the three boundary surface sets partition the boundary
    nb = len(coarse.boundary_faces())
    assert sum(len(coarse.surface_sets[k]) for k in ("orbit_wall", "anterior", "globe_surface")) == nb
    # anterior opening: the rim plane x = +11 mm and the cone (apex at the globe centre) that
    # closes it against the globe
    xa = coarse.nodes[coarse.node_sets["anterior"]]
    on_plane = np.abs(xa[:, 0] - 0.011) < 1e-12
    th = np.arctan2(7.5, 11.0)
    on_cone = np.abs(np.linalg.norm(xa[:, 1:], axis=1) * np.cos(th) - xa[:, 0] * np.sin(th)) < 1e-12
    assert np.all(on_plane | on_cone) and on_plane.sum() > 10 and on_cone.sum() > 10
    # left eye: the medial rectus lies toward the nose (negative y), the lateral at positive y
    cy = {n: coarse.nodes[coarse.tets[coarse.region_elements(n)]].mean(axis=(0, 1))[1] for n in ("MR", "LR")}
    assert cy["MR"] < -0.005 and cy["LR"] > 0.0


def test_mirror_right(coarse, coarse_right):
    L, Rm = coarse, coarse_right
    assert np.array_equal(Rm.nodes, L.nodes * np.array([1.0, -1.0, 1.0]))
    assert np.array_equal(Rm.regions, L.regions)
    assert np.array_equal(np.sort(Rm.tets, axis=1), np.sort(L.tets, axis=1))
    assert Rm.volumes().min() > 0
    assert np.array_equal(Rm.fibres, L.fibres * np.array([1.0, -1.0, 1.0]))
    for k in L.node_sets:
        assert np.array_equal(Rm.node_sets[k], L.node_sets[k])
    assert np.allclose(eg.summary(Rm)["region_volume_ml"]["MR"], eg.summary(L)["region_volume_ml"]["MR"])


def _assert_same(a, b):
    assert a.nodes.shape == b.nodes.shape
    assert np.abs(a.nodes - b.nodes).max() <= 1e-12
    assert np.array_equal(a.tets, b.tets)
    assert np.array_equal(a.regions, b.regions)
    assert a.region_names == b.region_names
    assert np.abs(a.fibres - b.fibres).max() <= 1e-12
    assert set(a.node_sets) == set(b.node_sets) and set(a.surface_sets) == set(b.surface_sets)
    for k in a.node_sets:
        assert np.array_equal(a.node_sets[k], b.node_sets[k]), k
    for k in a.surface_sets:
        assert np.array_equal(a.surface_sets[k], b.surface_sets[k]), k


def test_shipped_coarse_reproduced(coarse):
    shipped = eg.load("coarse")
    if not _same_gmsh(shipped):
        pytest.skip(f"shipped mesh made with gmsh {shipped.meta.get('gmsh')}, running {gmsh.__version__}")
    _assert_same(coarse, shipped)   # also the determinism check (shipped = another process's run)


def test_paper_preset(paper):
    assert 28000 <= paper.n_elements <= 34000
    assert paper.volumes().min() > 0
    q = paper.quality()
    assert q.min() > 0.1 and q.mean() > 0.65
    shipped = eg.load("paper")
    if _same_gmsh(shipped):
        _assert_same(paper, shipped)
    s = eg.summary(paper)
    assert 25.0 <= s["orbit_volume_ml"] <= 35.0


def test_npz_roundtrip_and_load(tmp_path, coarse):
    p = tmp_path / "m.npz"
    eg.save_npz(coarse, p)
    _assert_same(coarse, eg.load_npz(p))
    r = eg.load("coarse", eye="right")
    assert np.array_equal(r.nodes, eg.load("coarse").nodes * np.array([1.0, -1.0, 1.0]))
    assert r.volumes().min() > 0
    assert (eg.shipped_path("coarse").endswith(".npz"))
    import os
    for preset in ("coarse", "paper"):
        assert os.path.getsize(eg.shipped_path(preset)) < 1.5e6


def test_bad_arguments():
    with pytest.raises(ValueError, match="preset"):
        eg.generate("fine")
    with pytest.raises(ValueError, match="eye"):
        eg.generate("coarse", eye="middle")
    with pytest.raises(ValueError, match="unknown mesh parameter"):
        eg.generate("coarse", h_muscle=1.0)
    with pytest.raises(ValueError, match="unknown muscle"):
        eg.muscle_paths(muscles=["XX"])
    with pytest.raises(SystemExit):
        cli_main(["mesh", "--preset", "fine", "--out", "x.npz"])
    with pytest.raises(SystemExit, match=".npz or .vtu"):
        cli_main(["mesh", "--out", "x.txt"])


def test_muscle_table_not_fixed_to_four():
    paths = eg.muscle_paths(muscles=["LR", "SR", "MR"])
    assert list(paths) == ["LR", "SR", "MR"]
    p = eg.muscle_paths()["LR"]
    # path: origin -> pulley -> tangent point on the globe -> arc to the insertion
    assert abs(np.linalg.norm(p.T) - R) < 1e-15 and abs(np.linalg.norm(p.I) - R) < 1e-15
    assert abs((p.T - p.P) @ p.T) < 1e-15                     # tangent at T
    assert abs(p.length - (p.L1 + p.L2 + p.L3)) < 1e-15


def test_cli_writes_vtu(tmp_path, monkeypatch, coarse, capsys):
    import meshio
    monkeypatch.setattr(eg, "generate", lambda preset, eye="left": coarse)
    out = tmp_path / "eye.vtu"
    assert cli_main(["mesh", "--preset", "coarse", "--out", str(out)]) == 0
    txt = capsys.readouterr().out
    assert "radius ratio min" in txt and "globe_contact" in txt
    m = meshio.read(out)
    assert len(m.cells_dict["tetra"]) == coarse.n_elements
    assert np.array_equal(m.cell_data["region"][0], coarse.regions)
