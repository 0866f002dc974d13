"""ParaView output: particles, bonds and wall meshes as .vtu, time series as .pvd.

All files are VTK XML UnstructuredGrid (.vtu), binary (base64, zlib-compressed),
written through meshio. Positions are metres; name data arrays with their SI
unit (``velocity_m_s``, ``force_N``, ``normal_stress_Pa``) so a ParaView user
never has to guess.

* Particles: one "vertex" cell per particle, point data ``radius_m`` plus the
  given arrays. In ParaView: Glyph -> Sphere, Scale Array ``radius_m``, scale
  factor 2 (the sphere glyph has diameter 1).
* Bonds: one "line" cell per bond between the two particles' positions, cell
  data per bond (``intact`` 0/1, stresses ...).
* Walls: "triangle" cells, optional cell data per face.
* :class:`PvdCollection` lists the files of a run with their times so ParaView
  opens each series as one time-dependent object.

Data arrays: (N,) scalars, (N, k) k-component arrays ((N, 3) are vectors),
(N, 3, 3) tensors (stored as 9 components, row-major, which ParaView reads as a
tensor). bool arrays are stored as uint8 0/1 (VTK has no bool type); float16 as
float32; other int/uint/float dtypes are kept exactly.

meshio can neither write nor read a .vtu without cells (zero particles, or
zero bonds); such files are written directly here as a valid empty
UnstructuredGrid (0 points, 0 cells) that still declares every data array,
so that a time series whose first frame is empty keeps its arrays in ParaView.
"""

from __future__ import annotations

import math
import os
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

__all__ = ["write_particles", "write_bonds", "write_mesh", "PvdCollection"]

_VTK_TYPES = {
    np.dtype(np.float32): "Float32",
    np.dtype(np.float64): "Float64",
    np.dtype(np.int8): "Int8",
    np.dtype(np.int16): "Int16",
    np.dtype(np.int32): "Int32",
    np.dtype(np.int64): "Int64",
    np.dtype(np.uint8): "UInt8",
    np.dtype(np.uint16): "UInt16",
    np.dtype(np.uint32): "UInt32",
    np.dtype(np.uint64): "UInt64",
}


# ------------------------------------------------------------------ helpers
def _vtu_path(path) -> Path:
    p = Path(path)
    if p.suffix.lower() != ".vtu":
        raise ValueError(f"VTK unstructured grid files must end in .vtu, got '{p}'")
    return p


def _data_array(kind: str, name, arr, n: int, what: str) -> np.ndarray:
    """Validate one data array: first axis n, numeric; return a VTK-storable array."""
    if not isinstance(name, str) or not name or name != name.strip():
        raise ValueError(f"{kind} names must be non-empty strings without outer blanks, got {name!r}")
    a = np.asarray(arr)
    if a.dtype == np.bool_:
        a = a.astype(np.uint8)
    elif a.dtype == np.float16:
        a = a.astype(np.float32)
    if a.dtype.newbyteorder("=") not in _VTK_TYPES:
        raise ValueError(
            f"{kind}['{name}'] has dtype {a.dtype}; VTK stores only int, uint and float arrays"
        )
    a = a.astype(a.dtype.newbyteorder("="), copy=False)
    if a.ndim == 0 or a.shape[0] != n:
        got = "a scalar" if a.ndim == 0 else f"{a.shape[0]} entries along its first axis"
        raise ValueError(f"{kind}['{name}'] has {got}, but there are {n} {what}")
    if a.ndim == 3:
        a = a.reshape(n, -1)
    if a.ndim > 3:
        raise ValueError(f"{kind}['{name}'] has shape {a.shape}; use (N,), (N, k) or (N, 3, 3)")
    if a.ndim == 2 and a.shape[1] == 0:
        raise ValueError(f"{kind}['{name}'] has zero components per entry")
    return np.ascontiguousarray(a)


def _data_dict(kind: str, data, n: int, what: str, reserved=()) -> dict[str, np.ndarray]:
    out = {}
    for name, arr in (data or {}).items():
        if name in reserved:
            raise ValueError(f"{kind}['{name}'] clashes with the array this writer adds itself")
        out[name] = _data_array(kind, name, arr, n, what)
    return out


def _positions(positions) -> np.ndarray:
    x = np.asarray(positions, dtype=np.float64)
    if x.size == 0:
        x = x.reshape(0, 3)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3) [m], got {x.shape}")
    return np.ascontiguousarray(x)


def _index_array(name: str, idx, n_points: int) -> np.ndarray:
    a = np.asarray(idx)
    if a.size == 0:
        return np.zeros(0, np.int64)
    if a.ndim != 1:
        raise ValueError(f"{name} must be a 1-D index array, got shape {a.shape}")
    if not np.issubdtype(a.dtype, np.integer):
        raise ValueError(f"{name} must hold integer particle indices, got dtype {a.dtype}")
    a = a.astype(np.int64)
    bad = (a < 0) | (a >= n_points)
    if np.any(bad):
        raise ValueError(
            f"{name} has {int(np.count_nonzero(bad))} indices outside 0..{n_points - 1}, "
            f"first {int(a[np.flatnonzero(bad)[0]])}"
        )
    return a


def _atomic_write(path: Path, write_to) -> Path:
    """Write via a temporary file in the same folder, then rename over ``path``,
    so that a reader (ParaView) never sees a half-written file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = str(path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}"))
    try:
        write_to(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    return path


def _write_vtu(path: Path, points, cell_type: str, cells, point_data, cell_data) -> Path:
    import meshio

    if len(cells) == 0:
        return _atomic_write(path, lambda tmp: _write_empty_vtu(tmp, point_data, cell_data))
    mesh = meshio.Mesh(
        points,
        [(cell_type, cells)],
        point_data=point_data,
        cell_data={k: [v] for k, v in cell_data.items()},
    )
    return _atomic_write(
        path, lambda tmp: meshio.write(tmp, mesh, file_format="vtu", binary=True, compression="zlib")
    )


def _write_empty_vtu(path, point_data, cell_data) -> None:
    root = ET.Element(
        "VTKFile",
        type="UnstructuredGrid",
        version="0.1",
        byte_order="LittleEndian" if sys.byteorder == "little" else "BigEndian",
    )
    piece = ET.SubElement(
        ET.SubElement(root, "UnstructuredGrid"), "Piece", NumberOfPoints="0", NumberOfCells="0"
    )

    def declare(parent, name, a):
        el = ET.SubElement(parent, "DataArray", type=_VTK_TYPES[a.dtype], Name=name, format="ascii")
        if a.ndim == 2:
            el.set("NumberOfComponents", str(a.shape[1]))
        el.text = ""

    pd = ET.SubElement(piece, "PointData")
    for k, a in point_data.items():
        declare(pd, k, a)
    cd = ET.SubElement(piece, "CellData")
    for k, a in cell_data.items():
        declare(cd, k, a)
    declare(ET.SubElement(piece, "Points"), "Points", np.zeros((0, 3)))
    cells = ET.SubElement(piece, "Cells")
    declare(cells, "connectivity", np.zeros(0, np.int64))
    declare(cells, "offsets", np.zeros(0, np.int64))
    declare(cells, "types", np.zeros(0, np.uint8))
    ET.indent(root)
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)


# ------------------------------------------------------------------ writers
def write_particles(path, positions, radii, point_data: dict | None = None) -> Path:
    """Write particles to a .vtu file, one vertex cell per particle.

    Parameters
    ----------
    path : output file, must end in .vtu (folders are created).
    positions : (N, 3) centres [m].
    radii : (N,) radii [m], stored as point data ``radius_m``.
    point_data : name -> (N,) or (N, k) or (N, 3, 3) array, e.g.
        ``{"velocity_m_s": v, "force_N": f, "id": ids}``.

    Zero particles give a valid empty file. Raises ValueError when an array's
    length is not N (the message names the array).
    """
    path = _vtu_path(path)
    x = _positions(positions)
    n = len(x)
    r = np.asarray(radii, dtype=np.float64)
    if r.shape != (n,):
        raise ValueError(f"radii must have shape ({n},) to match positions, got {r.shape}")
    pd = {"radius_m": r}
    pd.update(_data_dict("point_data", point_data, n, "particles", reserved=("radius_m",)))
    cells = np.arange(n, dtype=np.int64).reshape(-1, 1)
    return _write_vtu(path, x, "vertex", cells, pd, {})


def write_bonds(
    path, positions, bond_i, bond_j, cell_data: dict | None = None
) -> Path:
    """Write bonds to a .vtu file, one line cell per bond ``bond_i[k] -- bond_j[k]``.

    Parameters
    ----------
    path : output file, must end in .vtu.
    positions : (N, 3) particle centres [m] (the file's points).
    bond_i, bond_j : (B,) particle indices of each bond's two ends.
    cell_data : name -> (B,) or (B, k) array, e.g. ``{"intact": intact.astype(np.int8),
        "normal_stress_Pa": sn, "shear_stress_Pa": ss}``.

    Zero bonds give a valid empty file (0 points, 0 cells). Raises ValueError for
    mismatched lengths (naming the array) or indices out of range.
    """
    path = _vtu_path(path)
    x = _positions(positions)
    i = _index_array("bond_i", bond_i, len(x))
    j = _index_array("bond_j", bond_j, len(x))
    if len(i) != len(j):
        raise ValueError(f"bond_i has {len(i)} entries but bond_j has {len(j)}")
    nb = len(i)
    cd = _data_dict("cell_data", cell_data, nb, "bonds")
    if nb == 0:
        x = x[:0]
    return _write_vtu(path, x, "line", np.stack([i, j], axis=1), {}, cd)


def write_mesh(path, mesh_or_vertices_faces, cell_data: dict | None = None) -> Path:
    """Write a wall surface to a .vtu file with triangle cells.

    Parameters
    ----------
    path : output file, must end in .vtu.
    mesh_or_vertices_faces : a :class:`model.geometry.TriMesh`, or a pair
        ``(vertices (V, 3) [m], faces (F, 3) int)``.
    cell_data : name -> (F,) or (F, k) array per face, e.g. ``{"wear_m": w}``.
    """
    path = _vtu_path(path)
    if hasattr(mesh_or_vertices_faces, "vertices") and hasattr(mesh_or_vertices_faces, "faces"):
        v, f = mesh_or_vertices_faces.vertices, mesh_or_vertices_faces.faces
    else:
        try:
            v, f = mesh_or_vertices_faces
        except (TypeError, ValueError):
            raise ValueError(
                "mesh_or_vertices_faces must be a TriMesh or a (vertices, faces) pair"
            ) from None
    v = _positions(v)
    f = np.asarray(f)
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise ValueError(f"faces must have shape (F, 3) with F > 0, got {f.shape}")
    if not np.issubdtype(f.dtype, np.integer):
        raise ValueError(f"faces must hold integer vertex indices, got dtype {f.dtype}")
    f = f.astype(np.int64)
    if f.min() < 0 or f.max() >= len(v):
        raise ValueError(f"faces refer to vertex indices outside 0..{len(v) - 1}")
    cd = _data_dict("cell_data", cell_data, len(f), "faces")
    return _write_vtu(path, v, "triangle", f, {}, cd)


# --------------------------------------------------------------- collections
class PvdCollection:
    """A ParaView .pvd time series: ``add(time_s, file)`` for each written file,
    then ``save()`` (any number of times, e.g. after every output step).

    File paths are stored relative to the .pvd file's folder, so an output
    folder can be moved as a whole. Entries are listed in time order (ties:
    ``part``, then insertion order). ``part`` numbers several files that make
    up one time step (ParaView then shows them as blocks of one dataset).
    """

    def __init__(self, path):
        p = Path(path)
        if p.suffix.lower() != ".pvd":
            raise ValueError(f"ParaView collection files must end in .pvd, got '{p}'")
        self.path = p
        self._entries: list[tuple[float, int, str]] = []

    def __len__(self) -> int:
        return len(self._entries)

    def add(self, time_s: float, file_path, part: int = 0) -> None:
        """Register ``file_path`` (a .vtu written or to be written) at ``time_s`` [s].

        A relative ``file_path`` is taken relative to the current working
        directory (as ``open`` would); the .pvd stores it relative to its own folder.
        A repeated ``(time_s, part)`` replaces the earlier entry (a snapshot written again
        at the same time, e.g. the final state of a run that stopped on a snapshot time,
        supersedes it). Raises ValueError for a non-finite time.
        """
        t = float(time_s)
        if not math.isfinite(t):
            raise ValueError(f"time_s must be finite, got {time_s!r}")
        if int(part) != part or part < 0:
            raise ValueError(f"part must be a non-negative integer, got {part!r}")
        part = int(part)
        self._entries = [e for e in self._entries if not (e[0] == t and e[1] == part)]
        self._entries.append((t, part, os.path.abspath(file_path)))

    @property
    def entries(self) -> list[tuple[float, int, str]]:
        """``(time_s, part, path relative to the .pvd folder)`` in file order."""
        base = os.path.abspath(self.path.parent)
        out = sorted(self._entries, key=lambda e: (e[0], e[1]))
        return [(t, p, os.path.relpath(f, base).replace(os.sep, "/")) for t, p, f in out]

    def save(self) -> Path:
        """Write (or rewrite, atomically) the .pvd file; returns its path."""
        root = ET.Element("VTKFile", type="Collection", version="0.1", byte_order="LittleEndian")
        coll = ET.SubElement(root, "Collection")
        for t, part, rel in self.entries:
            ET.SubElement(coll, "DataSet", timestep=repr(t), group="", part=str(part), file=rel)
        ET.indent(root)
        tree = ET.ElementTree(root)
        return _atomic_write(
            self.path, lambda tmp: tree.write(tmp, encoding="utf-8", xml_declaration=True)
        )
