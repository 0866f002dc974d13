"""Simple wall meshes, in metres.

Closed shapes (:func:`box`, capped :func:`cylinder`) have outward normals and
positive volume unless ``inward=True`` (a chamber: normals face the particles
inside it). Flat shapes (:func:`disk`, :func:`plate`, :func:`annulus_sector`)
have every normal equal to the given unit ``normal``.

In-plane orientation of flat shapes: ``x_axis`` (projected onto the plane) is
the local x direction and angle 0; local y = normal x local x. Without
``x_axis`` the global axis least aligned with ``normal`` is projected.
"""

from __future__ import annotations

import numpy as np

from .mesh import TriMesh

__all__ = ["box", "cylinder", "disk", "plate", "annulus_sector", "orthonormal_frame"]

_AXES = {"x": 0, "y": 1, "z": 2}


def _vec3(name: str, v) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be 3 finite numbers, got {v!r}")
    return a


def _positive(name: str, x) -> float:
    x = float(x)
    if not (np.isfinite(x) and x > 0.0):
        raise ValueError(f"{name} must be positive and finite, got {x}")
    return x


def _n_segments(n) -> int:
    if int(n) != n or n < 3:
        raise ValueError(f"n_segments must be an integer >= 3, got {n!r}")
    return int(n)


def orthonormal_frame(normal, x_axis=None) -> np.ndarray:
    """Right-handed frame as rows ``(e1, e2, e3)`` with ``e3 = normal / |normal|``.

    ``normal`` may also be ``'x'``, ``'y'`` or ``'z'``; then the frame is the
    cyclic permutation of the global axes (for ``'z'`` the identity).
    ``e1`` is ``x_axis`` projected onto the plane normal to ``e3``.
    """
    if isinstance(normal, str):
        if normal not in _AXES:
            raise ValueError(f"axis must be 'x', 'y', 'z' or a 3-vector, got {normal!r}")
        k = _AXES[normal]
        eye = np.eye(3)
        frame = np.stack([eye[(k + 1) % 3], eye[(k + 2) % 3], eye[k]])
        if x_axis is None:
            return frame
        normal = frame[2]
    n = _vec3("normal", normal)
    nn = np.linalg.norm(n)
    if nn == 0.0:
        raise ValueError("normal must be non-zero")
    e3 = n / nn
    if x_axis is None:
        ref = np.eye(3)[int(np.argmin(np.abs(e3)))]
    else:
        ref = _vec3("x_axis", x_axis)
    e1 = ref - (ref @ e3) * e3
    l1 = np.linalg.norm(e1)
    if not l1 > 1e-12 * max(np.linalg.norm(ref), 1e-300):
        raise ValueError("x_axis must not be parallel to the normal")
    e1 /= l1
    e2 = np.cross(e3, e1)
    return np.stack([e1, e2, e3])


def _finish(vertices_local, faces, frame, center, inward, name) -> TriMesh:
    v = np.asarray(vertices_local, dtype=np.float64) @ frame + center
    f = np.asarray(faces, dtype=np.int64)
    if inward:
        f = f[:, ::-1]
    return TriMesh(v, f, name)


def box(lo, hi, inward: bool = False, name: str = "box") -> TriMesh:
    """Axis-aligned box between corners ``lo`` and ``hi`` [m]; 8 vertices, 12 faces."""
    lo = _vec3("lo", lo)
    hi = _vec3("hi", hi)
    if not np.all(hi > lo):
        raise ValueError(f"box needs hi > lo in every coordinate, got lo={lo}, hi={hi}")
    # vertex k has bits (x, y, z) = (k & 1, k >> 1 & 1, k >> 2 & 1)
    bits = np.array([[(k >> i) & 1 for i in range(3)] for k in range(8)], dtype=np.float64)
    v = lo + bits * (hi - lo)
    quads = [  # each counter-clockwise seen from outside
        (0, 2, 3, 1),  # z = lo
        (4, 5, 7, 6),  # z = hi
        (0, 1, 5, 4),  # y = lo
        (2, 6, 7, 3),  # y = hi
        (0, 4, 6, 2),  # x = lo
        (1, 3, 7, 5),  # x = hi
    ]
    f = []
    for q0, q1, q2, q3 in quads:
        f += [(q0, q1, q2), (q0, q2, q3)]
    return _finish(v, f, np.eye(3), np.zeros(3), inward, name)


def cylinder(
    radius: float,
    length: float,
    n_segments: int,
    axis="z",
    capped: bool = True,
    inward: bool = False,
    center=(0.0, 0.0, 0.0),
    name: str = "cylinder",
) -> TriMesh:
    """Cylinder of ``radius`` and ``length`` [m] about ``axis`` through ``center``.

    The side is a prism over a regular ``n_segments``-gon inscribed in the
    circle (volume ``n/2 r^2 sin(2 pi/n) L`` -> ``pi r^2 L``). ``axis`` is
    ``'x'``, ``'y'``, ``'z'`` or a 3-vector; the cylinder spans
    ``center +- length/2 * axis``. ``capped`` closes both ends with triangle
    fans; uncapped it is an open tube. ``inward=True`` reverses all normals
    (drum or chamber holding particles inside).
    """
    r = _positive("radius", radius)
    L = _positive("length", length)
    n = _n_segments(n_segments)
    c = _vec3("center", center)
    frame = orthonormal_frame(axis)
    th = 2.0 * np.pi * np.arange(n) / n
    ring = np.stack([r * np.cos(th), r * np.sin(th), np.zeros(n)], axis=1)
    bottom = ring + [0.0, 0.0, -0.5 * L]
    top = ring + [0.0, 0.0, 0.5 * L]
    v = [bottom, top]
    i = np.arange(n)
    j = (i + 1) % n
    f = [np.stack([i, j, n + j], 1), np.stack([i, n + j, n + i], 1)]
    if capped:
        v.append([[0.0, 0.0, -0.5 * L], [0.0, 0.0, 0.5 * L]])
        cb, ct = 2 * n, 2 * n + 1
        f.append(np.stack([np.full(n, cb), j, i], 1))
        f.append(np.stack([np.full(n, ct), n + i, n + j], 1))
    return _finish(np.concatenate(v), np.concatenate(f), frame, c, inward, name)


def disk(
    radius: float,
    n_segments: int,
    center=(0.0, 0.0, 0.0),
    normal=(0.0, 0.0, 1.0),
    x_axis=None,
    name: str = "disk",
) -> TriMesh:
    """Flat regular ``n_segments``-gon inscribed in a circle of ``radius`` [m],
    a fan about ``center``; all normals equal ``normal`` (unit)."""
    r = _positive("radius", radius)
    n = _n_segments(n_segments)
    c = _vec3("center", center)
    frame = orthonormal_frame(normal, x_axis)
    th = 2.0 * np.pi * np.arange(n) / n
    v = np.concatenate([[[0.0, 0.0, 0.0]], np.stack([r * np.cos(th), r * np.sin(th), 0 * th], 1)])
    i = np.arange(n)
    f = np.stack([np.zeros(n, np.int64), 1 + i, 1 + (i + 1) % n], 1)
    return _finish(v, f, frame, c, False, name)


def plate(
    size_x: float,
    size_y: float,
    center=(0.0, 0.0, 0.0),
    normal=(0.0, 0.0, 1.0),
    x_axis=None,
    name: str = "plate",
) -> TriMesh:
    """Rectangle ``size_x`` by ``size_y`` [m] centred on ``center``, two triangles,
    both with normal ``normal``; ``size_x`` runs along ``x_axis`` (projected)."""
    sx = _positive("size_x", size_x)
    sy = _positive("size_y", size_y)
    c = _vec3("center", center)
    frame = orthonormal_frame(normal, x_axis)
    hx, hy = 0.5 * sx, 0.5 * sy
    v = [[-hx, -hy, 0.0], [hx, -hy, 0.0], [hx, hy, 0.0], [-hx, hy, 0.0]]
    f = [[0, 1, 2], [0, 2, 3]]
    return _finish(v, f, frame, c, False, name)


def annulus_sector(
    r_inner: float,
    r_outer: float,
    angle_start_rad: float,
    angle_end_rad: float,
    n_segments: int,
    center=(0.0, 0.0, 0.0),
    normal=(0.0, 0.0, 1.0),
    x_axis=None,
    name: str = "annulus_sector",
) -> TriMesh:
    """Flat ring sector ``r_inner <= r <= r_outer`` [m], angles from
    ``angle_start_rad`` to ``angle_end_rad`` (counter-clockwise about ``normal``,
    0 along ``x_axis``), split into ``n_segments`` angular pieces; all normals
    equal ``normal``. ``r_inner = 0`` gives a pie slice (fan about the centre).
    A full turn (span 2 pi) gives an annulus or disk with the seam welded.
    Area -> (r_outer^2 - r_inner^2) * span / 2.
    """
    ri = float(r_inner)
    ro = _positive("r_outer", r_outer)
    if not (np.isfinite(ri) and 0.0 <= ri < ro):
        raise ValueError(f"need 0 <= r_inner < r_outer, got r_inner={ri}, r_outer={ro}")
    a0, a1 = float(angle_start_rad), float(angle_end_rad)
    span = a1 - a0
    if not (np.isfinite(span) and 0.0 < span <= 2.0 * np.pi * (1 + 1e-12)):
        raise ValueError(
            f"need 0 < angle_end_rad - angle_start_rad <= 2 pi, got {a0} .. {a1}"
        )
    if int(n_segments) != n_segments or n_segments < 1:
        raise ValueError(f"n_segments must be an integer >= 1, got {n_segments!r}")
    n = int(n_segments)
    c = _vec3("center", center)
    frame = orthonormal_frame(normal, x_axis)
    full = abs(span - 2.0 * np.pi) <= 1e-12 * 2.0 * np.pi
    if full and n < 3:
        raise ValueError("a full-turn annulus_sector needs n_segments >= 3")
    m = n if full else n + 1  # number of distinct angles
    th = a0 + span * np.arange(m) / n
    outer = np.stack([ro * np.cos(th), ro * np.sin(th), 0 * th], 1)
    k = np.arange(n)
    k1 = (k + 1) % m
    if ri == 0.0:
        v = np.concatenate([[[0.0, 0.0, 0.0]], outer])
        f = np.stack([np.zeros(n, np.int64), 1 + k, 1 + k1], 1)
    else:
        inner = np.stack([ri * np.cos(th), ri * np.sin(th), 0 * th], 1)
        v = np.concatenate([inner, outer])
        f = np.concatenate([np.stack([k, m + k, m + k1], 1), np.stack([k, m + k1, k1], 1)])
    return _finish(v, f, frame, c, False, name)
