"""Triangle surface meshes for DEM walls (rotor, hammers, screen, platens, chambers).

Conventions
-----------
* Lengths are metres, areas m^2, volumes m^3 (SI throughout).
* ``faces`` index ``vertices``; a face ``(i, j, k)`` has the normal
  ``(v_j - v_i) x (v_k - v_i)`` (right-hand rule, counter-clockwise seen from the
  side the normal points to).
* A closed "solid" mesh (hammer, rotor hub) has outward normals and positive
  :meth:`TriMesh.volume`. A chamber that holds particles *inside* it has inward
  normals (negative volume), see ``primitives.cylinder(..., inward=True)``.

Reading STL
-----------
:func:`read_stl` uses meshio for both ASCII and binary STL. meshio merges only
*bit-identical* duplicate vertices (STL stores every face's three corners
separately), so :func:`read_stl` merges again with a tolerance relative to the
bounding-box diagonal; without that an ASCII export whose corners are printed
with differing round-off would come out as a cloud of disconnected triangles
("open" everywhere). meshio's ASCII reader also fails on blank lines and on
upper-case keywords; :func:`read_stl` normalises ASCII files first.
"""

from __future__ import annotations

import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = [
    "MeshError",
    "TriMesh",
    "read_stl",
    "write_stl",
    "closest_point_on_triangle",
    "closest_point_on_mesh",
    "DEGENERATE_REL_TOL",
    "FEATURE_FACE",
    "FEATURE_EDGE_AB",
    "FEATURE_EDGE_BC",
    "FEATURE_EDGE_CA",
    "FEATURE_VERTEX_A",
    "FEATURE_VERTEX_B",
    "FEATURE_VERTEX_C",
]

#: A face is degenerate ("zero-area") when twice its area is at most this times the
#: square of its longest edge, i.e. its height is below 1e-12 of its longest edge
#: (rounding noise of the cross product is ~1e-16 of that).
DEGENERATE_REL_TOL = 1e-12

#: Feature codes returned by :func:`closest_point_on_triangle`.
FEATURE_FACE = 0
FEATURE_EDGE_AB = 1
FEATURE_EDGE_BC = 2
FEATURE_EDGE_CA = 3
FEATURE_VERTEX_A = 4
FEATURE_VERTEX_B = 5
FEATURE_VERTEX_C = 6


class MeshError(ValueError):
    """A mesh is unusable as a DEM wall; the message names the problem and its count."""


@dataclass(eq=False)
class TriMesh:
    """Triangle surface mesh.

    Attributes
    ----------
    vertices : (V, 3) float64 array, metres.
    faces : (F, 3) int64 array of vertex indices, counter-clockwise around the normal.
    name : label used in error messages (e.g. the STL file name).
    """

    vertices: np.ndarray
    faces: np.ndarray
    name: str = ""

    def __post_init__(self) -> None:
        v = np.array(self.vertices, dtype=np.float64, copy=True)
        f = np.array(self.faces, copy=True)
        if v.size == 0:
            v = v.reshape(0, 3)
        if f.size == 0:
            f = f.reshape(0, 3)
        if v.ndim != 2 or v.shape[1] != 3:
            raise MeshError(f"{self._label()}: vertices must have shape (V, 3), got {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3:
            raise MeshError(f"{self._label()}: faces must have shape (F, 3), got {f.shape}")
        if f.size and not np.issubdtype(f.dtype, np.integer):
            if not np.all(np.isfinite(f)) or np.any(f != np.round(f)):
                raise MeshError(f"{self._label()}: faces must hold integer vertex indices")
        f = f.astype(np.int64)
        if f.size:
            bad = (f < 0) | (f >= len(v))
            n_bad = int(np.count_nonzero(np.any(bad, axis=1)))
            if n_bad:
                raise MeshError(
                    f"{self._label()}: {n_bad} faces refer to vertex indices outside "
                    f"0..{len(v) - 1}"
                )
        self.vertices = np.ascontiguousarray(v)
        self.faces = np.ascontiguousarray(f)
        self.name = str(self.name)

    def _label(self) -> str:
        return f"mesh '{self.name}'" if self.name else "mesh <unnamed>"

    # ------------------------------------------------------------------ basics
    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    @property
    def triangles(self) -> np.ndarray:
        """(F, 3, 3) corner coordinates [m]: ``triangles[f, k]`` is corner k of face f."""
        return self.vertices[self.faces]

    def _cross(self) -> np.ndarray:
        t = self.triangles
        return np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])

    @property
    def normals(self) -> np.ndarray:
        """(F, 3) unit face normals (right-hand rule). Degenerate faces give (0, 0, 0)."""
        c = self._cross()
        n = np.linalg.norm(c, axis=1)
        out = np.zeros_like(c)
        ok = n > 0
        out[ok] = c[ok] / n[ok, None]
        return out

    @property
    def areas(self) -> np.ndarray:
        """(F,) face areas [m^2]."""
        return 0.5 * np.linalg.norm(self._cross(), axis=1)

    def total_area(self) -> float:
        """Surface area [m^2]."""
        return float(self.areas.sum())

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounding box ``(lo, hi)``, each (3,) [m]. Raises MeshError if empty."""
        if self.n_vertices == 0:
            raise MeshError(f"{self._label()} is empty: it has no vertices, so no bounds")
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    # -------------------------------------------------------------- topology
    def _half_edges(self) -> np.ndarray:
        """(3F, 2) directed edges (i->j) in face order: f0 e01, f0 e12, f0 e20, f1 ..."""
        return self.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)

    def edges_use_count(self) -> tuple[np.ndarray, np.ndarray]:
        """Undirected edges and how many faces use each.

        Returns
        -------
        edges : (E, 2) int64, ``edges[:, 0] < edges[:, 1]``, sorted lexicographically.
        counts : (E,) int64, number of faces using each edge.
        """
        he = np.sort(self._half_edges(), axis=1)
        if len(he) == 0:
            return np.zeros((0, 2), np.int64), np.zeros(0, np.int64)
        edges, counts = np.unique(he, axis=0, return_counts=True)
        return edges.astype(np.int64), counts.astype(np.int64)

    def _n_open_nonmanifold(self) -> tuple[int, int]:
        _, counts = self.edges_use_count()
        return int(np.count_nonzero(counts == 1)), int(np.count_nonzero(counts > 2))

    def is_closed(self) -> bool:
        """True when every undirected edge is used by exactly two faces (and F > 0)."""
        if self.n_faces == 0:
            return False
        _, counts = self.edges_use_count()
        return bool(np.all(counts == 2))

    def _n_misoriented_edges(self) -> int:
        he = self._half_edges()
        if len(he) == 0:
            return 0
        _, counts = np.unique(he, axis=0, return_counts=True)
        return int(np.count_nonzero(counts > 1))

    def is_consistently_oriented(self) -> bool:
        """True when no directed edge occurs twice.

        For an edge shared by two faces this means the two faces traverse it in
        opposite directions, i.e. their normals point to the same side of the
        surface. Holds for open meshes too.
        """
        return self._n_misoriented_edges() == 0

    def volume(self) -> float:
        """Signed enclosed volume [m^3] by the divergence theorem.

        Positive for a closed mesh with outward normals, negative with inward
        normals; meaningless for an open mesh. Computed about the bounding-box
        centre to limit round-off for meshes far from the origin.
        """
        if self.n_faces == 0:
            return 0.0
        lo, hi = self.bounds()
        t = self.triangles - 0.5 * (lo + hi)
        return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0)

    def _degenerate_mask(self) -> np.ndarray:
        t = self.triangles
        e = np.stack([t[:, 1] - t[:, 0], t[:, 2] - t[:, 1], t[:, 0] - t[:, 2]], axis=1)
        lmax2 = np.max(np.einsum("fkj,fkj->fk", e, e), axis=1)
        twice_area = np.linalg.norm(np.cross(e[:, 0], -e[:, 2]), axis=1)
        repeated = (
            (self.faces[:, 0] == self.faces[:, 1])
            | (self.faces[:, 1] == self.faces[:, 2])
            | (self.faces[:, 2] == self.faces[:, 0])
        )
        return repeated | (twice_area <= DEGENERATE_REL_TOL * lmax2)

    # ------------------------------------------------------------ validation
    def check(self, require_closed: bool = False, *, inward: bool = False) -> "TriMesh":
        """Raise :class:`MeshError` if the mesh is unusable as a DEM wall; return self.

        Always checked: not empty, finite vertices, no degenerate (zero-area)
        faces, consistent orientation of shared edges.
        With ``require_closed``: every edge on exactly two faces (no open and no
        non-manifold edges), and the sign of the volume: positive (outward
        normals, a solid) unless ``inward=True`` (a chamber whose normals face the
        particles inside it), then negative.
        """
        lab = self._label()
        if self.n_faces == 0 or self.n_vertices == 0:
            raise MeshError(
                f"{lab} is empty: it has {self.n_vertices} vertices and {self.n_faces} "
                f"faces (a wall needs at least one triangle)"
            )
        finite = np.all(np.isfinite(self.vertices), axis=1)
        n_bad = int(np.count_nonzero(~finite))
        if n_bad:
            first = int(np.flatnonzero(~finite)[0])
            raise MeshError(
                f"{lab} has {n_bad} non-finite vertices (NaN or inf coordinates), "
                f"first at vertex index {first}"
            )
        deg = self._degenerate_mask()
        n_deg = int(np.count_nonzero(deg))
        if n_deg:
            first = int(np.flatnonzero(deg)[0])
            raise MeshError(
                f"{lab} has {n_deg} degenerate (zero-area) faces, first at face index "
                f"{first} (they have no normal; remove them or re-export the mesh)"
            )
        if require_closed:
            n_open, n_nm = self._n_open_nonmanifold()
            if n_open:
                raise MeshError(
                    f"{lab} is open: {n_open} edges are used by only one face (a closed "
                    f"surface needs every edge on exactly two faces)"
                )
            if n_nm:
                raise MeshError(
                    f"{lab} is non-manifold: {n_nm} edges are used by more than two faces "
                    f"(a closed surface needs every edge on exactly two faces)"
                )
        n_mis = self._n_misoriented_edges()
        if n_mis:
            raise MeshError(
                f"{lab} is inconsistently oriented: {n_mis} edges are traversed in the "
                f"same direction by two faces (faces sharing an edge must list it in "
                f"opposite directions, so that all normals point to the same side)"
            )
        if require_closed:
            vol = self.volume()
            if not inward and not vol > 0.0:
                raise MeshError(
                    f"{lab} has non-positive volume {vol:.6g} m^3: its normals point "
                    f"inward, but a solid needs outward normals (use mesh.flipped(), or "
                    f"check(..., inward=True) for a chamber that holds particles inside)"
                )
            if inward and not vol < 0.0:
                raise MeshError(
                    f"{lab} has non-negative volume {vol:.6g} m^3: its normals point "
                    f"outward, but a chamber needs normals facing its inside (use "
                    f"mesh.flipped())"
                )
        return self

    # ------------------------------------------------------------ transforms
    def transformed(self, rotation_3x3=None, translation=(0.0, 0.0, 0.0)) -> "TriMesh":
        """New mesh with vertices ``R @ v + t``.

        ``rotation_3x3`` must be a proper rotation (orthonormal, det = +1; a
        reflection would turn the normals inside out); None means identity.
        ``translation`` is (3,) [m].
        """
        R = np.eye(3) if rotation_3x3 is None else np.asarray(rotation_3x3, dtype=np.float64)
        t = np.asarray(translation, dtype=np.float64)
        if R.shape != (3, 3):
            raise ValueError(f"rotation_3x3 must have shape (3, 3), got {R.shape}")
        if t.shape != (3,):
            raise ValueError(f"translation must have shape (3,), got {t.shape}")
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-9) or not np.linalg.det(R) > 0:
            raise ValueError(
                "rotation_3x3 is not a proper rotation (need R @ R.T = I and det R = +1)"
            )
        return TriMesh(self.vertices @ R.T + t, self.faces.copy(), self.name)

    def flipped(self) -> "TriMesh":
        """New mesh with every face's orientation (and so every normal) reversed."""
        return TriMesh(self.vertices.copy(), self.faces[:, ::-1].copy(), self.name)

    def merged(self, other: "TriMesh") -> "TriMesh":
        """New mesh holding both meshes' faces (vertices concatenated, not welded)."""
        if not isinstance(other, TriMesh):
            raise TypeError(f"can only merge a TriMesh, got {type(other).__name__}")
        name = "+".join(n for n in (self.name, other.name) if n)
        return TriMesh(
            np.concatenate([self.vertices, other.vertices]),
            np.concatenate([self.faces, other.faces + self.n_vertices]),
            name,
        )

    def __repr__(self) -> str:
        return f"TriMesh(name={self.name!r}, n_vertices={self.n_vertices}, n_faces={self.n_faces})"


# ====================================================================== STL I/O
_UNIT_SCALE_M = {"m": 1.0, "mm": 1e-3}
_STL_KEYWORDS = ("solid", "facet", "outer", "vertex", "endloop", "endfacet", "endsolid")


def _weld_vertices(points: np.ndarray, faces: np.ndarray, tol: float):
    """Merge vertices closer than ``tol`` (connected components of the
    within-tol graph); the first occurrence's coordinates are kept."""
    n = len(points)
    if n == 0 or tol <= 0.0:
        return points, faces
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pairs = cKDTree(points).query_pairs(r=tol, output_type="ndarray")
    if len(pairs) == 0:
        return points, faces
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, label = connected_components(g, directed=False)
    # representative = smallest original index in each component, kept in order
    first = np.full(label.max() + 1, n, dtype=np.int64)
    np.minimum.at(first, label, np.arange(n))
    order = np.argsort(first)
    new_index_of_label = np.empty_like(order)
    new_index_of_label[order] = np.arange(len(order))
    return points[first[order]], new_index_of_label[label][faces]


def _stl_is_binary(path: Path, size: int) -> tuple[bool, int]:
    if size < 84:
        return False, -1
    with open(path, "rb") as fh:
        head = fh.read(84)
    n_tri = int.from_bytes(head[80:84], "little")
    return 84 + 50 * n_tri == size, n_tri


def _normalised_ascii_stl(path: Path, size: int, n_tri_header: int) -> bytes:
    """Validate ASCII STL structure; return it without blank lines, keywords lower-case."""
    raw = path.read_bytes()
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError as e:
        hint = ""
        if n_tri_header >= 0:
            hint = (
                f"; read as binary STL its header declares {n_tri_header} triangles, "
                f"i.e. {84 + 50 * n_tri_header} bytes, but the file has {size} bytes"
            )
        raise MeshError(
            f"'{path}' is not a readable STL file: not ASCII text (byte {e.start} is "
            f"0x{raw[e.start]:02x}){hint}"
        ) from None
    out = []
    n_facet = n_vertex = 0
    for lineno, line in enumerate(text.splitlines(), start=1):
        words = line.split()
        if not words:
            continue
        key = words[0].lower()
        if key not in _STL_KEYWORDS:
            raise MeshError(
                f"'{path}' is not a readable ASCII STL file: line {lineno} starts with "
                f"{words[0][:40]!r}, expected one of {', '.join(_STL_KEYWORDS)}"
            )
        if not out and key != "solid":
            raise MeshError(
                f"'{path}' is not a readable ASCII STL file: it must start with 'solid', "
                f"line {lineno} starts with {words[0][:40]!r}"
            )
        if key == "solid" or key == "endsolid":
            out.append(key)  # drop the solid's name: meshio would not need it
            continue
        if key == "facet":
            n_facet += 1
            if len(words) != 5 or words[1].lower() != "normal":
                raise MeshError(
                    f"'{path}' is not a readable ASCII STL file: line {lineno} should "
                    f"be 'facet normal nx ny nz'"
                )
            words = ["facet", "normal"] + words[2:]
        elif key == "vertex":
            n_vertex += 1
            if len(words) != 4:
                raise MeshError(
                    f"'{path}' is not a readable ASCII STL file: line {lineno} should "
                    f"be 'vertex x y z'"
                )
            words = ["vertex"] + words[1:]
        elif key == "outer":
            words = ["outer", "loop"]
        else:
            words = [key]
        out.append(" ".join(words))
    if not out:
        raise MeshError(f"'{path}' is not a readable STL file: it holds no text")
    if n_vertex != 3 * n_facet:
        raise MeshError(
            f"'{path}' is not a readable ASCII STL file: {n_facet} facets but "
            f"{n_vertex} vertex lines (need exactly 3 per facet)"
        )
    return ("\n".join(out) + "\n").encode("ascii")


def read_stl(
    path,
    units: str = "m",
    require_closed: bool = False,
    *,
    merge_tol_rel: float = 1e-6,
) -> TriMesh:
    """Read an ASCII or binary STL file into a checked :class:`TriMesh` [m].

    Parameters
    ----------
    path : file path.
    units : length unit of the file's coordinates, ``'m'`` or ``'mm'`` (scaled by 1e-3).
    require_closed : passed to :meth:`TriMesh.check` (closed solid, outward normals).
    merge_tol_rel : duplicate corners closer than ``merge_tol_rel`` times the
        bounding-box diagonal are welded into one vertex.

    Binary STL stores float32: coordinates carry ~7 significant digits.
    Raises FileNotFoundError for a missing file, :class:`MeshError` for a
    file that is not STL, holds no triangles, or fails the checks.
    """
    import meshio

    if units not in _UNIT_SCALE_M:
        raise ValueError(f"units must be one of {sorted(_UNIT_SCALE_M)}, got {units!r}")
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"STL file not found: '{path}'")
    if not path.is_file():
        raise MeshError(f"'{path}' is not a file")
    size = path.stat().st_size
    if size == 0:
        raise MeshError(f"mesh '{path.name}' is empty: '{path}' has 0 bytes")
    is_binary, n_tri = _stl_is_binary(path, size)
    try:
        with warnings.catch_warnings():
            # meshio's binary-size test overflows a uint32 on ASCII headers (harmless)
            warnings.filterwarnings("ignore", "overflow encountered", RuntimeWarning)
            if is_binary:
                m = meshio.read(path, file_format="stl")
            else:
                text = _normalised_ascii_stl(path, size, n_tri)
                with tempfile.TemporaryDirectory() as tmp:
                    tmp_path = Path(tmp) / "normalised.stl"
                    tmp_path.write_bytes(text)
                    m = meshio.read(tmp_path, file_format="stl")
    except MeshError:
        raise
    except Exception as e:  # meshio raises assorted errors on malformed files
        raise MeshError(f"'{path}' is not a readable STL file: {type(e).__name__}: {e}") from e

    tri = [c.data for c in m.cells if c.type == "triangle"]
    faces = np.concatenate(tri).astype(np.int64) if tri else np.zeros((0, 3), np.int64)
    points = np.asarray(m.points, dtype=np.float64).reshape(-1, 3)
    if len(faces) == 0:
        raise MeshError(f"mesh '{path.name}' is empty: '{path}' contains no triangles")
    points = points * _UNIT_SCALE_M[units]
    if np.all(np.isfinite(points)):
        diag = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
        points, faces = _weld_vertices(points, faces, merge_tol_rel * diag)
    mesh = TriMesh(points, faces, name=path.name)
    mesh.check(require_closed=require_closed)
    return mesh


def write_stl(path, mesh: TriMesh, binary: bool = True) -> Path:
    """Write ``mesh`` to an STL file (coordinates in metres) via meshio.

    Binary STL stores float32 coordinates; ASCII keeps full float64 precision.
    """
    import meshio

    if mesh.n_faces == 0:
        raise MeshError(f"{mesh._label()} is empty: cannot write an STL without triangles")
    path = Path(path)
    m = meshio.Mesh(mesh.vertices, [("triangle", mesh.faces)])
    meshio.write(path, m, file_format="stl", binary=binary)
    return path


# ========================================================= closest point queries
def closest_point_on_triangle(p, a, b, c) -> tuple[np.ndarray, int]:
    """Closest point of triangle ``abc`` to point ``p`` (all (3,) [m]).

    Ericson, *Real-Time Collision Detection* (2005), sec. 5.1.5
    ``ClosestPtPointTriangle``, in the same order of region tests, so that a
    port gives identical results including on region boundaries.

    Returns
    -------
    q : (3,) float64, the closest point.
    feature : int, the Voronoi region of ``p``:
        0 face interior (FEATURE_FACE); 1 edge ab, 2 edge bc, 3 edge ca;
        4 vertex a, 5 vertex b, 6 vertex c.
        On a region boundary the first test that accepts wins, in the order
        vertex a, vertex b, edge ab, vertex c, edge ca, edge bc, face.

    Raises ValueError for a degenerate triangle (see DEGENERATE_REL_TOL), where
    the algorithm would divide by zero.
    """
    p = np.asarray(p, dtype=np.float64)
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    c = np.asarray(c, dtype=np.float64)
    ab = b - a
    ac = c - a
    bc = c - b
    lmax2 = max(float(ab @ ab), float(ac @ ac), float(bc @ bc))
    if not np.linalg.norm(np.cross(ab, ac)) > DEGENERATE_REL_TOL * lmax2:
        raise ValueError("degenerate (zero-area) triangle: closest point is undefined")

    ap = p - a
    d1 = float(ab @ ap)
    d2 = float(ac @ ap)
    if d1 <= 0.0 and d2 <= 0.0:
        return a.copy(), FEATURE_VERTEX_A

    bp = p - b
    d3 = float(ab @ bp)
    d4 = float(ac @ bp)
    if d3 >= 0.0 and d4 <= d3:
        return b.copy(), FEATURE_VERTEX_B

    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return a + v * ab, FEATURE_EDGE_AB

    cp = p - c
    d5 = float(ab @ cp)
    d6 = float(ac @ cp)
    if d6 >= 0.0 and d5 <= d6:
        return c.copy(), FEATURE_VERTEX_C

    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return a + w * ac, FEATURE_EDGE_CA

    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return b + w * bc, FEATURE_EDGE_BC

    denom = 1.0 / (va + vb + vc)
    v = vb * denom
    w = vc * denom
    return a + ab * v + ac * w, FEATURE_FACE


def closest_point_on_mesh(p, mesh: TriMesh) -> tuple[np.ndarray, int, int, float]:
    """Brute-force reference: closest point of ``mesh`` to ``p`` [m].

    Returns ``(q, face_index, feature, distance_m)``; ties go to the lowest face
    index. O(F) Python loop, meant for tests, not for the engine.
    """
    if mesh.n_faces == 0:
        raise MeshError(f"{mesh._label()} is empty: no closest point")
    p = np.asarray(p, dtype=np.float64)
    best = (None, -1, -1, np.inf)
    for f, (a, b, c) in enumerate(mesh.triangles):
        q, feat = closest_point_on_triangle(p, a, b, c)
        d = float(np.linalg.norm(p - q))
        if d < best[3]:
            best = (q, f, feat, d)
    return best


def winding_inside(mesh, points, block=2000):
    """Generalised winding number test of points against a closed mesh (|w| > 0.5: inside;
    Jacobson et al. 2013, one solid angle per triangle, van Oosterom-Strackee), in blocks of
    ``block`` points to bound the memory."""
    tri = mesh.triangles
    p = np.atleast_2d(np.asarray(points, float))
    w = np.zeros(len(p))
    for k0 in range(0, len(p), block):
        q = p[k0:k0 + block, None, None, :]
        a = tri[None, :, 0] - q[:, :, 0]
        b = tri[None, :, 1] - q[:, :, 0]
        c = tri[None, :, 2] - q[:, :, 0]
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        det = np.einsum("ijk,ijk->ij", a, np.cross(b, c))
        den = la * lb * lc + np.einsum("ijk,ijk->ij", a, b) * lc + \
            np.einsum("ijk,ijk->ij", b, c) * la + np.einsum("ijk,ijk->ij", c, a) * lb
        w[k0:k0 + block] = np.sum(2 * np.arctan2(det, den), axis=1) / (4 * np.pi)
    return np.abs(w) > 0.5
