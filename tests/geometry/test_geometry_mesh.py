"""Tests for model.geometry: TriMesh, STL I/O, primitives, closest point on triangle."""

import struct

import numpy as np
import pytest

from model.geometry import (
    FEATURE_EDGE_AB,
    FEATURE_EDGE_BC,
    FEATURE_EDGE_CA,
    FEATURE_FACE,
    FEATURE_VERTEX_A,
    FEATURE_VERTEX_B,
    FEATURE_VERTEX_C,
    MeshError,
    TriMesh,
    annulus_sector,
    box,
    closest_point_on_mesh,
    closest_point_on_triangle,
    cylinder,
    disk,
    orthonormal_frame,
    plate,
    read_stl,
    write_stl,
)


def tetra():
    """Unit right tetrahedron, outward normals, volume 1/6."""
    v = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]
    f = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]
    return TriMesh(v, f, "tetra")


def rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


# ---------------------------------------------------------------- TriMesh
def test_dtypes_shapes_triangles():
    m = tetra()
    assert m.vertices.dtype == np.float64 and m.faces.dtype == np.int64
    assert m.triangles.shape == (4, 3, 3)
    np.testing.assert_array_equal(m.triangles[3], [[1, 0, 0], [0, 1, 0], [0, 0, 1]])
    assert "tetra" in repr(m)


def test_normals_areas_right_hand_rule():
    m = tetra()
    np.testing.assert_allclose(m.normals[0], [0, 0, -1])
    np.testing.assert_allclose(m.normals[3], np.ones(3) / np.sqrt(3))
    np.testing.assert_allclose(m.areas, [0.5, 0.5, 0.5, np.sqrt(3) / 2])
    np.testing.assert_allclose(np.linalg.norm(m.normals, axis=1), 1.0)


def test_closed_oriented_volume():
    m = tetra()
    edges, counts = m.edges_use_count()
    assert edges.shape == (6, 2) and np.all(edges[:, 0] < edges[:, 1])
    assert np.all(counts == 2)
    assert m.is_closed() and m.is_consistently_oriented()
    assert m.volume() == pytest.approx(1 / 6)
    assert m.flipped().volume() == pytest.approx(-1 / 6)
    m.check(require_closed=True)
    m.flipped().check(require_closed=True, inward=True)


def test_volume_far_from_origin_is_accurate():
    m = box([1e3, 1e3, 1e3], [1e3 + 1e-3, 1e3 + 2e-3, 1e3 + 3e-3])
    assert m.volume() == pytest.approx(6e-9, rel=1e-9)


def test_bounds():
    lo, hi = box([-1, 0, 2], [1, 3, 4]).bounds()
    np.testing.assert_array_equal(lo, [-1, 0, 2])
    np.testing.assert_array_equal(hi, [1, 3, 4])


def test_open_mesh_check_message_counts_edges():
    m = TriMesh(tetra().vertices, tetra().faces[:3], "rotor.stl")
    assert not m.is_closed() and m.is_consistently_oriented()
    m.check(require_closed=False)
    with pytest.raises(MeshError, match=r"mesh 'rotor.stl' is open: 3 edges are used by only one face"):
        m.check(require_closed=True)


def test_nonmanifold_edge():
    # two tetrahedra sharing only the edge 0-1 (a "bowtie"): that edge is on 4 faces
    t = tetra()
    other = t.transformed(rotation([1, 0, 0], np.pi))
    faces_b = np.where(t.faces == 2, 4, np.where(t.faces == 3, 5, t.faces))
    m = TriMesh(np.concatenate([t.vertices, other.vertices[2:]]), np.concatenate([t.faces, faces_b]))
    assert not m.is_closed()
    with pytest.raises(MeshError, match="non-manifold: 1 edges are used by more than two faces"):
        m.check(require_closed=True)


def test_inconsistent_orientation():
    f = tetra().faces.copy()
    f[3] = f[3][::-1]
    m = TriMesh(tetra().vertices, f, "t")
    assert m.is_closed() and not m.is_consistently_oriented()
    with pytest.raises(MeshError, match="inconsistently oriented: 3 edges"):
        m.check()


def test_negative_volume_message():
    with pytest.raises(MeshError, match=r"non-positive volume -0.166667 m\^3.*flipped"):
        tetra().flipped().check(require_closed=True)
    with pytest.raises(MeshError, match="non-negative volume"):
        tetra().check(require_closed=True, inward=True)


def test_empty_nonfinite_degenerate():
    with pytest.raises(MeshError, match="is empty: it has 0 vertices and 0 faces"):
        TriMesh(np.zeros((0, 3)), np.zeros((0, 3), int), "e").check()
    v = tetra().vertices.copy()
    v[2, 1] = np.nan
    with pytest.raises(MeshError, match="1 non-finite vertices.*index 2"):
        TriMesh(v, tetra().faces).check()
    v = [[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0]]
    with pytest.raises(MeshError, match=r"2 degenerate \(zero-area\) faces, first at face index 1"):
        TriMesh(v, [[0, 1, 3], [0, 1, 2], [1, 1, 3]]).check()


def test_constructor_rejects_bad_shapes_and_indices():
    with pytest.raises(MeshError, match=r"vertices must have shape \(V, 3\)"):
        TriMesh(np.zeros((4, 2)), [[0, 1, 2]])
    with pytest.raises(MeshError, match="1 faces refer to vertex indices outside 0..3"):
        TriMesh(tetra().vertices, [[0, 1, 4]])
    with pytest.raises(MeshError, match="integer"):
        TriMesh(tetra().vertices, [[0, 1, 2.5]])
    assert issubclass(MeshError, ValueError)


def test_transformed_flipped_merged():
    m = tetra()
    R = rotation([1, 2, 3], 0.7)
    t = np.array([0.1, -0.2, 0.3])
    mt = m.transformed(R, t)
    np.testing.assert_allclose(mt.vertices, m.vertices @ R.T + t)
    np.testing.assert_allclose(mt.normals, m.normals @ R.T, atol=1e-12)
    assert mt.volume() == pytest.approx(m.volume())
    with pytest.raises(ValueError, match="proper rotation"):
        m.transformed(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="proper rotation"):
        m.transformed(2 * np.eye(3))
    np.testing.assert_allclose(m.flipped().normals, -m.normals)
    mm = m.merged(m.transformed(None, [5, 0, 0]))
    assert mm.n_faces == 8 and mm.n_vertices == 8 and mm.is_closed()
    assert mm.volume() == pytest.approx(2 / 6)
    assert mm.name == "tetra+tetra"
    assert m.faces[0, 0] == 0  # originals untouched


# ---------------------------------------------------------------- STL I/O
ASCII_TETRA = """solid tetra
  facet normal 0 0 -1
    outer loop
      vertex 0 0 0
      vertex 0 1 0
      vertex 1 0 0
    endloop
  endfacet
  facet normal 0 -1 0
    outer loop
      vertex 0 0 0
      vertex 1 0 0
      vertex 0 0 1
    endloop
  endfacet
  facet normal -1 0 0
    outer loop
      vertex 0 0 0
      vertex 0 0 1
      vertex 0 1 0
    endloop
  endfacet
  facet normal 0.577 0.577 0.577
    outer loop
      vertex 1 0 0
      vertex 0 1 0
      vertex 0 0 1
    endloop
  endfacet
endsolid tetra
"""


def test_read_ascii_stl_and_mm(tmp_path):
    p = tmp_path / "t.stl"
    p.write_text(ASCII_TETRA)
    m = read_stl(p, require_closed=True)
    assert m.name == "t.stl" and m.n_vertices == 4 and m.n_faces == 4
    assert m.volume() == pytest.approx(1 / 6)
    mm = read_stl(p, units="mm")
    np.testing.assert_allclose(mm.vertices, m.vertices * 1e-3)
    with pytest.raises(ValueError, match="units"):
        read_stl(p, units="inch")


def test_read_ascii_stl_tolerates_blank_lines_crlf_uppercase(tmp_path):
    # meshio alone fails on each of these
    for i, text in enumerate([
        ASCII_TETRA + "\n\n",
        "\n" + ASCII_TETRA.replace("\n", "\r\n"),
        ASCII_TETRA.upper(),
        ASCII_TETRA.replace("solid tetra\n", "solid\n"),
    ]):
        p = tmp_path / f"t{i}.stl"
        p.write_bytes(text.encode())
        assert read_stl(p, require_closed=True).volume() == pytest.approx(1 / 6)


def test_read_stl_welds_near_duplicate_vertices(tmp_path):
    # the same corner printed with slightly different round-off on each facet
    text = ASCII_TETRA.replace("vertex 0 0 1\n    endloop\n  endfacet\n  facet normal -1",
                               "vertex 1e-12 0 1.0000000000001\n    endloop\n  endfacet\n  facet normal -1")
    assert text != ASCII_TETRA
    p = tmp_path / "w.stl"
    p.write_text(text)
    m = read_stl(p, require_closed=True)
    assert m.n_vertices == 4
    with pytest.raises(MeshError, match="is open"):
        read_stl(p, require_closed=True, merge_tol_rel=0.0)


def test_binary_and_ascii_roundtrip(tmp_path):
    m = cylinder(0.05, 0.2, 24, axis="x", center=(0.1, 0.2, 0.3))
    write_stl(tmp_path / "a.stl", m, binary=False)
    write_stl(tmp_path / "b.stl", m, binary=True)
    assert (tmp_path / "b.stl").stat().st_size == 84 + 50 * m.n_faces
    ra = read_stl(tmp_path / "a.stl", require_closed=True)
    rb = read_stl(tmp_path / "b.stl", require_closed=True)
    for r, tol in [(ra, 0.0), (rb, 1e-7)]:
        assert r.n_vertices == m.n_vertices and r.n_faces == m.n_faces
        # same triangles (vertex numbering may differ): compare corner coordinates
        np.testing.assert_allclose(r.triangles, m.triangles, rtol=tol, atol=tol)
        assert r.volume() == pytest.approx(m.volume(), rel=1e-5)


def test_binary_stl_whose_header_starts_with_solid(tmp_path):
    m = tetra()
    t = m.triangles.astype("<f4")
    body = b"".join(struct.pack("<3f", *n) + tri.tobytes() + b"\0\0" for n, tri in zip(m.normals, t))
    p = tmp_path / "s.stl"
    p.write_bytes(b"solid exported by some CAD".ljust(80, b" ") + struct.pack("<I", 4) + body)
    assert read_stl(p, require_closed=True).volume() == pytest.approx(1 / 6)


def test_read_stl_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="STL file not found"):
        read_stl(tmp_path / "missing.stl")
    (tmp_path / "zero.stl").write_bytes(b"")
    with pytest.raises(MeshError, match="is empty"):
        read_stl(tmp_path / "zero.stl")
    (tmp_path / "empty.stl").write_text("solid x\nendsolid x\n")
    with pytest.raises(MeshError, match="contains no triangles"):
        read_stl(tmp_path / "empty.stl")
    (tmp_path / "g.stl").write_text("hello world, not an stl\n" * 10)
    with pytest.raises(MeshError, match="not a readable ASCII STL.*line 1"):
        read_stl(tmp_path / "g.stl")
    (tmp_path / "r.stl").write_bytes(np.random.default_rng(0).bytes(1000))
    with pytest.raises(MeshError, match="not a readable STL file: not ASCII.*declares"):
        read_stl(tmp_path / "r.stl")
    (tmp_path / "bad.stl").write_text(ASCII_TETRA.replace("      vertex 0 0 1\n    endloop\n  endfacet\n  facet normal -1",
                                                          "    endloop\n  endfacet\n  facet normal -1"))
    with pytest.raises(MeshError, match="4 facets but 11 vertex lines"):
        read_stl(tmp_path / "bad.stl")
    (tmp_path / "open.stl").write_text(ASCII_TETRA.split("  facet normal 0.577")[0] + "endsolid\n")
    read_stl(tmp_path / "open.stl")
    with pytest.raises(MeshError, match="mesh 'open.stl' is open: 3 edges"):
        read_stl(tmp_path / "open.stl", require_closed=True)
    with pytest.raises(MeshError, match="empty"):
        write_stl(tmp_path / "x.stl", TriMesh(np.zeros((0, 3)), np.zeros((0, 3), int)))


# ------------------------------------------------------------- primitives
def test_box():
    m = box([0, 0, 0], [1, 2, 3])
    assert m.n_faces == 12 and m.is_closed() and m.is_consistently_oriented()
    assert m.volume() == pytest.approx(6.0)
    assert m.total_area() == pytest.approx(2 * (2 + 3 + 6))
    c = m.triangles.mean(axis=1) - [0.5, 1, 1.5]
    assert np.all(np.einsum("ij,ij->i", c, m.normals) > 0)
    assert box([0, 0, 0], [1, 2, 3], inward=True).volume() == pytest.approx(-6.0)
    with pytest.raises(ValueError):
        box([0, 0, 0], [1, 0, 1])


@pytest.mark.parametrize("axis", ["x", "y", "z", (1.0, 2.0, -0.5)])
def test_cylinder_closed_volume_normals(axis):
    r, L, n, c = 0.05, 0.3, 32, np.array([0.1, -0.2, 0.3])
    m = cylinder(r, L, n, axis=axis, center=c)
    m.check(require_closed=True)
    exact_polygon = 0.5 * n * r**2 * np.sin(2 * np.pi / n) * L
    assert m.volume() == pytest.approx(exact_polygon, rel=1e-12)
    a = np.eye(3)["xyz".index(axis)] if isinstance(axis, str) else np.array(axis) / np.linalg.norm(axis)
    cen = m.triangles.mean(axis=1) - c
    radial = cen - np.outer(cen @ a, a)
    side = np.abs(m.normals @ a) < 0.5
    assert np.count_nonzero(side) == 2 * n
    assert np.all(np.einsum("ij,ij->i", radial[side], m.normals[side]) > 0)
    np.testing.assert_allclose(np.abs(m.normals[~side] @ a), 1.0)
    assert np.all((m.normals[~side] @ a) * (cen[~side] @ a) > 0)
    lo, hi = m.bounds()
    np.testing.assert_allclose(0.5 * (lo + hi), c, atol=1e-12)
    chamber = cylinder(r, L, n, axis=axis, center=c, inward=True)
    chamber.check(require_closed=True, inward=True)
    np.testing.assert_allclose(chamber.normals, -m.normals)


def test_cylinder_volume_converges_and_open_tube():
    r, L = 0.1, 0.4
    errs = [abs(cylinder(r, L, n).volume() - np.pi * r**2 * L) / (np.pi * r**2 * L) for n in (8, 32, 128, 512)]
    assert all(e1 < e0 / 10 for e0, e1 in zip(errs, errs[1:]))  # O(1/n^2)
    assert errs[-1] < 1e-4
    tube = cylinder(r, L, 16, capped=False)
    assert tube.n_faces == 32 and not tube.is_closed() and tube.is_consistently_oriented()
    assert np.count_nonzero(tube.edges_use_count()[1] == 1) == 32
    with pytest.raises(ValueError, match="n_segments"):
        cylinder(r, L, 2)
    with pytest.raises(ValueError, match="radius"):
        cylinder(-r, L, 8)


def test_disk_plate_normals_and_area():
    n = np.array([1.0, -2.0, 0.5])
    d = disk(0.2, 64, center=(1, 2, 3), normal=n)
    np.testing.assert_allclose(d.normals, np.tile(n / np.linalg.norm(n), (64, 1)), atol=1e-12)
    assert d.total_area() == pytest.approx(0.5 * 64 * 0.04 * np.sin(2 * np.pi / 64))
    np.testing.assert_allclose(d.vertices[0], [1, 2, 3])
    d.check()
    p = plate(0.3, 0.1, center=(0, 0, 1), normal=(0, 0, -1), x_axis=(0, 1, 0))
    np.testing.assert_allclose(p.normals, [[0, 0, -1]] * 2)
    assert p.total_area() == pytest.approx(0.03)
    lo, hi = p.bounds()
    np.testing.assert_allclose(hi - lo, [0.1, 0.3, 0], atol=1e-15)  # size_x along global y
    np.testing.assert_allclose(hi + lo, [0, 0, 2])
    p.check()


def test_annulus_sector():
    m = annulus_sector(0.1, 0.3, 0.0, np.pi / 2, 90, center=(0, 0, 0), normal=(0, 0, 1))
    m.check()
    np.testing.assert_allclose(m.normals[:, 2], 1.0)
    exact = 0.5 * (0.3**2 - 0.1**2) * np.pi / 2
    assert m.total_area() == pytest.approx(exact, rel=1e-3)
    r = np.linalg.norm(m.vertices[:, :2], axis=1)
    assert r.min() == pytest.approx(0.1) and r.max() == pytest.approx(0.3)
    assert np.all(m.vertices[:, :2] >= -1e-15)  # first quadrant
    pie = annulus_sector(0.0, 1.0, 0.0, 2 * np.pi, 12, normal=(0, 1, 0))
    pie.check()
    assert pie.n_vertices == 13 and np.count_nonzero(pie.edges_use_count()[1] == 1) == 12
    ring = annulus_sector(0.5, 1.0, 0.0, 2 * np.pi, 12)
    ring.check()
    assert np.count_nonzero(ring.edges_use_count()[1] == 1) == 24  # inner + outer rims only
    with pytest.raises(ValueError):
        annulus_sector(0.5, 0.4, 0, 1, 4)


def test_orthonormal_frame():
    for n in ["x", "y", "z", (0.3, -0.1, 2.0), (1, 0, 0)]:
        F = orthonormal_frame(n)
        np.testing.assert_allclose(F @ F.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(F) == pytest.approx(1.0)
    np.testing.assert_array_equal(orthonormal_frame("z"), np.eye(3))
    with pytest.raises(ValueError):
        orthonormal_frame((0, 0, 1), x_axis=(0, 0, 2))


# ----------------------------------------------------- closest point on triangle
def independent_closest(p, a, b, c):
    """Plane projection if inside, else best of the three clamped segments."""
    n = np.cross(b - a, c - a)
    q = p - ((p - a) @ n) / (n @ n) * n
    T = np.stack([b - a, c - a], axis=1)
    v, w = np.linalg.lstsq(T, q - a, rcond=None)[0]
    if v >= 0 and w >= 0 and v + w <= 1:
        return q
    best = None
    for s0, s1 in [(a, b), (b, c), (c, a)]:
        d = s1 - s0
        t = np.clip((p - s0) @ d / (d @ d), 0, 1)
        cand = s0 + t * d
        if best is None or np.linalg.norm(p - cand) < np.linalg.norm(p - best):
            best = cand
    return best


def barycentric_samples(a, b, c, n=300):
    u, v = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    keep = u + v <= n
    u, v = u[keep] / n, v[keep] / n
    return a + u[:, None] * (b - a) + v[:, None] * (c - a)


def random_triangle(rng):
    while True:
        a, b, c = rng.normal(size=(3, 3))
        n = np.linalg.norm(np.cross(b - a, c - a))
        lmax = max(np.linalg.norm(b - a), np.linalg.norm(c - b), np.linalg.norm(a - c))
        if n > 0.05 * lmax**2:  # not too sliver-like for the sampling resolution
            return a, b, c


def test_closest_point_random_vs_brute_force():
    rng = np.random.default_rng(42)
    seen = set()
    for _ in range(40):
        a, b, c = random_triangle(rng)
        S = barycentric_samples(a, b, c)
        h = max(np.linalg.norm(b - a), np.linalg.norm(c - a)) / 300  # sample spacing
        for p in rng.normal(scale=1.5, size=(6, 3)):
            q, feat = closest_point_on_triangle(p, a, b, c)
            seen.add(feat)
            d = np.linalg.norm(p - q)
            d_brute = np.min(np.linalg.norm(S - p, axis=1))
            assert d <= d_brute + 1e-12
            assert d_brute - d <= h
            np.testing.assert_allclose(q, independent_closest(p, a, b, c), atol=1e-10)
    assert seen == set(range(7))


def region_points(a, b, c, rng, k=5):
    """Points built to lie in each Voronoi region, with the expected feature code."""
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n)
    out = []
    for _ in range(k):
        h = rng.uniform(-1, 1)
        # face interior
        u, v = rng.dirichlet([1, 1, 1])[:2]
        out.append((a + u * (b - a) + v * (c - a) + h * n, FEATURE_FACE))
        # edges: point on the edge pushed outward in-plane (away from the third corner)
        for (s0, s1, opp, code) in [(a, b, c, FEATURE_EDGE_AB), (b, c, a, FEATURE_EDGE_BC),
                                    (c, a, b, FEATURE_EDGE_CA)]:
            d = s1 - s0
            out_dir = np.cross(d, n)
            if out_dir @ (opp - s0) > 0:
                out_dir = -out_dir
            t = rng.uniform(0.05, 0.95)
            out.append((s0 + t * d + rng.uniform(0.01, 1) * out_dir + h * n, code))
        # vertices: inside the cone spanned by the two adjacent edge outward normals
        for (vtx, prev, nxt, code) in [(a, c, b, FEATURE_VERTEX_A), (b, a, c, FEATURE_VERTEX_B),
                                       (c, b, a, FEATURE_VERTEX_C)]:
            e1, e2 = nxt - vtx, prev - vtx
            o1, o2 = np.cross(e1, n), np.cross(e2, n)
            o1 = -o1 if o1 @ e2 > 0 else o1
            o2 = -o2 if o2 @ e1 > 0 else o2
            s = rng.uniform(0.05, 0.95)
            direction = s * o1 / np.linalg.norm(o1) + (1 - s) * o2 / np.linalg.norm(o2)
            out.append((vtx + rng.uniform(0.01, 1) * direction + h * n, code))
    return out


def test_closest_point_every_voronoi_region():
    rng = np.random.default_rng(7)
    for tri in [random_triangle(rng) for _ in range(30)] + [
        (np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0])),
        (np.zeros(3), np.array([4.0, 0, 0]), np.array([3.9, 0.2, 0])),  # obtuse, thin
    ]:
        a, b, c = tri
        for p, expected in region_points(a, b, c, rng):
            q, feat = closest_point_on_triangle(p, a, b, c)
            assert feat == expected
            np.testing.assert_allclose(q, independent_closest(p, a, b, c), atol=1e-10)
            if expected >= FEATURE_VERTEX_A:
                np.testing.assert_array_equal(q, [a, b, c][expected - FEATURE_VERTEX_A])


def test_closest_point_optimality_and_exact_cases():
    a, b, c = np.zeros(3), np.array([2.0, 0, 0]), np.array([0, 2.0, 0])
    q, f = closest_point_on_triangle([0.5, 0.5, 3.0], a, b, c)
    np.testing.assert_array_equal(q, [0.5, 0.5, 0.0])
    assert f == FEATURE_FACE
    q, f = closest_point_on_triangle([1.0, -1.0, 0.5], a, b, c)
    np.testing.assert_array_equal(q, [1.0, 0.0, 0.0])
    assert f == FEATURE_EDGE_AB
    q, f = closest_point_on_triangle([2.0, 2.0, 0.0], a, b, c)
    np.testing.assert_allclose(q, [1.0, 1.0, 0.0])
    assert f == FEATURE_EDGE_BC
    q, f = closest_point_on_triangle([-1.0, 1.0, 0.0], a, b, c)
    np.testing.assert_array_equal(q, [0.0, 1.0, 0.0])
    assert f == FEATURE_EDGE_CA
    assert closest_point_on_triangle([-1, -1, 0], a, b, c)[1] == FEATURE_VERTEX_A
    assert closest_point_on_triangle([3, -0.5, 0], a, b, c)[1] == FEATURE_VERTEX_B
    assert closest_point_on_triangle([-0.5, 3, 0], a, b, c)[1] == FEATURE_VERTEX_C
    # a point on the triangle is its own closest point
    p = np.array([0.3, 0.4, 0.0])
    np.testing.assert_allclose(closest_point_on_triangle(p, a, b, c)[0], p)
    # first-order optimality: p - q is orthogonal to the feature
    rng = np.random.default_rng(3)
    for p in rng.normal(scale=2, size=(200, 3)):
        q, f = closest_point_on_triangle(p, a, b, c)
        r = p - q
        if f == FEATURE_FACE:
            assert abs(r[0]) < 1e-12 and abs(r[1]) < 1e-12
        elif f in (FEATURE_EDGE_AB, FEATURE_EDGE_BC, FEATURE_EDGE_CA):
            s0, s1 = {1: (a, b), 2: (b, c), 3: (c, a)}[f]
            assert abs(r @ (s1 - s0)) < 1e-12


def test_closest_point_degenerate_triangle_raises():
    with pytest.raises(ValueError, match="degenerate"):
        closest_point_on_triangle(np.ones(3), np.zeros(3), np.array([1.0, 0, 0]), np.array([2.0, 0, 0]))
    with pytest.raises(ValueError, match="degenerate"):
        closest_point_on_triangle(np.ones(3), np.zeros(3), np.zeros(3), np.array([0, 1.0, 0]))


def test_closest_point_on_mesh():
    m = box([0, 0, 0], [1, 1, 1])
    q, f, feat, d = closest_point_on_mesh([0.5, 0.5, 1.7], m)
    np.testing.assert_allclose(q, [0.5, 0.5, 1.0])
    assert d == pytest.approx(0.7)
    np.testing.assert_allclose(m.normals[f], [0, 0, 1])
    q, f, feat, d = closest_point_on_mesh([2.0, 2.0, 2.0], m)
    np.testing.assert_allclose(q, [1, 1, 1])
    assert feat >= FEATURE_VERTEX_A and d == pytest.approx(np.sqrt(3))
