"""Wall geometry: triangle meshes, STL I/O, primitives, closest-point reference."""

from .mesh import (
    DEGENERATE_REL_TOL,
    FEATURE_EDGE_AB,
    FEATURE_EDGE_BC,
    FEATURE_EDGE_CA,
    FEATURE_FACE,
    FEATURE_VERTEX_A,
    FEATURE_VERTEX_B,
    FEATURE_VERTEX_C,
    MeshError,
    TriMesh,
    closest_point_on_mesh,
    closest_point_on_triangle,
    read_stl,
    write_stl,
)
from .primitives import annulus_sector, box, cylinder, disk, orthonormal_frame, plate

__all__ = [
    "DEGENERATE_REL_TOL",
    "FEATURE_EDGE_AB",
    "FEATURE_EDGE_BC",
    "FEATURE_EDGE_CA",
    "FEATURE_FACE",
    "FEATURE_VERTEX_A",
    "FEATURE_VERTEX_B",
    "FEATURE_VERTEX_C",
    "MeshError",
    "TriMesh",
    "annulus_sector",
    "box",
    "closest_point_on_mesh",
    "closest_point_on_triangle",
    "cylinder",
    "disk",
    "orthonormal_frame",
    "plate",
    "read_stl",
    "write_stl",
]
