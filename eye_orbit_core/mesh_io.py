"""The eye-orbit mesh as data: the shipped meshes, npz and VTU files, the right-eye mirror image,
and a summary of counts, quality and volumes.

The shipped meshes (eye_orbit_core/data/eye_<preset>.npz, left eye) are the reference that models,
caches, hashes and reduced models use; regenerating them with eye_orbit_core.eye_mesher gives the
same mesh only on the same kind of processor (docs/mesh.md "Reproducibility").
"""
import json
import math
from importlib import resources

import numpy as np

from . import anatomy
from .mesh import Mesh

# The presets whose meshes ship (eye_mesher.PRESETS; test_eye_mesh checks they agree).
SHIPPED = ("coarse", "paper")


def shipped(preset):
    """The shipped npz of a preset, as an importlib.resources Traversable (found the same way in
    a source tree, a pip install and a colcon install)."""
    if preset not in SHIPPED:
        raise ValueError(f"unknown preset {preset!r}; known: {', '.join(sorted(SHIPPED))}")
    return resources.files("eye_orbit_core") / "data" / f"eye_{preset}.npz"


def load(preset="coarse", eye="left"):
    """The shipped mesh of a preset (left eye; eye='right' mirrors it)."""
    if eye not in ("left", "right"):
        raise ValueError(f"eye must be 'left' or 'right', got {eye!r}")
    with resources.as_file(shipped(preset)) as path:
        mesh = load_npz(path)
    if eye == "right":
        meta = dict(mesh.meta, eye="right")
        mesh = mirror(mesh)
        mesh.meta = meta
    return mesh


def save_npz(mesh, path):
    """Compressed npz: nodes, tets (int32), regions (int16), region names, fibres, sets, meta."""
    arrays = {"nodes": mesh.nodes, "tets": mesh.tets.astype(np.int32),
              "regions": mesh.regions.astype(np.int16), "fibres": mesh.fibres,
              "region_names": np.array(json.dumps(mesh.region_names)),
              "meta": np.array(json.dumps(getattr(mesh, "meta", {}) or {}, default=str))}
    for k, v in mesh.node_sets.items():
        arrays["nodeset__" + k] = v.astype(np.int32)
    for k, v in mesh.surface_sets.items():
        arrays["surfset__" + k] = v.astype(np.int32)
    np.savez_compressed(path, **arrays)


def load_npz(path):
    """A mesh written by save_npz, with its meta (preset, eye, gmsh version, ...) as mesh.meta."""
    with np.load(path, allow_pickle=False) as z:
        ns = {k[len("nodeset__"):]: z[k] for k in z.files if k.startswith("nodeset__")}
        ss = {k[len("surfset__"):]: z[k] for k in z.files if k.startswith("surfset__")}
        mesh = Mesh(z["nodes"], z["tets"], z["regions"], json.loads(str(z["region_names"])),
                    z["fibres"], ns, ss)
        mesh.meta = json.loads(str(z["meta"])) if "meta" in z.files else {}
    return mesh


def write_vtu(mesh, path):
    """VTU for ParaView (meshio), with cell data region, fibre and radius_ratio."""
    import meshio
    m = meshio.Mesh(mesh.nodes, [("tetra", mesh.tets)],
                    cell_data={"region": [mesh.regions.astype(np.int32)], "fibre": [mesh.fibres],
                               "radius_ratio": [mesh.quality()]})
    m.write(path)


def mirror(mesh):
    """Mirror y -> -y (left <-> right eye); keeps positive orientation and outward faces."""
    nodes = mesh.nodes * np.array([1.0, -1.0, 1.0])
    tets = mesh.tets[:, [0, 2, 1, 3]]
    fib = mesh.fibres * np.array([1.0, -1.0, 1.0])
    return Mesh(nodes, tets, mesh.regions.copy(), dict(mesh.region_names), fib,
                {k: v.copy() for k, v in mesh.node_sets.items()},
                {k: v[:, [0, 2, 1]].copy() for k, v in mesh.surface_sets.items()})


def summary(mesh):
    """Counts, quality, volumes (ml) and muscle data of a generated or loaded mesh (muscle path
    lengths and the globe part inside the orbit use the default anatomy)."""
    q = mesh.quality()
    V = mesh.volumes()
    names = sorted(mesh.region_names, key=mesh.region_names.get)
    out = {"nodes": int(mesh.n_nodes), "elements": int(mesh.n_elements),
           "elements_per_region": {n: int(np.sum(mesh.regions == mesh.region_names[n])) for n in names},
           "radius_ratio_min": float(q.min()), "radius_ratio_mean": float(q.mean()),
           "radius_ratio_below_0.2": int(np.sum(q < 0.2)),
           "min_volume_m3": float(V.min()),
           "region_volume_ml": {n: float(V[mesh.regions == mesh.region_names[n]].sum() * 1e6) for n in names},
           "tissue_volume_ml": float(V.sum() * 1e6)}
    meta = getattr(mesh, "meta", {}) or {}
    eye = meta.get("eye", "left")
    R = anatomy.DEFAULTS["globe_radius_mm"] * 1e-3
    # globe part inside the orbit: sphere minus the cap in front of the circle where the
    # anterior cone meets it
    sin_c, cos_c = anatomy.anterior_cone_sin_cos(anatomy.DEFAULTS)
    h = R * (1.0 - cos_c)
    globe_in = 4.0 / 3.0 * math.pi * R ** 3 - math.pi * h * h * (3 * R - h) / 3.0
    out["globe_inside_orbit_ml"] = globe_in * 1e6
    out["orbit_volume_ml"] = out["tissue_volume_ml"] + out["globe_inside_orbit_ml"]
    muscles = [n for n in names if n in anatomy.MUSCLES]
    try:
        paths = anatomy.muscle_paths(eye=eye, muscles=muscles)
    except ValueError:
        paths = {}
    mus = {}
    for n in muscles:
        e = mesh.region_elements(n)
        vol = float(V[e].sum())
        pa = paths.get(n)
        mus[n] = {"elements": int(len(e)), "volume_mm3": vol * 1e9,
                  "path_length_mm": pa.length * 1e3 if pa else None,
                  "arc_of_contact_mm": pa.L3 * 1e3 if pa else None,
                  "mean_cross_section_mm2": vol / pa.length * 1e6 if pa else None,
                  "origin_nodes": int(len(mesh.node_sets.get(f"{n}_origin", []))),
                  "insertion_nodes": int(len(mesh.node_sets.get(f"{n}_insertion", [])))}
    out["muscles"] = mus
    out["node_sets"] = {k: int(len(v)) for k, v in mesh.node_sets.items()}
    if "generation_time_s" in meta:
        out["generation_time_s"] = meta["generation_time_s"]
    return out
