"""Output for ParaView (.vtu files, .pvd time series)."""

from .vtk import PvdCollection, write_bonds, write_mesh, write_particles

__all__ = ["PvdCollection", "write_bonds", "write_mesh", "write_particles"]
