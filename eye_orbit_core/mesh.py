"""Tetrahedral meshes with region tags, fibre directions, node sets and surface sets."""
from dataclasses import dataclass, field

import numpy as np

# the 4 faces of a tetrahedron, each ordered so that its normal points outward
# for a positively oriented tet (0,1,2,3)
TET_FACES = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])


@dataclass
class Mesh:
    """Linear tetrahedral mesh in reference coordinates (m).

    regions: region id per element; region_names maps name -> id.
    fibres: unit fibre direction per element (zeros where a region has none).
    node_sets: name -> node indices; surface_sets: name -> triangles (k, 3).
    """
    nodes: np.ndarray
    tets: np.ndarray
    regions: np.ndarray = None
    region_names: dict = field(default_factory=dict)
    fibres: np.ndarray = None
    node_sets: dict = field(default_factory=dict)
    surface_sets: dict = field(default_factory=dict)

    def __post_init__(self):
        self.nodes = np.ascontiguousarray(self.nodes, dtype=float)
        self.tets = np.ascontiguousarray(self.tets, dtype=np.int64)
        if self.nodes.ndim != 2 or self.nodes.shape[1] != 3:
            raise ValueError(f"nodes must be (n, 3), got {self.nodes.shape}")
        if self.tets.ndim != 2 or self.tets.shape[1] != 4:
            raise ValueError(f"tets must be (m, 4), got {self.tets.shape}")
        if self.tets.size and (self.tets.min() < 0 or self.tets.max() >= len(self.nodes)):
            raise ValueError("tets reference nodes that do not exist")
        if self.regions is None:
            self.regions = np.zeros(len(self.tets), dtype=np.int64)
            self.region_names = self.region_names or {"all": 0}
        self.regions = np.asarray(self.regions, dtype=np.int64)
        if self.fibres is None:
            self.fibres = np.zeros((len(self.tets), 3))
        self.fibres = np.ascontiguousarray(self.fibres, dtype=float)
        for name, s in list(self.node_sets.items()):
            self.node_sets[name] = np.unique(np.asarray(s, dtype=np.int64))
        for name, s in list(self.surface_sets.items()):
            self.surface_sets[name] = np.asarray(s, dtype=np.int64).reshape(-1, 3)

    @property
    def n_nodes(self):
        return len(self.nodes)

    @property
    def n_elements(self):
        return len(self.tets)

    def region_elements(self, name):
        """Element indices of a named region."""
        if name not in self.region_names:
            raise KeyError(f"no region {name!r}; regions are {sorted(self.region_names)}")
        return np.flatnonzero(self.regions == self.region_names[name])

    def volumes(self, x=None):
        """Signed element volumes (reference, or at positions x)."""
        x = self.nodes if x is None else x
        p = x[self.tets]
        d = p[:, 1:] - p[:, :1]
        return np.einsum("ij,ij->i", d[:, 0], np.cross(d[:, 1], d[:, 2])) / 6.0

    def boundary_faces(self):
        """Triangles on the boundary, oriented outward."""
        faces = self.tets[:, TET_FACES].reshape(-1, 3)
        key = np.sort(faces, axis=1)
        _, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        return faces[counts[inv.ravel()] == 1]

    def faces_where(self, predicate):
        """Boundary triangles whose three nodes all satisfy predicate(xyz) -> bool array."""
        f = self.boundary_faces()
        ok = predicate(self.nodes)
        return f[ok[f].all(axis=1)]

    def nodes_where(self, predicate):
        return np.flatnonzero(predicate(self.nodes))

    def quality(self):
        """Radius ratio 3 r_in / r_circ per element (1 for the regular tet, 0 for a sliver)."""
        p = self.nodes[self.tets]
        V = np.abs(self.volumes())
        area = np.zeros(len(p))
        for f in TET_FACES:
            a, b, c = p[:, f[0]], p[:, f[1]], p[:, f[2]]
            area += 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
        r_in = 3.0 * V / area
        # circumradius: |a^2 (b x c) + b^2 (c x a) + c^2 (a x b)| / (12 V), edges from node 0
        a, b, c = (p[:, k] - p[:, 0] for k in (1, 2, 3))
        num = (np.sum(a * a, 1)[:, None] * np.cross(b, c) + np.sum(b * b, 1)[:, None] * np.cross(c, a)
               + np.sum(c * c, 1)[:, None] * np.cross(a, b))
        r_circ = np.linalg.norm(num, axis=1) / (12.0 * V)
        return 3.0 * r_in / r_circ

    def check(self):
        """Raise if any element is inverted or degenerate."""
        V = self.volumes()
        if np.any(V <= 0):
            bad = np.flatnonzero(V <= 0)
            raise ValueError(f"{len(bad)} inverted or degenerate elements, first {bad[:5].tolist()}")
        return self


def box(lx, ly, lz, nx, ny, nz, origin=(0.0, 0.0, 0.0)):
    """Structured mesh of a box, 6 tets per hexahedron (Kuhn split, conforming).

    Node sets: xmin, xmax, ymin, ymax, zmin, zmax. Surface sets: the same six faces.
    """
    xs = np.linspace(0, lx, nx + 1) + origin[0]
    ys = np.linspace(0, ly, ny + 1) + origin[1]
    zs = np.linspace(0, lz, nz + 1) + origin[2]
    X, Y, Z = np.meshgrid(xs, ys, zs, indexing="ij")
    nodes = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    idx = np.arange(len(nodes)).reshape(nx + 1, ny + 1, nz + 1)
    i, j, k = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    i, j, k = i.ravel(), j.ravel(), k.ravel()
    c = [idx[i + a, j + b, k + d] for a, b, d in
         [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)]]
    # six tets sharing the diagonal 0-6
    split = [(0, 1, 2, 6), (0, 2, 3, 6), (0, 3, 7, 6), (0, 7, 4, 6), (0, 4, 5, 6), (0, 5, 1, 6)]
    tets = np.concatenate([np.column_stack([c[a], c[b], c[d], c[e]]) for a, b, d, e in split])
    mesh = Mesh(nodes, tets)
    V = mesh.volumes()
    flip = V < 0
    mesh.tets[flip] = mesh.tets[flip][:, [0, 2, 1, 3]]
    tol = 1e-9 * max(lx, ly, lz)
    lo, hi = np.array(origin), np.array(origin) + [lx, ly, lz]
    for ax, name in enumerate("xyz"):
        for side, val in (("min", lo[ax]), ("max", hi[ax])):
            mesh.node_sets[name + side] = mesh.nodes_where(lambda p, ax=ax, val=val: np.abs(p[:, ax] - val) < tol)
            mesh.surface_sets[name + side] = mesh.faces_where(lambda p, ax=ax, val=val: np.abs(p[:, ax] - val) < tol)
    return mesh.check()


def perturb(mesh, amplitude, seed=0):
    """Move interior nodes randomly (fraction of the local edge length): an irregular mesh."""
    rng = np.random.default_rng(seed)
    boundary = np.unique(mesh.boundary_faces())
    interior = np.setdiff1d(np.arange(mesh.n_nodes), boundary)
    edges = mesh.nodes[mesh.tets[:, 1]] - mesh.nodes[mesh.tets[:, 0]]
    h = np.median(np.linalg.norm(edges, axis=1))
    nodes = mesh.nodes.copy()
    nodes[interior] += amplitude * h * rng.uniform(-1, 1, (len(interior), 3))
    out = Mesh(nodes, mesh.tets.copy(), mesh.regions.copy(), dict(mesh.region_names), mesh.fibres.copy(),
               dict(mesh.node_sets), dict(mesh.surface_sets))
    return out.check()
