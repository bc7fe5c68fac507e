"""The eye-orbit mesh (eye_orbit_core.eye_mesher, anatomy, mesh_io): geometry, sets, quality,
reproducibility.

Generation takes ~11 s (coarse) and ~18 s (paper) with gmsh 4.15.2 on an idle core (2-4x that on a
loaded machine); each mesh is generated once per module (fixtures). The shipped meshes in
eye_orbit_core/data/ are the reference; a regenerated mesh is compared with them only in what holds
across processors (docs/mesh.md "Reproducibility"), bit for bit only with another generation in
this session.
"""
import hashlib

import numpy as np
import pytest

gmsh = pytest.importorskip("gmsh")

from eye_orbit_core import anatomy, eye_mesher, mesh_io  # noqa: E402
from eye_orbit_core.cli import main as cli_main  # noqa: E402

R = 0.012
REGIONS = ["LR", "MR", "SR", "IR", "globe_contact", "intraconal_fat", "extraconal_fat"]


@pytest.fixture(scope="module")
def coarse():
    return eye_mesher.generate("coarse")


@pytest.fixture(scope="module")
def coarse_right():
    return eye_mesher.generate("coarse", eye="right")


@pytest.fixture(scope="module")
def paper():
    return eye_mesher.generate("paper")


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
    paths = anatomy.muscle_paths(eye="left")
    glob = set(coarse.node_sets["globe_surface"].tolist())
    for n, d in anatomy.MUSCLES.items():
        ins = coarse.node_sets[f"{n}_insertion"]
        assert len(ins) >= 4
        assert set(ins.tolist()) <= glob
        ref = anatomy.to_orbit(d["insertion"], "left")
        ref = R * ref / np.linalg.norm(ref)
        dist = np.linalg.norm(coarse.nodes[ins] - ref, axis=1)
        assert dist.max() < 5e-3, (n, dist.max())          # footprint: width/2 and 2 mm of arc
        assert dist.min() < 2.5e-3
        # insertion nodes belong to the muscle
        mus_nodes = np.unique(coarse.tets[coarse.region_elements(n)])
        assert np.isin(ins, mus_nodes).all()
        org = coarse.node_sets[f"{n}_origin"]
        assert len(org) >= 4 and np.isin(org, mus_nodes).all()
        O = anatomy.to_orbit(d["origin"], "left")
        assert np.linalg.norm(coarse.nodes[org] - O, axis=1).max() < 3e-3
        assert len(coarse.surface_sets[f"{n}_origin"]) >= 2
        # origin face lies in the plane through the origin normal to the origin->pulley line
        t1 = paths[n].t1
        assert np.abs((coarse.nodes[org] - O) @ t1).max() < 1e-9


def test_fibres(coarse):
    f = coarse.fibres
    for n, d in anatomy.MUSCLES.items():
        e = coarse.region_elements(n)
        assert np.allclose(np.linalg.norm(f[e], axis=1), 1.0, atol=1e-12)
        O = anatomy.to_orbit(d["origin"], "left")
        I = anatomy.to_orbit(d["insertion"], "left")
        u = (I - O) / np.linalg.norm(I - O)
        c = np.abs(f[e] @ u)
        # LR bends ~35 deg at its pulley and wraps ~44 deg on the globe: 69 % (coarse) / 83 % (paper)
        # of its elements are within |cos| > 0.7 of the chord; MR, SR, IR >= 99 %
        assert np.mean(c > 0.7) > 0.65, (n, np.mean(c > 0.7))
        assert np.median(c) > 0.9 and c.min() > 0.4
    other = np.setdiff1d(np.arange(coarse.n_elements),
                         np.concatenate([coarse.region_elements(n) for n in anatomy.MUSCLES]))
    assert np.all(f[other] == 0)


def test_orbit_volume_and_sets(coarse):
    s = mesh_io.summary(coarse)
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
    assert np.allclose(mesh_io.summary(Rm)["region_volume_ml"]["MR"], mesh_io.summary(L)["region_volume_ml"]["MR"])


def _assert_same(a, b):
    """Bit-identical meshes: what the model hash, the rest cache and reduced models see."""
    assert np.array_equal(a.nodes, b.nodes)
    assert np.array_equal(a.tets, b.tets)
    assert np.array_equal(a.regions, b.regions)
    assert a.region_names == b.region_names
    assert np.array_equal(a.fibres, b.fibres)
    assert set(a.node_sets) == set(b.node_sets) and set(a.surface_sets) == set(b.surface_sets)
    for k in a.node_sets:
        assert np.array_equal(a.node_sets[k], b.node_sets[k]), k
    for k in a.surface_sets:
        assert np.array_equal(a.surface_sets[k], b.surface_sets[k]), k


def test_generation_is_deterministic(coarse, coarse_right):
    """Two generations in one session (the right eye is a full generation, then mirrored) give the
    same arrays bit for bit: on one machine the mesh, and so the model hash, is reproducible."""
    _assert_same(mesh_io.mirror(coarse_right), coarse)


# A regenerated mesh against the shipped one, in what holds across processors. gmsh/OpenCASCADE
# floating point differs between CPUs (the shipped meshes were made on an AMD EPYC; on an Intel
# Xeon, coarse gives 1606 nodes / 8090 tets for 1603 / 8070, paper 6368 / 32484 for 6369 / 32485),
# so a few Delaunay insertions and optimisation moves differ; the CAD does not.
COUNT_RTOL = 0.01        # nodes and tets: seen <= 0.25 %; a 5 % change of an element size is ~15 %
REGION_COUNT_RTOL = 0.02  # tets per region: seen <= 0.9 % (6 of the 669 coarse LR tets)
VOLUME_RTOL = 1e-3       # total and CAD-bounded regions (muscles, globe_contact): seen <= 1e-6; a
                         # 1 % change of a thickness, width or the orbit scale is >= 1e-2
FAT_VOLUME_RTOL = 0.01   # intra/extraconal fat, split by element centroid: one coarse intraconal
                         # tet is 0.25 % of the region (seen <= 1e-6: no tet changed side)
QUALITY_MEAN_ATOL = 0.01  # mean radius ratio: seen <= 2e-4
MIN_RADIUS_RATIO = {"coarse": 0.05, "paper": 0.1}   # shipped: 0.055 / 0.158


def _assert_like_shipped(mesh, preset):
    shipped = mesh_io.load(preset)
    assert mesh.region_names == shipped.region_names
    assert set(mesh.node_sets) == set(shipped.node_sets)
    assert set(mesh.surface_sets) == set(shipped.surface_sets)
    assert mesh.n_nodes == pytest.approx(shipped.n_nodes, rel=COUNT_RTOL)
    assert mesh.n_elements == pytest.approx(shipped.n_elements, rel=COUNT_RTOL)
    V, V0 = mesh.volumes(), shipped.volumes()
    assert V.sum() == pytest.approx(V0.sum(), rel=VOLUME_RTOL)
    for name in shipped.region_names:
        e, e0 = mesh.region_elements(name), shipped.region_elements(name)
        assert len(e) == pytest.approx(len(e0), rel=REGION_COUNT_RTOL), name
        rtol = FAT_VOLUME_RTOL if name.endswith("_fat") else VOLUME_RTOL
        assert V[e].sum() == pytest.approx(V0[e0].sum(), rel=rtol), name
    q, q0 = mesh.quality(), shipped.quality()
    assert q.min() > MIN_RADIUS_RATIO[preset]
    assert q.mean() == pytest.approx(q0.mean(), abs=QUALITY_MEAN_ATOL)


def test_regenerated_coarse_like_shipped(coarse):
    _assert_like_shipped(coarse, "coarse")


@pytest.mark.slow
def test_paper_preset(paper):
    assert 28000 <= paper.n_elements <= 34000
    assert paper.volumes().min() > 0
    assert paper.quality().mean() > 0.65
    _assert_like_shipped(paper, "paper")
    s = mesh_io.summary(paper)
    assert 25.0 <= s["orbit_volume_ml"] <= 35.0


# sha256 of nodes and tets (float64 / int64 bytes, as Simulation hashes them) of the shipped meshes:
# caches, model hashes and reduced models are keyed by these arrays, so replacing a shipped mesh
# must be a deliberate change of this table.
SHIPPED_DIGESTS = {"coarse": "99b1bce4b439eb65", "paper": "2ea570ec9975b83a"}


@pytest.mark.parametrize("preset", sorted(SHIPPED_DIGESTS))
def test_shipped_meshes_unchanged(preset):
    m = mesh_io.load(preset)
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(m.nodes).tobytes())
    h.update(np.ascontiguousarray(m.tets).tobytes())
    assert h.hexdigest()[:16] == SHIPPED_DIGESTS[preset]
    assert m.meta["preset"] == preset and m.meta["eye"] == "left"


def test_every_preset_ships():
    assert set(mesh_io.SHIPPED) == set(eye_mesher.PRESETS)
    for preset in mesh_io.SHIPPED:
        f = mesh_io.shipped(preset)
        assert f.is_file() and f.name == f"eye_{preset}.npz"
        assert len(f.read_bytes()) < 1.5e6


def test_npz_roundtrip_and_load(tmp_path, coarse):
    p = tmp_path / "m.npz"
    mesh_io.save_npz(coarse, p)
    back = mesh_io.load_npz(p)
    _assert_same(coarse, back)
    assert back.meta["preset"] == "coarse" and back.meta["gmsh"] == gmsh.__version__
    r = mesh_io.load("coarse", eye="right")
    assert np.array_equal(r.nodes, mesh_io.load("coarse").nodes * np.array([1.0, -1.0, 1.0]))
    assert r.volumes().min() > 0 and r.meta["eye"] == "right"


def test_bad_arguments():
    with pytest.raises(ValueError, match="preset"):
        eye_mesher.generate("fine")
    with pytest.raises(ValueError, match="eye"):
        eye_mesher.generate("coarse", eye="middle")
    with pytest.raises(ValueError, match="unknown mesh parameter 'h_muscle'"):
        eye_mesher.generate("coarse", h_muscle=1.0)
    with pytest.raises(ValueError, match="h_fat_mm must be > 0"):
        eye_mesher.generate("coarse", h_fat_mm=0.0)
    with pytest.raises(ValueError, match="unknown anatomy parameter 'h_fat_mm'"):
        anatomy.muscle_paths(h_fat_mm=3.0)
    with pytest.raises(ValueError, match="globe_radius_mm must be > 0"):
        anatomy.muscle_paths(globe_radius_mm=-1.0)
    with pytest.raises(ValueError, match="unknown preset 'fine'"):
        mesh_io.load("fine")
    with pytest.raises(ValueError, match="eye must be"):
        mesh_io.load("coarse", eye="middle")
    with pytest.raises(ValueError, match="unknown muscle"):
        anatomy.muscle_paths(muscles=["XX"])
    with pytest.raises(SystemExit):
        cli_main(["mesh", "--preset", "fine", "--out", "x.npz"])
    with pytest.raises(SystemExit, match=".npz or .vtu"):
        cli_main(["mesh", "--out", "x.txt"])


def test_muscle_table_not_fixed_to_four():
    paths = anatomy.muscle_paths(muscles=["LR", "SR", "MR"])
    assert list(paths) == ["LR", "SR", "MR"]
    p = anatomy.muscle_paths()["LR"]
    # path: origin -> pulley -> tangent point on the globe -> arc to the insertion
    assert abs(np.linalg.norm(p.T) - R) < 1e-15 and abs(np.linalg.norm(p.I) - R) < 1e-15
    assert abs((p.T - p.P) @ p.T) < 1e-15                     # tangent at T
    assert abs(p.length - (p.L1 + p.L2 + p.L3)) < 1e-15


def test_cli_writes_vtu(tmp_path, monkeypatch, coarse, capsys):
    import meshio
    monkeypatch.setattr(eye_mesher, "generate", lambda preset, eye="left": coarse)
    out = tmp_path / "eye.vtu"
    assert cli_main(["mesh", "--preset", "coarse", "--out", str(out)]) == 0
    txt = capsys.readouterr().out
    assert "radius ratio min" in txt and "globe_contact" in txt
    m = meshio.read(out)
    assert len(m.cells_dict["tetra"]) == coarse.n_elements
    assert np.array_equal(m.cell_data["region"][0], coarse.regions)
