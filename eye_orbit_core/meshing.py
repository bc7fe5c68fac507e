"""gmsh-based meshes for tests and validation (deterministic: one thread, fixed algorithms)."""
import numpy as np

from .mesh import Mesh


def _tet_mesh_from_gmsh(gmsh):
    tags, coords, _ = gmsh.model.mesh.getNodes()
    coords = coords.reshape(-1, 3)
    types, _, elem_nodes = gmsh.model.mesh.getElements(dim=3)
    tets = None
    for t, en in zip(types, elem_nodes):
        if t == 4:  # 4-node tetrahedron
            tets = en.reshape(-1, 4)
    if tets is None:
        raise RuntimeError("gmsh produced no linear tetrahedra")
    used = np.unique(tets)
    index = {int(tg): k for k, tg in enumerate(tags)}
    pos = np.array([index[int(t)] for t in used])
    remap = np.full(int(max(tags.max(), used.max())) + 1, -1, np.int64)
    remap[used] = np.arange(len(used))
    nodes = coords[pos]
    tets = remap[tets]
    return nodes, tets


def spherical_shell(a, b, size, order_seed=0):
    """Linear-tet mesh of the shell a < |x| < b centred at the origin (m).

    Node sets: 'inner' (|x| = a), 'outer' (|x| = b). Surface sets: 'inner', 'outer'
    (oriented outward from the shell). `size` is the target element size.
    """
    if not 0 < a < b:
        raise ValueError(f"need 0 < a < b, got a={a}, b={b}")
    if not 0 < size < b - a + b:
        raise ValueError(f"element size must be > 0 and comparable to the shell, got {size}")
    import gmsh

    initialized_here = not gmsh.isInitialized()
    if initialized_here:
        gmsh.initialize(readConfigFiles=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.NumThreads", 1)
        gmsh.option.setNumber("Mesh.Algorithm", 6)    # Frontal-Delaunay 2D
        gmsh.option.setNumber("Mesh.Algorithm3D", 1)  # Delaunay 3D
        gmsh.option.setNumber("Mesh.RandomSeed", 1 + order_seed)
        gmsh.option.setNumber("Mesh.MeshSizeMin", size)
        gmsh.option.setNumber("Mesh.MeshSizeMax", size)
        gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
        gmsh.option.setNumber("Mesh.Optimize", 1)
        gmsh.model.add("spherical_shell")
        outer = gmsh.model.occ.addSphere(0, 0, 0, b)
        inner = gmsh.model.occ.addSphere(0, 0, 0, a)
        gmsh.model.occ.cut([(3, outer)], [(3, inner)])
        gmsh.model.occ.synchronize()
        gmsh.model.mesh.generate(3)
        nodes, tets = _tet_mesh_from_gmsh(gmsh)
    finally:
        gmsh.model.remove() if gmsh.isInitialized() else None
        if initialized_here:
            gmsh.finalize()
    p = nodes[tets]
    d = p[:, 1:] - p[:, :1]
    vol = np.einsum("ij,ij->i", d[:, 0], np.cross(d[:, 1], d[:, 2]))
    tets[vol < 0] = tets[vol < 0][:, [0, 2, 1, 3]]
    mesh = Mesh(nodes, tets)
    r = np.linalg.norm(mesh.nodes, axis=1)
    tol = 1e-6 * b
    mesh.node_sets["inner"] = np.flatnonzero(np.abs(r - a) < tol)
    mesh.node_sets["outer"] = np.flatnonzero(np.abs(r - b) < tol)
    mesh.surface_sets["inner"] = mesh.faces_where(lambda x: np.abs(np.linalg.norm(x, axis=1) - a) < tol)
    mesh.surface_sets["outer"] = mesh.faces_where(lambda x: np.abs(np.linalg.norm(x, axis=1) - b) < tol)
    return mesh.check()
