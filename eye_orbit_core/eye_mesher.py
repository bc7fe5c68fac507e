"""Deterministic gmsh (OpenCASCADE) construction of the eye-orbit finite-element mesh from the
anatomy in eye_orbit_core.anatomy.

What is meshed (the globe itself is a rigid body and is NOT meshed):
  * rectus muscles (one region per muscle of anatomy.MUSCLES, in table order), bands of width x
    thickness following origin -> pulley -> tangent to the globe -> arc of contact -> insertion;
  * "globe_contact": a thin low-stiffness shell on the globe surface inside the orbit (between globe
    and fat, and between globe and muscle along the arc of contact); muscles reach through it to the
    globe only in their insertion footprint;
  * orbital fat, split into "intraconal_fat" (inside the cone spanned by the rectus muscle centre
    lines) and "extraconal_fat" (outside it), filling a pear-shaped orbit.

Node and surface sets: globe_surface, orbit_wall, anterior, <muscle>_origin, <muscle>_insertion.
The CAD model is built in millimetres; generate() returns a Mesh in metres. Files, the shipped
meshes and summaries: eye_orbit_core.mesh_io.
"""
import math
import time

import numpy as np

from . import anatomy
from .anatomy import MUSCLES, anterior_cone_sin_cos, unit
from .mesh import Mesh, TET_FACES
from .mesh_io import mirror

REGION_ORDER_TAIL = ["globe_contact", "intraconal_fat", "extraconal_fat"]

# How finely and by which gmsh algorithms the anatomy is meshed.
DEFAULTS = {
    "h_muscle_mm": 1.0,
    "h_contact_mm": 1.0,
    "h_fat_mm": 3.0,
    "h_insertion_mm": 1.0,            # element size around the insertion footprints
    "h_grade_mm": 8.0,                # distance over which the size grows from fine to h_fat
    "arc_step_deg": 7.5,              # band sections along the arc of contact (its faceting)
    "optimize_netgen": True,
    "seed": 1,
    "extra_optimize": (),             # extra gmsh optimize passes after generate(3)
    "algorithm_2d": 1,                # MeshAdapt: robust on the thin ruled faces
}

# Mesh resolutions; the anatomy is the same for all. Their meshes ship (eye_orbit_core.mesh_io).
PRESETS = {
    "coarse": {"h_muscle_mm": 3.5, "h_contact_mm": 4.0, "h_fat_mm": 10.0, "h_grade_mm": 5.0,
               "h_insertion_mm": 2.5, "arc_step_deg": 15.0},
    "paper": {"h_muscle_mm": 1.35, "h_contact_mm": 1.5, "h_fat_mm": 7.0, "h_grade_mm": 6.0,
              "h_insertion_mm": 1.2, "arc_step_deg": 7.5},
}


def _params(preset, overrides):
    """Meshing DEFAULTS, the preset and the overrides, merged with the anatomy's parameters."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; known: {', '.join(sorted(PRESETS))}")
    for k in overrides:
        if k not in DEFAULTS and k not in anatomy.DEFAULTS:
            known = sorted(set(DEFAULTS) | set(anatomy.DEFAULTS))
            raise ValueError(f"unknown mesh parameter {k!r}; known: {', '.join(known)}")
    p = dict(DEFAULTS)
    p.update(PRESETS[preset])
    p.update({k: v for k, v in overrides.items() if k in DEFAULTS})
    p.update(anatomy.parameters(**{k: v for k, v in overrides.items() if k in anatomy.DEFAULTS}))
    for key in ("h_muscle_mm", "h_contact_mm", "h_fat_mm"):
        if not float(p[key]) > 0:
            raise ValueError(f"{key} must be > 0, got {p[key]}")
    return p


# ----------------------------------------------------------------------------------------------
# CAD construction (mm)

def _rect_wire(occ, c, w, n, half_w, a_in, a_out):
    corners = [c - half_w * w + a_in * n, c + half_w * w + a_in * n,
               c + half_w * w + a_out * n, c - half_w * w + a_out * n]
    pts = [occ.addPoint(*q) for q in corners]
    lines = [occ.addLine(pts[k], pts[(k + 1) % 4]) for k in range(4)]
    return occ.addWire(lines)


def _muscle_solid(occ, path, W, th, R, tc, depth, taper, arc_step_deg):
    """Band solid of one muscle (mm): ruled loft of rectangular sections at the origin, the pulley
    (mitre plane), the tangent point and along the arc of contact (with the inner side deepened
    into the globe). Returns the volume tag."""
    a_out = 0.5 * th
    h_in = math.sqrt((R - depth) ** 2 - (0.5 * W) ** 2)     # inner face distance from the centre
    a_in_full = -(path.r - h_in)
    if a_in_full > -0.5 * th:
        raise ValueError("inner_corner_depth_mm too small for this band")
    m = path.m
    # section at the origin: perpendicular to t1, width direction = muscle plane normal projected
    wO = unit(m - (m @ path.t1) * path.t1)
    n2 = unit(path.T)                                   # outward normal of the P->T segment
    nO = np.cross(path.t1, wO)
    if nO @ n2 < 0:
        nO = -nO
    wire_O = _rect_wire(occ, path.O, wO, nO, 0.5 * taper * W, -0.5 * th, a_out)
    # mitre section at the pulley
    b = unit(path.t1 + path.t2)
    nP = unit(n2 - (n2 @ b) * b)
    wP = unit(m - (m @ b) * b - (m @ nP) * nP)
    scale = 1.0 / max(0.5, math.sqrt(0.5 * (1.0 + float(path.t1 @ path.t2))))
    # at the pulley the section is the plain band, unless its inner face would pass within 1 mm
    # of the contact shell: then it is deepened already there (lift-off on the origin segment)
    gap_P = math.hypot(path.r - 0.5 * th, path.L2) - (R + tc)
    a_in_P = -0.5 * th if gap_P >= 1.0 else a_in_full
    wires = [wire_O, _rect_wire(occ, path.P, wP, nP, 0.5 * W, a_in_P * scale, a_out * scale)]
    # P -> T -> arc -> I: constant section, width along m, thickness along the outward normal
    n_arc = max(2, int(math.ceil(math.degrees(path.phi_I - path.beta) / arc_step_deg)))
    for phi in np.linspace(path.beta, path.phi_I, n_arc + 1):
        c = path.at_angle(phi)
        wires.append(_rect_wire(occ, c, m, unit(c), 0.5 * W, a_in_full, a_out))
    # one ruled loft (planar / ruled facets between sections): robust, no self-intersection at
    # the pulley bend; the arc facets deviate from the circle by < 0.05 mm at 7.5 deg steps
    out = occ.addThruSections(wires, makeSolid=True, makeRuled=True)
    if len(out) != 1:
        raise RuntimeError(f"muscle band loft gave {len(out)} solids")
    return out[0][1]


def _foot_cutter(occ, path, R, length):
    """Box = half-space beyond the plane through the globe centre normal to the arc tangent at
    the start of the insertion footprint (limited to the neighbourhood of the insertion)."""
    phi_F = path.phi_I - length / R
    if phi_F <= path.beta:
        raise ValueError("insertion_length_mm is longer than the arc of contact")
    t = path.tangent_at_angle(phi_F)
    u = unit(path.at_angle(phi_F))
    m = path.m
    box = occ.addBox(0.0, 0.0, -15.0, 20.0, 25.0, 30.0)   # local (t, u, m) coordinates
    A = np.column_stack([t, u, m])
    occ.affineTransform([(3, box)], list(np.column_stack([A, np.zeros(3)]).ravel()) + [0, 0, 0, 1])
    return box


def _build_cad(gmsh, p, paths_mm):
    occ = gmsh.model.occ
    R = p["globe_radius_mm"]
    tc = p["contact_thickness_mm"]
    # orbit: loft of ellipses
    secs = np.asarray(p["orbit_sections_mm"], float)
    wires = []
    for x, a, b, cy, cz in secs:
        a, b = a * p["orbit_scale"], b * p["orbit_scale"]
        if b >= a:
            e = occ.addEllipse(x, cy, cz, b, a, zAxis=[1, 0, 0], xAxis=[0, 0, 1])
        else:
            e = occ.addEllipse(x, cy, cz, a, b, zAxis=[1, 0, 0], xAxis=[0, 1, 0])
        wires.append(occ.addWire([e]))
    orbit = occ.addThruSections(wires, makeSolid=True, makeRuled=False)[0][1]
    # anterior opening: the rim plane, and near the globe a cone with its apex at the globe
    # centre (it meets the globe and the contact shell at right angles: no thin wedges there)
    x_rim = float(secs[0, 0])
    cone = occ.addCone(0, 0, 0, x_rim + 1.0, 0, 0, 0.0, p["anterior_cone_radius_mm"] * (x_rim + 1.0) / x_rim)
    cut, _ = occ.cut([(3, orbit)], [(3, cone)])
    orbit = cut[0][1]

    def sphere(r):
        s = occ.addSphere(0, 0, 0, r)
        # poles on the x axis (anterior pole outside the orbit), seam in the gap between the
        # lateral and inferior muscles (lower-lateral for the left eye)
        occ.rotate([(3, s)], 0, 0, 0, 0, 1, 0, math.pi / 2)
        occ.rotate([(3, s)], 0, 0, 0, 1, 0, 0, math.pi / 4)
        return s

    globe = sphere(R)
    shell = sphere(R + tc)
    bands, feet = [], []
    for n in p["muscles"]:
        band = _muscle_solid(occ, paths_mm[n], p["width"][n], p["thickness"][n], R, tc,
                             p["inner_corner_depth_mm"], p["origin_width_fraction"], p["arc_step_deg"])
        cut = _foot_cutter(occ, paths_mm[n], R, p["insertion_length_mm"])
        band_copy = occ.copy([(3, band)])
        foot, _ = occ.intersect(band_copy, [(3, cut)])
        bands.append(band)
        feet.append([d for d in foot])
    occ.synchronize()
    # region solids, built explicitly so that no face separates two pieces of one region
    muscles = []
    for band, foot in zip(bands, feet):
        outer, _ = occ.cut([(3, band)], [(3, shell)], removeObject=False, removeTool=False)
        foot_out, _ = occ.cut(foot, [(3, globe)], removeObject=True, removeTool=False)
        mus, _ = occ.fuse(outer, foot_out)
        mus, _ = occ.intersect(mus, [(3, orbit)], removeObject=True, removeTool=False)
        muscles.append(mus)
    contact, _ = occ.intersect([(3, shell)], [(3, orbit)], removeObject=False, removeTool=False)
    contact, _ = occ.cut(contact, [(3, globe)], removeObject=True, removeTool=False)
    contact, _ = occ.cut(contact, [d for ms in muscles for d in ms], removeObject=True, removeTool=False)
    fat, _ = occ.cut([(3, orbit)], [(3, shell)] + [(3, b) for b in bands], removeObject=True, removeTool=False)
    occ.remove([(3, globe), (3, shell)] + [(3, b) for b in bands], recursive=True)
    occ.synchronize()
    groups = [("muscle", n, ms) for n, ms in zip(p["muscles"], muscles)]
    groups += [("contact", "globe_contact", contact), ("fat", "fat", fat)]
    allv = [d for _, _, g in groups for d in g]
    out, omap = occ.fragment(allv, [])
    occ.synchronize()
    # map each input volume to its fragments
    k = 0
    vols = {}
    for kind, name, g in groups:
        tags = []
        for _ in g:
            tags += [t for dim, t in omap[k] if dim == 3]
            k += 1
        vols[name] = sorted(set(tags))
    # drop everything not referenced (leftover construction entities)
    keep = {t for ts in vols.values() for t in ts}
    extra = [(3, t) for dim, t in gmsh.model.getEntities(3) if t not in keep]
    if extra:
        occ.remove(extra, recursive=True)
        occ.synchronize()
    return vols


def _set_mesh_options(gmsh, p):
    opt = gmsh.option.setNumber
    opt("General.Terminal", 0)
    opt("General.Verbosity", 0)
    opt("General.NumThreads", 1)
    opt("Mesh.MaxNumThreads1D", 1)
    opt("Mesh.MaxNumThreads2D", 1)
    opt("Mesh.MaxNumThreads3D", 1)
    opt("Mesh.RandomSeed", int(p["seed"]))
    opt("Mesh.Algorithm", int(p["algorithm_2d"]))
    opt("Mesh.Algorithm3D", 1)      # Delaunay (3D)
    opt("Mesh.Optimize", 1)
    opt("Mesh.OptimizeNetgen", 1 if p["optimize_netgen"] else 0)
    opt("Mesh.OptimizeThreshold", 0.3)
    opt("Mesh.ElementOrder", 1)
    opt("Mesh.MeshSizeFromPoints", 0)
    opt("Mesh.MeshSizeFromCurvature", 0)
    opt("Mesh.MeshSizeExtendFromBoundary", 0)
    opt("Mesh.MeshSizeMax", float(p["h_fat_mm"]))
    opt("Mesh.MeshSizeMin", 0.2 * min(p["h_muscle_mm"], p["h_contact_mm"]))
    opt("Geometry.OCCParallel", 0)


def _size_field(gmsh, p, vols, muscle_names, paths_mm):
    f = gmsh.model.mesh.field
    mus_vols = [t for n in muscle_names for t in vols[n]]
    fields = []
    c1 = f.add("Constant")
    f.setNumbers(c1, "VolumesList", mus_vols)
    f.setNumber(c1, "VIn", p["h_muscle_mm"])
    f.setNumber(c1, "VOut", 1e22)
    f.setNumber(c1, "IncludeBoundary", 1)
    fields.append(c1)
    c2 = f.add("Constant")
    f.setNumbers(c2, "VolumesList", vols["globe_contact"])
    f.setNumber(c2, "VIn", p["h_contact_mm"])
    f.setNumber(c2, "VOut", 1e22)
    f.setNumber(c2, "IncludeBoundary", 1)
    fields.append(c2)
    surfs = sorted({t for v in mus_vols + vols["globe_contact"]
                    for _, t in gmsh.model.getBoundary([(3, v)], oriented=False)})
    d = f.add("Distance")
    f.setNumbers(d, "SurfacesList", surfs)
    f.setNumber(d, "Sampling", 40)
    th = f.add("Threshold")
    f.setNumber(th, "InField", d)
    f.setNumber(th, "SizeMin", max(p["h_muscle_mm"], p["h_contact_mm"]))
    f.setNumber(th, "SizeMax", p["h_fat_mm"])
    f.setNumber(th, "DistMin", 0.0)
    f.setNumber(th, "DistMax", p["h_grade_mm"])
    fields.append(th)
    # finer elements around the insertion footprints (short, thin features)
    R, tc = p["globe_radius_mm"], p["contact_thickness_mm"]
    for n in muscle_names:
        pa = paths_mm[n]
        c = unit(pa.at_angle(pa.phi_I - 0.5 * p["insertion_length_mm"] / R)) * (R + 0.5 * tc)
        ball = f.add("Ball")
        f.setNumber(ball, "XCenter", float(c[0]))
        f.setNumber(ball, "YCenter", float(c[1]))
        f.setNumber(ball, "ZCenter", float(c[2]))
        f.setNumber(ball, "Radius", 0.5 * p["width"][n] + 0.5)
        f.setNumber(ball, "Thickness", 2.0)
        f.setNumber(ball, "VIn", p["h_insertion_mm"])
        f.setNumber(ball, "VOut", 1e22)
        fields.append(ball)
    mn = f.add("Min")
    f.setNumbers(mn, "FieldsList", fields)
    f.setAsBackgroundMesh(mn)


def _inside_polygon(pt, poly):
    """Even-odd test of 2-D points (n, 2) against a polygon (k, 2)."""
    x, y = pt[:, 0], pt[:, 1]
    inside = np.zeros(len(pt), dtype=bool)
    k = len(poly)
    for i in range(k):
        x1, y1 = poly[i]
        x2, y2 = poly[(i + 1) % k]
        crosses = ((y1 > y) != (y2 > y))
        with np.errstate(divide="ignore", invalid="ignore"):
            xint = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
        inside ^= crosses & (x < xint)
    return inside


def _cone_mask(points, cone_paths):
    """True for points inside the muscle cone: at each x the cross-section is the polygon through
    the cone muscles' centre lines (origin lines extended backwards to the rearmost origin)."""
    if len(cone_paths) < 3:
        return np.zeros(len(points), dtype=bool)
    x0 = min(pa.O[0] for pa in cone_paths)
    x1 = min(pa.I[0] for pa in cone_paths)
    xs = np.linspace(x0, x1, 200)
    secs = []
    for pa in cone_paths:
        pl = pa.polyline(40)
        # extend the first segment backwards
        back = pa.O - pa.t1 * (pa.O[0] - x0 + 1.0) / max(pa.t1[0], 1e-6)
        pl = np.vstack([back, pl])
        order = np.argsort(pl[:, 0], kind="stable")
        pl = pl[order]
        secs.append(np.column_stack([np.interp(xs, pl[:, 0], pl[:, 1]), np.interp(xs, pl[:, 0], pl[:, 2])]))
    secs = np.stack(secs, axis=1)                       # (nx, k, 2)
    c = secs.mean(axis=1)
    ang = np.arctan2(secs[..., 1] - c[:, None, 1], secs[..., 0] - c[:, None, 0])
    inside = np.zeros(len(points), dtype=bool)
    ix = np.clip(np.round((points[:, 0] - x0) / (x1 - x0) * (len(xs) - 1)).astype(int), 0, len(xs) - 1)
    valid = (points[:, 0] >= x0) & (points[:, 0] <= x1)
    for i in np.unique(ix[valid]):
        sel = valid & (ix == i)
        poly = secs[i][np.argsort(ang[i], kind="stable")]
        inside[sel] = _inside_polygon(points[sel][:, 1:], poly)
    return inside


def _extract(gmsh, p, vols, paths_mm):
    node_tags, coords, _ = gmsh.model.mesh.getNodes()
    coords = coords.reshape(-1, 3)
    tets_l, regs_l = [], []
    names = list(p["muscles"]) + ["globe_contact", "fat"]
    for rid, name in enumerate(names):
        for v in vols[name]:
            types, _, enodes = gmsh.model.mesh.getElements(3, v)
            for ty, en in zip(types, enodes):
                if ty != 4:
                    raise RuntimeError(f"unexpected element type {ty} in volume {v}")
                t = en.reshape(-1, 4)
                tets_l.append(t)
                regs_l.append(np.full(len(t), rid))
    tets_tags = np.concatenate(tets_l)
    regs = np.concatenate(regs_l)
    used = np.unique(tets_tags)
    lookup = {int(t): i for i, t in enumerate(node_tags)}
    idx_of_tag = np.array([lookup[int(t)] for t in used])
    nodes = coords[idx_of_tag]
    remap = np.full(int(node_tags.max()) + 1, -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    tets = remap[tets_tags]
    # orientation
    pp = nodes[tets]
    vol = np.einsum("ij,ij->i", pp[:, 1] - pp[:, 0], np.cross(pp[:, 2] - pp[:, 0], pp[:, 3] - pp[:, 0]))
    flip = vol < 0
    tets[flip] = tets[flip][:, [0, 2, 1, 3]]
    # fat split by the muscle cone (element centroids)
    fat_id = len(names) - 1
    cent = nodes[tets].mean(axis=1)
    cone = [paths_mm[n] for n in p["muscles"] if MUSCLES[n]["cone"]]
    inside = _cone_mask(cent, cone)
    final_names = list(p["muscles"]) + REGION_ORDER_TAIL
    regions = regs.copy()
    regions[(regs == fat_id) & inside] = len(p["muscles"]) + 1
    regions[(regs == fat_id) & ~inside] = len(p["muscles"]) + 2
    region_names = {n: i for i, n in enumerate(final_names)}
    # fibres
    fibres = np.zeros((len(tets), 3))
    for n in p["muscles"]:
        sel = regions == region_names[n]
        fibres[sel] = paths_mm[n].tangents(cent[sel])
    return nodes, tets, regions, region_names, fibres


def _sets(mesh, p, paths_mm):
    """Node and surface sets from the geometry (mm coordinates)."""
    R = p["globe_radius_mm"]
    x = mesh.nodes
    tol = 1e-6  # mm; CAD surfaces are exact, nodes lie on them to ~1e-12 mm
    x_rim = float(np.asarray(p["orbit_sections_mm"], float)[0, 0])
    bf = mesh.boundary_faces()
    r = np.linalg.norm(x, axis=1)
    on_globe = np.abs(r - R) < tol
    sin_c, cos_c = anterior_cone_sin_cos(p)
    rho = np.linalg.norm(x[:, 1:], axis=1)
    on_cone = np.abs(rho * cos_c - x[:, 0] * sin_c) < tol
    fc = x[bf].mean(axis=1)
    f_ant = (np.abs(fc[:, 0] - x_rim) < tol) | on_cone[bf].all(axis=1)
    f_globe = on_globe[bf].all(axis=1) & ~f_ant
    f_wall = ~f_ant & ~f_globe
    mesh.surface_sets["globe_surface"] = bf[f_globe]
    mesh.surface_sets["anterior"] = bf[f_ant]
    mesh.surface_sets["orbit_wall"] = bf[f_wall]
    mesh.node_sets["globe_surface"] = np.unique(bf[f_globe])
    mesh.node_sets["anterior"] = np.unique(bf[f_ant])
    mesh.node_sets["orbit_wall"] = np.unique(bf[f_wall])
    # all tet faces, oriented outward of their tet
    faces = mesh.tets[:, TET_FACES].reshape(-1, 3)
    owner = np.repeat(np.arange(mesh.n_elements), 4)
    for n in p["muscles"]:
        pa = paths_mm[n]
        rid = mesh.region_names[n]
        mine = mesh.regions[owner] == rid
        # origin end face: plane through O normal to t1
        dist = np.abs((x - pa.O) @ pa.t1)
        on = (dist < tol)[faces].all(axis=1) & mine
        mesh.surface_sets[f"{n}_origin"] = faces[on]
        mesh.node_sets[f"{n}_origin"] = np.unique(faces[on])
        mus_nodes = np.unique(mesh.tets[mesh.regions == rid])
        ins = mus_nodes[on_globe[mus_nodes]]
        mesh.node_sets[f"{n}_insertion"] = ins
        fin = f_globe & np.isin(bf, ins).all(axis=1)
        mesh.surface_sets[f"{n}_insertion"] = bf[fin]
    return mesh


def generate(preset="coarse", eye="left", **overrides):
    """Generate the eye-orbit mesh. preset: 'coarse' (~8k tets, tests) or 'paper' (~32k tets).
    eye: 'left' (default) or 'right' (exact mirror y -> -y). overrides: see DEFAULTS here and in
    anatomy.DEFAULTS.
    Returns an eye_orbit_core.mesh.Mesh in metres."""
    if eye not in ("left", "right"):
        raise ValueError(f"eye must be 'left' or 'right', got {eye!r}")
    import gmsh
    p = _params(preset, overrides)
    t0 = time.perf_counter()
    paths_mm = anatomy.paths(p, "left", centreline=True, scale=1.0)
    own = not gmsh.isInitialized()
    if own:
        gmsh.initialize(readConfigFiles=False, interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("eye_orbit")
        _set_mesh_options(gmsh, p)
        vols = _build_cad(gmsh, p, paths_mm)
        _size_field(gmsh, p, vols, p["muscles"], paths_mm)
        gmsh.model.mesh.generate(3)
        for method in p["extra_optimize"]:
            gmsh.model.mesh.optimize(method)
        nodes, tets, regions, region_names, fibres = _extract(gmsh, p, vols, paths_mm)
        gmsh_version = gmsh.__version__
    finally:
        try:
            gmsh.model.remove()
        finally:
            if own:
                gmsh.finalize()
    mesh = Mesh(nodes, tets, regions, region_names, fibres)
    _sets(mesh, p, paths_mm)
    mesh.nodes *= 1e-3
    if eye == "right":
        mesh = mirror(mesh)
    mesh.check()
    mesh.meta = {"preset": preset, "eye": eye, "gmsh": gmsh_version,
                 "overrides": {k: v for k, v in overrides.items()},
                 "generation_time_s": time.perf_counter() - t0}
    return mesh


