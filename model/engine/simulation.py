"""The Python face of the engine: build a system, step it, read observables, checkpoint.

    sim = Simulation(materials, gravity=(0, 0, -9.81))
    sim.add_particles(xyz, radius, "astragalus")
    sim.bond_touching(gap_ratio=1.05, bond=BondParameters(...))
    sim.add_plane("floor", point=(0, 0, 0), normal=(0, 0, 1), material="steel")
    sim.run(10_000)

All units SI. State lives in numpy arrays on the object (jax-md style records, but mutable
so the numba kernels write in place); the kernels are in ``model.engine.core``.
"""
import json
import math
import warnings
import time as _time
from dataclasses import dataclass, asdict

import numpy as np

from model.engine import core
from model.engine.geometry_kernels import bin_triangles, rotor_reach_of
from model.engine.neighbour import build_pairs, build_reverse
from model.engine.timestep import BOND_FRACTION, stable_time_step
from model.validation import ParameterError, check_range, positive, non_negative

CHECKPOINT_VERSION = 1
# below this many active particles a step is too short to share: the parallel regions' start
# and join costs more than the work, so runs use one thread unless Simulation.threads is set
# below this many active particles one thread is faster (parallel start-up costs more than
# the work); the hammer mill at 1,114 elements runs 1.78x faster on 2 threads than on 1
PARALLEL_MIN_PARTICLES = 1000
WALL_PARAMS = 14  # per wall: plane normal | cylinder radius, half length, inside, opening |
#                   rotor hub, hammers and their angles' cos, sin, its reach


class SimulationUnstable(RuntimeError):
    """The run produced NaN or runaway kinetic energy; the last good state was restored."""


@dataclass(frozen=True)
class BondParameters:
    """Parallel-bond parameters (the paper's A-E)."""
    normal_stiffness_per_area_N_m3: float
    shear_stiffness_per_area_N_m3: float
    critical_normal_stress_Pa: float
    critical_shear_stress_Pa: float
    bond_radius_m: float

    def check(self, particle_radius_m=None):
        positive("normal_stiffness_per_area_N_m3", self.normal_stiffness_per_area_N_m3, "N/m^3")
        positive("shear_stiffness_per_area_N_m3", self.shear_stiffness_per_area_N_m3, "N/m^3")
        positive("critical_normal_stress_Pa", self.critical_normal_stress_Pa, "Pa")
        positive("critical_shear_stress_Pa", self.critical_shear_stress_Pa, "Pa")
        hi = math.inf if particle_radius_m is None else 2.0 * particle_radius_m
        check_range("bond_radius_m", self.bond_radius_m, 0.0, hi, lo_open=True, unit="m")
        return self


@dataclass
class Wall:
    name: str
    kind: str  # plane | cylinder | mesh | rotor
    material: str
    index: int
    mesh: object = None


def _rotation_to(axis):
    """A rotation matrix whose third column is the unit vector ``axis``."""
    z = np.asarray(axis, float)
    z = z / np.linalg.norm(z)
    a = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
    x = np.cross(a, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.column_stack([x, y, z])


class Simulation:
    def __init__(self, materials, gravity=(0.0, 0.0, 0.0), skin_ratio=0.2, local_damping=0.0,
                 track_energy=False, ke_limit_J=None, check_every=100):
        self.materials = materials
        self.gravity = np.asarray(gravity, float)
        if self.gravity.shape != (3,):
            raise ParameterError("gravity must be a 3-vector in m/s^2")
        self.skin_ratio = check_range("skin_ratio", skin_ratio, 0.0, 2.0, lo_open=True)
        self.local_damping = check_range("local_damping", local_damping, 0.0, 1.0, hi_open=True)
        self.track_energy = bool(track_energy)
        self.ke_limit_J = ke_limit_J
        self.check_every = int(check_every)
        self.threads = None  # None: automatic (1 below PARALLEL_MIN_PARTICLES, else numba's)
        self.bond_fraction = BOND_FRACTION  # share of the bonds' Verlet limit in the time step
        self.cull_walls = True  # skip walls out of a particle's reach (exact; False: test all)
        self.record_impacts = False  # log every impact (take_impacts): for breakage laws
        self.impacts_lost = 0
        self.time_s = 0.0
        self.step = 0
        self.dt = None
        self.rebuilds = 0
        self.energy = np.zeros(core.N_ENERGY)
        z3 = np.zeros((0, 3))
        self.pos, self.vel, self.omega = z3.copy(), z3.copy(), z3.copy()
        self.quat = np.zeros((0, 4))
        self.force, self.torque = z3.copy(), z3.copy()
        # optional constant external force per particle (N), added to gravity each step;
        # its work goes to the ledger's external_work_J
        self.external_force = z3.copy()
        self.radius = np.zeros(0)
        self.mass = np.zeros(0)
        self.inertia = np.zeros(0)
        self.mat = np.zeros(0, np.int32)
        self.active = np.zeros(0, np.uint8)
        self.cluster = np.zeros(0, np.int32)
        self._init_bonds()
        self.walls = []
        self.wall_type = np.zeros(0, np.int32)
        self.wall_mat = np.zeros(0, np.int32)
        self.wall_origin = np.zeros((0, 3))
        self.wall_R = np.zeros((0, 3, 3))
        self.wall_vel = np.zeros((0, 3))
        self.wall_omega = np.zeros((0, 3))
        self.wall_param = np.zeros((0, WALL_PARAMS))
        self._prepared = False
        self._stable = None

    # ------------------------------------------------------------------ particles
    def add_particles(self, positions, radii, material, density_kg_m3=None, velocities=None,
                      cluster=0):
        """Add spheres; returns their indices. Density defaults to the material's."""
        pos = np.atleast_2d(np.asarray(positions, float))
        n = pos.shape[0]
        if pos.shape[1] != 3:
            raise ParameterError("positions must be an (n, 3) array in m")
        r = np.broadcast_to(np.asarray(radii, float), (n,)).copy()
        if n and (not np.all(np.isfinite(pos))):
            raise ParameterError("positions contain NaN or inf")
        if n and r.min() <= 0:
            raise ParameterError(f"particle radius = {r.min()} m is outside the allowed range (0, inf) m")
        k = self.materials.index(material)
        rho = self.materials.materials[k].density_kg_m3 if density_kg_m3 is None else \
            positive("density_kg_m3", density_kg_m3, "kg/m^3")
        m = rho * 4.0 / 3.0 * np.pi * r ** 3
        v = np.zeros((n, 3)) if velocities is None else np.broadcast_to(
            np.asarray(velocities, float), (n, 3)).copy()
        start = self.pos.shape[0]
        self.pos = np.vstack([self.pos, pos])
        self.vel = np.vstack([self.vel, v])
        self.omega = np.vstack([self.omega, np.zeros((n, 3))])
        q = np.zeros((n, 4))
        q[:, 0] = 1.0
        self.quat = np.vstack([self.quat, q])
        self.force = np.vstack([self.force, np.zeros((n, 3))])
        self.torque = np.vstack([self.torque, np.zeros((n, 3))])
        self.external_force = np.vstack([self.external_force, np.zeros((n, 3))])
        self.radius = np.concatenate([self.radius, r])
        self.mass = np.concatenate([self.mass, m])
        self.inertia = np.concatenate([self.inertia, 0.4 * m * r ** 2])
        self.mat = np.concatenate([self.mat, np.full(n, k, np.int32)])
        self.active = np.concatenate([self.active, np.ones(n, np.uint8)])
        self.cluster = np.concatenate([self.cluster, np.broadcast_to(
            np.asarray(cluster, np.int32), (n,))]).astype(np.int32)
        self._prepared = False
        self._stable = None
        return np.arange(start, start + n)

    def set_radii(self, radii):
        """Change particle radii keeping each particle's density (used by packing by
        radius growth); the neighbour list is rebuilt and contact history cleared."""
        r = np.broadcast_to(np.asarray(radii, float), (self.n_particles,)).copy()
        if r.min() <= 0:
            raise ParameterError(f"particle radius = {r.min()} m is outside the allowed range (0, inf) m")
        rho = self.mass / (4.0 / 3.0 * np.pi * self.radius ** 3)
        self.radius = r
        self.mass = rho * 4.0 / 3.0 * np.pi * r ** 3
        self.inertia = 0.4 * self.mass * r ** 2
        self._prepared = False
        self._pairs_n = -1
        self._stable = None

    def scale_rotational_inertia(self, factor, indices=None):
        """Multiply the moments of inertia of ``indices`` (default all) by ``factor`` >= 1.

        Rotational inertia scaling: the rotational bond modes (omega^2 = K_r / I) slow down by
        sqrt(factor), lifting their time-step limit; translation, contact and bond forces are
        untouched, angular momentum and the energy ledger use the scaled inertia consistently.
        It changes the dynamics of spin (slower spin-up, slower bending oscillation), so a
        scenario using it must show that its results move less than their scatter."""
        f = float(factor)
        if not (math.isfinite(f) and f >= 1.0):
            raise ParameterError(f"rotational inertia factor = {factor} is outside the allowed "
                                 "range [1, inf)")
        idx = np.arange(self.n_particles) if indices is None else np.asarray(indices, np.int64)
        self.inertia[idx] *= f
        self._stable = None
        return f

    @property
    def n_particles(self):
        return self.pos.shape[0]

    def deactivate(self, indices):
        """Remove particles from the simulation (they keep their last state, frozen)."""
        idx = np.asarray(indices, dtype=np.int64)
        self.active[idx] = 0
        self.vel[idx] = 0.0
        self.omega[idx] = 0.0
        self.force[idx] = 0.0
        self.torque[idx] = 0.0
        if self.bond_i.size:
            gone = (self.active[self.bond_i] == 0) | (self.active[self.bond_j] == 0)
            self.bond_intact[gone] = 0

    # ------------------------------------------------------------------ capture zone
    def set_capture_zone(self, origin, e1, e2, radius_m, centre_rad, half_span_rad, band_ratio,
                         half_length_m=math.inf, mark=False):
        """A screen in a cylinder wall (the zone of ``capture_zone``), checked by the engine
        after every step's drift: an active particle with no intact bond in its band is
        taken out (as ``deactivate``) at that step; ``take_captured()`` lists them. With
        ``mark`` every active particle in the band is only noted (its last step there) and
        stays; ``take_captured()`` then lists the visitors. A scenario with a screen can
        then run long calls instead of checking between short ones."""
        self.capture_zone = capture_zone(origin, e1, e2, radius_m, centre_rad, half_span_rad,
                                         band_ratio, half_length_m, mark)
        self._capture_arrays()

    def clear_capture_zone(self):
        self.capture_zone = np.zeros(0)

    def _capture_arrays(self):
        """The capture zone's arrays, for states of earlier versions or grown particle sets."""
        if getattr(self, "capture_zone", None) is None:
            self.capture_zone = np.zeros(0)
        if self.capture_zone.shape[0] == core.CAPTURE_PARAMS - 1:   # before the mark mode
            self.capture_zone = np.r_[self.capture_zone, core.CAPTURE_TAKE_FREE]
        n = self.n_particles
        cs = getattr(self, "captured_step", None)
        if cs is None or cs.shape != (n,):
            old = cs if cs is not None else np.zeros(0, np.int64)
            self.captured_step = np.full(n, -1, np.int64)
            self.captured_step[:min(n, old.shape[0])] = old[:n]

    def take_captured(self):
        """Indices of the particles the capture zone took out (or, a marking zone, that
        visited it) since the last call (by step, then index) and their (last) step
        numbers."""
        self._capture_arrays()
        last = getattr(self, "_captured_taken", -1)
        idx = np.flatnonzero(self.captured_step > last)
        steps = self.captured_step[idx]
        order = np.lexsort((idx, steps))
        if idx.size:
            self._captured_taken = int(steps.max())
        return idx[order], steps[order]

    # ------------------------------------------------------------------ bonds
    def _init_bonds(self):
        self.bond_i = np.zeros(0, np.int32)
        self.bond_j = np.zeros(0, np.int32)
        self.bond_intact = np.zeros(0, np.uint8)
        for name in ("rb", "kn", "ks", "sc", "tc", "fn", "mn", "sigma", "tau"):
            setattr(self, f"bond_{name}", np.zeros(0))
        self.bond_fs = np.zeros((0, 3))
        self.bond_mb = np.zeros((0, 3))
        self.bond_nrm = np.zeros((0, 3))
        self.bond_break_time = np.zeros(0)
        self.bond_break_mode = np.zeros(0, np.int8)

    def add_bonds(self, pairs, bond: BondParameters, strength_factors=None):
        """Bond the given (i, j) pairs. Forces start at zero: the creation length is the
        stress-free length. ``strength_factors`` (per bond) scale both critical stresses."""
        pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        if pairs.size and (pairs.min() < 0 or pairs.max() >= self.n_particles):
            raise ParameterError("bond pair index outside the particle range")
        if np.any(pairs[:, 0] == pairs[:, 1]):
            raise ParameterError("a particle cannot be bonded to itself")
        rmin = self.radius[pairs].min() if pairs.size else None
        bond.check(rmin)
        i = pairs.min(axis=1)
        j = pairs.max(axis=1)
        nb = i.size
        f = np.ones(nb) if strength_factors is None else np.asarray(strength_factors, float)
        if f.shape != (nb,) or (nb and f.min() <= 0):
            raise ParameterError("strength_factors must be one positive number per bond")
        d = self.pos[i] - self.pos[j]
        nrm = d / np.linalg.norm(d, axis=1)[:, None]
        self.bond_i = np.concatenate([self.bond_i, i]).astype(np.int32)
        self.bond_j = np.concatenate([self.bond_j, j]).astype(np.int32)
        self.bond_intact = np.concatenate([self.bond_intact, np.ones(nb, np.uint8)])
        self.bond_rb = np.concatenate([self.bond_rb, np.full(nb, bond.bond_radius_m)])
        self.bond_kn = np.concatenate([self.bond_kn, np.full(nb, bond.normal_stiffness_per_area_N_m3)])
        self.bond_ks = np.concatenate([self.bond_ks, np.full(nb, bond.shear_stiffness_per_area_N_m3)])
        self.bond_sc = np.concatenate([self.bond_sc, bond.critical_normal_stress_Pa * f])
        self.bond_tc = np.concatenate([self.bond_tc, bond.critical_shear_stress_Pa * f])
        for name in ("fn", "mn", "sigma", "tau"):
            setattr(self, f"bond_{name}", np.concatenate([getattr(self, f"bond_{name}"), np.zeros(nb)]))
        self.bond_fs = np.vstack([self.bond_fs, np.zeros((nb, 3))])
        self.bond_mb = np.vstack([self.bond_mb, np.zeros((nb, 3))])
        self.bond_nrm = np.vstack([self.bond_nrm, nrm])
        self.bond_break_time = np.concatenate([self.bond_break_time, np.full(nb, -1.0)])
        self.bond_break_mode = np.concatenate([self.bond_break_mode, np.zeros(nb, np.int8)])
        self._sort_bonds()
        self._prepared = False
        self._stable = None
        return nb

    def _sort_bonds(self):
        order = np.lexsort((self.bond_j, self.bond_i))
        for name in ("i", "j", "intact", "rb", "kn", "ks", "sc", "tc", "fn", "mn", "sigma",
                     "tau", "fs", "mb", "nrm", "break_time", "break_mode"):
            setattr(self, f"bond_{name}", np.ascontiguousarray(getattr(self, f"bond_{name}")[order]))

    def pairs_within(self, gap_ratio, indices=None):
        """(i, j) pairs whose centre distance is below gap_ratio * (r_i + r_j)."""
        from scipy.spatial import cKDTree
        check_range("gap_ratio", gap_ratio, 1.0, 2.0)
        idx = np.arange(self.n_particles) if indices is None else np.asarray(indices)
        tree = cKDTree(self.pos[idx])
        rmax = self.radius[idx].max()
        cand = tree.query_pairs(2 * rmax * gap_ratio, output_type="ndarray")
        if cand.size == 0:
            return np.zeros((0, 2), np.int64)
        a, b = idx[cand[:, 0]], idx[cand[:, 1]]
        d = np.linalg.norm(self.pos[a] - self.pos[b], axis=1)
        keep = d < gap_ratio * (self.radius[a] + self.radius[b])
        return np.column_stack([a[keep], b[keep]])

    def bond_touching(self, gap_ratio, bond: BondParameters, indices=None, strength_factors=None):
        """Bond every pair closer than gap_ratio * (r_i + r_j); returns the bond count."""
        pairs = self.pairs_within(gap_ratio, indices)
        if callable(strength_factors):
            strength_factors = strength_factors(len(pairs))
        return self.add_bonds(pairs, bond, strength_factors)

    @property
    def n_bonds(self):
        return self.bond_i.shape[0]

    @property
    def n_intact_bonds(self):
        return int(self.bond_intact.sum())

    # ------------------------------------------------------------------ walls
    def _add_wall(self, name, kind, code, material, origin, R, param, mesh=None):
        if any(w.name == name for w in self.walls):
            raise ParameterError(f"wall {name!r} is defined twice")
        k = self.materials.index(material)
        self.walls.append(Wall(name, kind, material, len(self.walls), mesh))
        self.wall_type = np.append(self.wall_type, np.int32(code)).astype(np.int32)
        self.wall_mat = np.append(self.wall_mat, np.int32(k)).astype(np.int32)
        self.wall_origin = np.vstack([self.wall_origin, np.asarray(origin, float)[None]])
        self.wall_R = np.concatenate([self.wall_R, np.asarray(R, float)[None]])
        self.wall_vel = np.vstack([self.wall_vel, np.zeros((1, 3))])
        self.wall_omega = np.vstack([self.wall_omega, np.zeros((1, 3))])
        p = np.zeros(WALL_PARAMS)
        p[:len(param)] = param
        self.wall_param = np.vstack([self.wall_param, p[None]])
        self._prepared = False
        self._stable = None
        return self.walls[-1]

    def add_plane(self, name, point, normal, material, one_way=False):
        """Infinite plane through ``point``; particles live on the side ``normal`` points to.

        ``one_way``: a check valve (a feed flap): it stops a sphere coming at it from the
        normal side and lets everything else through (no contact from the other side, none
        while a sphere moves away from it). Energy stored in a contact when it ends this way
        is dissipated, never returned: it can only take energy out."""
        n = np.asarray(normal, float)
        if np.linalg.norm(n) == 0:
            raise ParameterError(f"wall {name!r}: normal must be non-zero")
        return self._add_wall(name, "plane", 0, material, point, np.eye(3),
                              (*(n / np.linalg.norm(n)), 1.0 if one_way else 0.0))

    def add_cylinder(self, name, center, axis, radius_m, length_m=math.inf, inside=True,
                     material="steel", opening_direction=None, opening_width_m=0.0,
                     opening_length_m=math.inf, opening_offset_m=0.0):
        """Analytic cylinder; ``inside=True`` keeps particles inside it.

        An opening (a window cut through the wall, e.g. where a feed chute joins a
        chamber) is the wall's intersection with a prism along ``opening_direction`` (a
        vector perpendicular to the axis, from the axis towards the window),
        ``opening_width_m`` wide across it and ``opening_length_m`` long along the axis
        (centred on ``center``); ``opening_offset_m`` moves the prism's middle plane across
        (towards axis x opening_direction), so a vertical chute beside the top of a
        horizontal drum is ``opening_direction`` up with an offset. The wall has no
        contact where its contact point lies inside the window; close the window's edges
        with other walls (the chute's)."""
        positive(f"{name}.radius_m", radius_m, "m")
        positive(f"{name}.length_m", length_m, "m")
        R = _rotation_to(axis)
        if opening_direction is not None:
            check_range(f"{name}.opening_width_m", opening_width_m, 0.0, 2.0 * radius_m,
                        lo_open=True, hi_open=True, unit="m")
            check_range(f"{name}.opening_offset_m", opening_offset_m,
                        -radius_m + 0.5 * opening_width_m, radius_m - 0.5 * opening_width_m,
                        unit="m")
            positive(f"{name}.opening_length_m", opening_length_m, "m")
            d = np.asarray(opening_direction, float)
            z = R[:, 2]
            d = d - (d @ z) * z
            if not np.all(np.isfinite(d)) or np.linalg.norm(d) < 1e-9:
                raise ParameterError(f"wall {name!r}: opening_direction must be a non-zero "
                                     f"vector perpendicular to the axis")
            x = d / np.linalg.norm(d)  # body x: the window's centre; body y across it
            R = np.column_stack([x, np.cross(z, x), z])
            param = (radius_m, 0.5 * length_m, 1.0 if inside else 0.0,
                     0.5 * opening_width_m, 0.5 * opening_length_m, opening_offset_m)
        else:
            param = (radius_m, 0.5 * length_m, 1.0 if inside else 0.0)
        return self._add_wall(name, "cylinder", 1, material, center, R, param)

    def add_mesh(self, name, mesh, material, origin=(0.0, 0.0, 0.0), solid=False):
        """Triangle mesh given in world coordinates at t = 0; it moves rigidly about
        ``origin`` (set_wall_motion). A mesh touches a sphere from either side of a
        triangle. ``solid``: the mesh is closed with outward normals and bounds a solid
        (a hammer, a plate), so a sphere whose centre has been pushed past a face (less
        than its radius into the solid) is pushed back out along that face's normal, as
        deep as its radius plus the distance passed (a two-sided mesh would pull it on into
        the solid, and a plate only a diameter thick would then hold it inside)."""
        v = np.asarray(mesh.vertices, float)
        f = np.asarray(mesh.faces, np.int64)
        if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
            raise ParameterError(f"wall {name!r}: mesh needs (V, 3) vertices and (F, 3) faces")
        if not np.all(np.isfinite(v)):
            raise ParameterError(f"wall {name!r}: mesh vertices contain NaN or inf")
        body = v - np.asarray(origin, float)  # body frame = world frame shifted to origin at t = 0
        if solid not in (True, False):
            raise ParameterError(f"wall {name!r}: solid = {solid!r}; allowed: true, false")
        return self._add_wall(name, "mesh", 2, material, origin, np.eye(3), (1.0 if solid else 0.0,),
                              mesh=(body, f))

    def add_rotor(self, name, hub_radius_m, hub_width_m, hammer_count, first_hammer_rad,
                  hammer_inner_radius_m, hammer_outer_radius_m, hammer_width_m,
                  hammer_thickness_m, material, origin=(0.0, 0.0, 0.0), axis=(0.0, 1.0, 0.0),
                  mesh=None):
        """Analytic hammer rotor: a hub (solid cylinder about ``axis`` through ``origin``,
        flat ends) and ``hammer_count`` equally spaced rectangular hammers (solid boxes
        from ``hammer_inner_radius_m`` to ``hammer_outer_radius_m`` from the axis,
        ``hammer_width_m`` along it, ``hammer_thickness_m`` across), the first at
        ``first_hammer_rad`` from the body x axis; it turns rigidly about ``origin``
        (set_wall_motion). Each solid contacts on its own, as the parts of a merged mesh
        do; the contact search costs a few solids per particle instead of a search over
        triangles, and particles farther from the axis than its reach are culled at each
        neighbour rebuild however it turns. ``mesh`` (world coordinates at t = 0): its
        surface for pictures (VTK), not used for contacts."""
        positive(f"{name}.hub_radius_m", hub_radius_m, "m")
        positive(f"{name}.hub_width_m", hub_width_m, "m")
        if int(hammer_count) != hammer_count or not 0 <= hammer_count <= 64:
            raise ParameterError(f"{name}.hammer_count = {hammer_count!r} must be an integer "
                                 f"in [0, 64]")
        positive(f"{name}.hammer_outer_radius_m", hammer_outer_radius_m, "m")
        check_range(f"{name}.hammer_inner_radius_m", hammer_inner_radius_m, 0.0,
                    hammer_outer_radius_m, hi_open=True, unit="m")
        positive(f"{name}.hammer_width_m", hammer_width_m, "m")
        positive(f"{name}.hammer_thickness_m", hammer_thickness_m, "m")
        y = np.asarray(axis, float)
        if y.shape != (3,) or not np.all(np.isfinite(y)) or np.linalg.norm(y) == 0:
            raise ParameterError(f"wall {name!r}: axis must be a non-zero 3-vector")
        y = y / np.linalg.norm(y)          # body y: the axis; body x: world x across it
        x = np.array([1.0, 0.0, 0.0]) - y[0] * y
        if np.linalg.norm(x) < 1e-6:
            x = np.array([0.0, 0.0, 1.0]) - y[2] * y
        x /= np.linalg.norm(x)
        R = np.column_stack([x, y, np.cross(x, y)])
        vis = None
        if mesh is not None:
            v = np.asarray(mesh.vertices, float) - np.asarray(origin, float)
            vis = (v @ R, np.asarray(mesh.faces, np.int64))
        p = (float(hub_radius_m), 0.5 * hub_width_m, float(hammer_count),
             float(first_hammer_rad), float(hammer_inner_radius_m),
             float(hammer_outer_radius_m), 0.5 * hammer_width_m, 0.5 * hammer_thickness_m,
             math.cos(first_hammer_rad), math.sin(first_hammer_rad),
             math.cos(2 * math.pi / max(1, hammer_count)),
             math.sin(2 * math.pi / max(1, hammer_count)))
        return self._add_wall(name, "rotor", 3, material, origin, R, p + rotor_reach_of(p),
                              mesh=vis)

    def wall(self, name):
        for w in self.walls:
            if w.name == name:
                return w
        raise ParameterError(f"unknown wall {name!r}; defined: {', '.join(w.name for w in self.walls)}")

    def set_wall_motion(self, name, velocity_m_s=None, angular_velocity_rad_s=None):
        """Prescribe the wall's translation velocity and its angular velocity about its origin."""
        w = self.wall(name).index
        if velocity_m_s is not None:
            self.wall_vel[w] = np.asarray(velocity_m_s, float)
        if angular_velocity_rad_s is not None:
            self.wall_omega[w] = np.asarray(angular_velocity_rad_s, float)

    def wall_force(self, name):
        """Force (N) the particles exert on the wall in the last step."""
        self._ensure_prepared()
        return self._wall_force[self.wall(name).index].copy()

    def wall_torque(self, name):
        """Torque (N m) about the wall's origin exerted by the particles in the last step."""
        self._ensure_prepared()
        return self._wall_torque[self.wall(name).index].copy()

    def wall_impulse(self, name):
        self._ensure_prepared()
        return self._wall_impulse[self.wall(name).index].copy()

    def wall_angular_impulse(self, name):
        self._ensure_prepared()
        return self._wall_angular_impulse[self.wall(name).index].copy()

    def _build_mesh_grids(self):
        rmax = self.radius.max() if self.n_particles else 1e-3
        tris, lo, cell, dims, off, starts, lists = [], [], [], [], [], [], []
        ntri = 0
        ncell_total = 0
        for w in self.walls:
            if w.kind != "mesh":
                lo.append(np.zeros(3))
                cell.append(1.0)
                dims.append(np.zeros(3, np.int64))
                off.append(0)
                continue
            v, f = w.mesh
            t = v[f]  # body-frame triangles
            bmin = t.min(axis=(0, 1)) - rmax
            bmax = t.max(axis=(0, 1)) + rmax
            edge = np.linalg.norm(t[:, 1] - t[:, 0], axis=1).mean()
            h = max(2.0 * rmax, 0.5 * edge)
            while np.prod(np.ceil((bmax - bmin) / h)) > 2_000_000:
                h *= 1.25
            d = np.maximum(1, np.ceil((bmax - bmin) / h)).astype(np.int64)
            st, lst = bin_triangles(np.ascontiguousarray(t, dtype=float), bmin, float(h), d,
                                    float(rmax))
            base = sum(len(l) for l in lists)
            starts.append(st + base)
            lists.append(lst + ntri)
            tris.append(_with_normals(t))
            lo.append(bmin)
            cell.append(h)
            dims.append(d)
            off.append(ncell_total)
            ncell_total += int(np.prod(d)) + 1
            ntri += len(t)
        self._tri = np.concatenate(tris) if tris else np.zeros((0, 4, 3))
        self._grid_lo = np.array(lo, float).reshape(-1, 3)
        self._grid_cell = np.array(cell, float)
        self._grid_dims = np.array(dims, np.int64).reshape(-1, 3)
        self._grid_off = np.array(off, np.int64)
        self._cell_start = np.concatenate(starts) if starts else np.zeros(1, np.int64)
        self._cell_tris = np.concatenate(lists) if lists else np.zeros(0, np.int64)
        is_mesh = np.array([w.kind == "mesh" for w in self.walls], np.uint8)
        self._cell_near = core.mesh_cell_near(self._cell_start, self._grid_dims,
                                              self._grid_off, is_mesh)

    # ------------------------------------------------------------------ time step
    def stable_time_step(self, impact_speed_m_s=1.0, bond_fraction=None):
        self.material_tables = self.materials.tables()
        f = self.bond_fraction if bond_fraction is None else bond_fraction
        return stable_time_step(self, impact_speed_m_s, f)

    def set_time_step(self, dt_s=None, impact_speed_m_s=1.0, bond_fraction=None):
        """Set dt; None takes the stable value. A dt above the stable one is refused.
        ``bond_fraction``: share of the bonds' Verlet limit (default 0.15; kept for later
        stable-step estimates of this simulation)."""
        if bond_fraction is not None:
            from model.engine.timestep import check_bond_fraction
            self.bond_fraction = check_bond_fraction(bond_fraction)
        crit = self.stable_time_step(impact_speed_m_s)
        self._stable = crit
        if dt_s is None:
            self.dt = crit["stable_s"]
        else:
            dt = positive("dt_s", dt_s, "s")
            if dt > crit["stable_s"] * (1 + 1e-9):
                gov = min((v, k) for k, v in crit.items() if k != "stable_s")[1]
                raise ParameterError(
                    f"dt_s = {dt:.3e} s is above the stable time step {crit['stable_s']:.3e} s "
                    f"(governed by {gov}); use dt_s <= {crit['stable_s']:.3e}")
            self.dt = dt
        return self.dt

    # ------------------------------------------------------------------ stepping
    def _ensure_prepared(self):
        if self._prepared:
            return
        if self.n_particles == 0:
            raise ParameterError("the simulation has no particles")
        self.material_tables = self.materials.tables()
        self._build_mesh_grids()
        nw = len(self.walls)
        self._wall_force = np.zeros((nw, 3))
        self._wall_torque = np.zeros((nw, 3))
        self._wall_impulse = getattr(self, "_wall_impulse", np.zeros((nw, 3)))
        self._wall_angular_impulse = getattr(self, "_wall_angular_impulse", np.zeros((nw, 3)))
        if self._wall_impulse.shape != (nw, 3):
            self._wall_impulse = np.zeros((nw, 3))
            self._wall_angular_impulse = np.zeros((nw, 3))
        hist = getattr(self, "wall_hist", None)
        if hist is None or hist.shape[:2] != (self.n_particles, nw):
            self.wall_hist = np.zeros((self.n_particles, nw, HIST_WIDTH))
        self._upgrade_history()
        n = self.n_particles
        self.skin = self.skin_ratio * self.radius[self.active.astype(bool)].max() \
            if self.active.any() else 1e-3
        if not hasattr(self, "pair_j") or getattr(self, "_pairs_n", -1) != n:
            self._rebuild_pairs(keep_history=False)
        self._update_wall_reach()
        self._prepared = True
        if self.dt is None:
            self.set_time_step()
        self._compute_forces()

    def _rebuild_pairs(self, keep_history=True):
        from model.engine.neighbour import transfer_history
        start, pj, pi = build_pairs(self.pos, self.radius, self.active, self.skin)
        if keep_history and hasattr(self, "pair_j"):
            self.pair_hist = transfer_history(self.pair_start, self.pair_j, self.pair_hist,
                                              start, pj, pi)
        else:
            self.pair_hist = np.zeros((pj.shape[0], HIST_WIDTH))
        self.pair_start, self.pair_j, self.pair_i = start, pj, pi
        self.rev_start, self.rev_pair = build_reverse(self.n_particles, pj)
        self.x_ref = self.pos.copy()
        self._pairs_n = self.n_particles
        if hasattr(self, "_grid_lo"):
            self._update_wall_reach()

    def _update_wall_reach(self):
        """Which walls each particle may touch before the next rebuild (core.wall_reach)."""
        n, nw = self.n_particles, len(self.walls)
        if getattr(self, "wall_near", None) is None or self.wall_near.shape != (n,):
            self.wall_near = np.full(n, -1, np.int64)
        if getattr(self, "wall_ref", None) is None or self.wall_ref.shape != (nw, 12):
            self.wall_ref = np.zeros((nw, 12))
        core.wall_reach(self.pos, self.radius, self.active,
                        self.skin if getattr(self, "cull_walls", True) else -1.0, self.wall_type,
                        self.wall_origin, self.wall_R, self.wall_param, self._grid_lo,
                        self._grid_cell, self._grid_dims, self._grid_off, self._cell_start, self._cell_near,
                        self.wall_near, self.wall_ref)

    def _args(self):
        return (self.pos, self.vel, self.omega, self.quat, self.force, self.torque, self.radius,
                self.mass, self.inertia, self.mat, self.active, self.x_ref,
                self.pair_start, self.pair_j, self.pair_i, self.pair_hist, self.rev_start,
                self.rev_pair,
                self.bond_i, self.bond_j, self.bond_intact, self.bond_rb, self.bond_kn,
                self.bond_ks, self.bond_sc, self.bond_tc, self.bond_fn, self.bond_fs,
                self.bond_mn, self.bond_mb, self.bond_nrm, self.bond_sigma, self.bond_tau,
                self.bond_break_time, self.bond_break_mode,
                self.wall_type, self.wall_mat, self.wall_origin, self.wall_R, self.wall_vel,
                self.wall_omega, self.wall_param, self._tri, self._grid_lo, self._grid_cell,
                self._grid_dims, self._grid_off, self._cell_start, self._cell_tris,
                self._cell_near, self.wall_hist, self._wall_force, self._wall_torque,
                self._wall_impulse, self._wall_angular_impulse)

    def _compute_forces(self):
        """Forces at the current state without advancing history (dt = 0 in the laws)."""
        E, G, C, MU, MUR = self.material_tables
        n = self.n_particles
        npair = self.pair_j.shape[0]
        nw = len(self.walls)
        pf, pti, ptj, pe = (np.zeros((npair, 3)) for _ in range(4))
        live, bstart, brev_start, brev = core.live_bonds(n, self.bond_i, self.bond_j,
                                                          self.bond_intact)
        nl = live.shape[0]
        bf, bti, btj = (np.zeros((nl, 3)) for _ in range(3))
        be = np.zeros(nl)
        hist = self.pair_hist.copy()
        core.pair_forces(0.0, self.pos, self.vel, self.omega, self.force, self.torque,
                         self.radius, self.mass,
                         self.inertia, self.mat, self.active, self.pair_start, self.pair_i,
                         self.pair_j, hist,
                         pf, pti, ptj, pe, E, G, C, MU, MUR, False, False, np.zeros(0))
        bstate = [a.copy() for a in (self.bond_intact, self.bond_fn, self.bond_fs, self.bond_mn,
                                     self.bond_mb, self.bond_nrm, self.bond_break_time,
                                     self.bond_break_mode)]
        core.bond_forces(0.0, self.time_s, self.pos, self.vel, self.omega, self.radius,
                         self.bond_i, self.bond_j, bstate[0], self.bond_rb, self.bond_kn,
                         self.bond_ks, self.bond_sc, self.bond_tc, bstate[1], bstate[2],
                         bstate[3], bstate[4], bstate[5], self.bond_sigma, self.bond_tau,
                         bstate[6], bstate[7], live, bstart, bf, bti, btj, be)
        wf = np.zeros((core.N_CHUNKS, nw, 3))
        wt = np.zeros((core.N_CHUNKS, nw, 3))
        ech = np.zeros((core.N_CHUNKS, core.N_ENERGY))
        whist = self.wall_hist.copy()
        core.gather_kick(0.0, self.pos, self.vel, self.omega, self.radius, self.mass,
                         self.inertia, self.mat, self.active, self.force, self.torque,
                         self.pair_start, self.rev_start, self.rev_pair, pf, pti, ptj, pe,
                         bstart, brev_start, brev, bf, bti, btj, be,
                         self.wall_type, self.wall_mat, self.wall_origin, self.wall_R,
                         self.wall_vel, self.wall_omega, self.wall_param, self._tri,
                         self._grid_lo, self._grid_cell, self._grid_dims, self._grid_off,
                         self._cell_start, self._cell_tris, whist, E, G, C, MU, MUR,
                         self.gravity, self.external_force, self.local_damping, False, wf, wt,
                         ech, False, np.full(n, -1, np.int64), np.zeros(nw, np.uint8),
                         False, np.zeros(0), self.pair_i, self.pair_j, *_no_impact_log(), 0,
                         *core.no_fused_jobs())
        self._wall_force[:] = wf.sum(axis=0)
        self._wall_torque[:] = wt.sum(axis=0)

    _STATE = ("pos", "vel", "omega", "quat", "force", "torque", "active", "x_ref", "pair_start",
              "pair_j", "pair_i", "pair_hist", "rev_start", "rev_pair", "bond_intact", "bond_fn",
              "bond_fs", "bond_mn", "bond_mb", "bond_nrm", "bond_sigma", "bond_tau",
              "bond_break_time", "bond_break_mode", "wall_origin", "wall_R", "wall_vel",
              "wall_omega", "wall_hist", "wall_near", "wall_ref", "_wall_force", "_wall_torque", "_wall_impulse",
              "_wall_angular_impulse", "energy", "external_force", "captured_step")

    # ------------------------------------------------------------------ impact log
    def _upgrade_history(self):
        """Contact history of a state saved before the contact flag (3 columns): add the
        flag, 1 where the pair overlaps now (or the wall history is non-zero), so that a
        resumed run logs no impact for contacts that were already on."""
        ph = getattr(self, "pair_hist", None)
        if ph is not None and ph.shape[1] < HIST_WIDTH:
            on = np.zeros(len(ph))
            if len(ph):
                d = np.linalg.norm(self.pos[self.pair_i] - self.pos[self.pair_j], axis=1)
                on = (d < self.radius[self.pair_i] + self.radius[self.pair_j]).astype(float)
            self.pair_hist = np.concatenate([ph, on[:, None]], axis=1)
        wh = getattr(self, "wall_hist", None)
        if wh is not None and wh.ndim == 3 and wh.shape[2] < HIST_WIDTH:
            on = np.any(wh != 0.0, axis=2).astype(float)
            self.wall_hist = np.concatenate([wh, on[:, :, None]], axis=2)

    def _impact_buffers(self):
        per_chunk = -(-max(self.n_particles, 1) // core.N_CHUNKS)
        cap = 256 + 32 * per_chunk
        b = getattr(self, "_impact_log", None)
        if b is None or b[1].shape[1] != cap:
            b = (np.zeros(core.N_CHUNKS, np.int64), np.zeros((core.N_CHUNKS, cap, 3), np.int64),
                 np.zeros((core.N_CHUNKS, cap, 2)))
            self._impact_log = b
        return b

    def _impact_room(self):
        """Free rows a chunk's log must keep for one more step: 8 impacts per particle."""
        return 8 * -(-max(self.n_particles, 1) // core.N_CHUNKS)

    def _collect_impacts(self, log):
        n_ch, ints, flts = log
        cap = ints.shape[1]
        lost = int(np.maximum(n_ch - cap, 0).sum())
        if lost:
            self.impacts_lost += lost
            warnings.warn(f"{lost} impacts were not logged (a chunk's log of {cap} rows "
                          f"overflowed within one step)", RuntimeWarning, stacklevel=3)
        m = np.minimum(n_ch, cap)
        if m.sum() == 0:
            return
        sel = np.concatenate([np.arange(c * cap, c * cap + m[c]) for c in range(len(m)) if m[c]])
        i3 = ints.reshape(-1, 3)[sel]
        f2 = flts.reshape(-1, 2)[sel]
        pend = getattr(self, "_impacts_pending", None)
        if pend is None:
            pend = self._impacts_pending = []
        t = self.time_s + (i3[:, 0] - self.step) * self.dt  # before this call's steps count
        pend.append((i3.copy(), f2.copy(), t))

    def take_impacts(self):
        """The impacts logged since the last call (``record_impacts = True``), in order of
        step, then particle: a dict of arrays ``step``, ``time_s`` (end of that step),
        ``particle``, ``partner`` (the other particle, or -1 - wall index; ``partner_name``
        gives the wall's name), ``approach_speed_m_s`` (normal approach speed when the
        contact starts) and ``specific_energy_J_kg`` (0.5 u^2, u the particle's approach
        speed in the centre-of-mass frame of the pair: all of it against a wall, m_j / (m_i +
        m_j) of it against particle j). Each particle of a colliding pair gets its own row."""
        pend = getattr(self, "_impacts_pending", None) or []
        self._impacts_pending = []
        if pend:
            i3 = np.concatenate([a for a, _, _ in pend])
            f2 = np.concatenate([b for _, b, _ in pend])
            t = np.concatenate([c for _, _, c in pend])
        else:
            i3 = np.zeros((0, 3), np.int64)
            f2 = np.zeros((0, 2))
            t = np.zeros(0)
        order = np.lexsort((i3[:, 1], i3[:, 0]))  # stable: a particle's own order kept
        i3, f2, t = i3[order], f2[order], t[order]
        return dict(step=i3[:, 0], time_s=t, particle=i3[:, 1],
                    partner=i3[:, 2], approach_speed_m_s=f2[:, 0],
                    specific_energy_J_kg=f2[:, 1])

    def partner_name(self, partner):
        """'particle' for partner >= 0, else the wall's name."""
        return "particle" if partner >= 0 else self.walls[-1 - int(partner)].name

    def _snapshot(self):
        return {k: getattr(self, k).copy() for k in self._STATE}, (self.time_s, self.step, self.rebuilds)

    def _restore(self, snap):
        arrays, (t, s, r) = snap
        for k, v in arrays.items():
            setattr(self, k, v)
        self.time_s, self.step, self.rebuilds = t, s, r

    def run(self, nsteps, chunk_steps=1000, callback=None, progress=False, desc="DEM"):
        """Advance ``nsteps`` steps. ``callback(sim)`` runs after every chunk; returning
        True stops the run early. On NaN or runaway energy the state before the failing
        chunk is restored and SimulationUnstable is raised."""
        self._ensure_prepared()
        nsteps = int(nsteps)
        if nsteps < 0:
            raise ParameterError(f"nsteps = {nsteps} is outside the allowed range [0, inf)")
        E, G, C, MU, MUR = self.material_tables
        ext = np.ascontiguousarray(self.external_force, dtype=float)
        if ext.shape != self.pos.shape or not np.all(np.isfinite(ext)):
            raise ParameterError("external_force must be a finite (n_particles, 3) array in N")
        self.external_force = ext
        ke_limit = self.ke_limit_J if self.ke_limit_J is not None else math.inf
        bar = None
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=nsteps, desc=desc, unit="step", mininterval=1.0)
        left = nsteps
        import numba
        prev_threads = numba.get_num_threads()
        n_act = int(self.active.sum())
        threads = self.threads or (1 if n_act < PARALLEL_MIN_PARTICLES else prev_threads)
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
        self._upgrade_history()
        self._capture_arrays()
        rec = bool(getattr(self, "record_impacts", False))
        log = self._impact_buffers() if rec else _no_impact_log()
        try:
            while left > 0:
                k = min(chunk_steps, left)
                snap = self._snapshot()
                log[0][:] = 0
                t_call = _time.perf_counter()
                out = core.run_steps(k, self.dt, self.time_s, self.skin, self.check_every,
                                     ke_limit, *self._args(), E, G, C, MU, MUR, self.gravity,
                                     self.external_force, self.local_damping,
                                     self.track_energy, self.energy, self.wall_near, self.wall_ref,
                                     bool(getattr(self, "cull_walls", True)), rec, *log,
                                     self._impact_room(), self.step, self.capture_zone,
                                     self.captured_step)
                # wall seconds inside the time-step kernels (the rest of a scenario's run
                # is its own Python: make bench reports both)
                self.engine_wall_s = getattr(self, "engine_wall_s", 0.0) + _time.perf_counter() - t_call
                self.engine_calls = getattr(self, "engine_calls", 0) + 1
                status, done, reb, t = out[:4]
                (self.pair_start, self.pair_j, self.pair_i, self.pair_hist, self.rev_start,
                 self.rev_pair) = out[4:]
                if rec and status == core.STATUS_OK:
                    self._collect_impacts(log)
                self.step += done
                self.time_s = t
                self.rebuilds += reb
                left -= done
                if bar is not None:
                    bar.update(done)
                if status != core.STATUS_OK:
                    what = {core.STATUS_NONFINITE: "non-finite positions or velocities",
                            core.STATUS_TOO_FAST: "a particle moved more than its radius in "
                                                  "one step",
                            }.get(status, f"kinetic energy above the limit {ke_limit:.3g} J")
                    bad_step = self.step
                    self._restore(snap)
                    raise SimulationUnstable(
                        f"run stopped at step {bad_step} (t = {t:.6g} s): {what}. The state "
                        f"at step {self.step} (t = {self.time_s:.6g} s) was restored; "
                        f"dt = {self.dt:.3e} s, stable estimate "
                        f"{(self._stable or {}).get('stable_s', float('nan')):.3e} s")
                if callback is not None and callback(self):
                    break
        finally:
            numba.set_num_threads(prev_threads)
            if bar is not None:
                bar.close()
        return self

    # ------------------------------------------------------------------ observables
    def kinetic_energy(self):
        a = self.active.astype(bool)
        return float(0.5 * np.sum(self.mass[a] * np.sum(self.vel[a] ** 2, axis=1))
                     + 0.5 * np.sum(self.inertia[a] * np.sum(self.omega[a] ** 2, axis=1)))

    def stored_energy(self):
        """(contact elastic J, bond elastic J, wall contact elastic J)."""
        self._ensure_prepared()
        E, G, C, MU, MUR = self.material_tables
        ec, eb = core.stored_energy(self.pos, self.radius, self.mass, self.active, self.pair_i,
                                    self.pair_j, self.pair_hist, self.mat, E, G,
                                    self.bond_intact, self.bond_rb, self.bond_kn, self.bond_ks,
                                    self.bond_fn, self.bond_fs, self.bond_mn, self.bond_mb)
        ew = 0.0
        for w in self.walls:
            if w.kind == "plane":
                n = self.wall_R[w.index] @ self.wall_param[w.index, :3]
                dist = (self.pos - self.wall_origin[w.index]) @ n
                delta = self.radius - dist
                # as the contact kernel: no contact from behind (one way: none behind it)
                lo = 0.0 if self.wall_param[w.index, 3] > 0.5 else -1.0
                delta[dist <= lo * self.radius] = 0.0
            elif w.kind == "cylinder":
                b = (self.pos - self.wall_origin[w.index]) @ self.wall_R[w.index]
                rho = np.hypot(b[:, 0], b[:, 1])
                rc = self.wall_param[w.index, 0]
                delta = self.radius - (rc - rho if self.wall_param[w.index, 2] > 0.5 else rho - rc)
                delta[np.abs(b[:, 2]) > self.wall_param[w.index, 1]] = 0.0
                hw, hl = self.wall_param[w.index, 3], self.wall_param[w.index, 4]
                if hw > 0:  # no contact inside the opening (contact point in the window)
                    off = self.wall_param[w.index, 5]
                    win = (b[:, 0] > 0) & \
                        (np.abs(rc * b[:, 1] / np.maximum(rho, 1e-300) - off) < hw) & \
                        (np.abs(b[:, 2]) < hl)
                    delta[win] = 0.0
            else:
                continue  # meshes: not included (use planes for ledger tests)
            sel = (delta > 0) & (self.active > 0)
            Es = E[self.mat[sel], self.wall_mat[w.index]]
            Gs = G[self.mat[sel], self.wall_mat[w.index]]
            d = delta[sel]
            r = self.radius[sel]
            ew += float(np.sum(8.0 / 15.0 * Es * np.sqrt(r) * d ** 2.5))
            St = 8.0 * Gs * np.sqrt(r * d)
            ew += float(np.sum(0.5 * St * np.sum(self.wall_hist[sel, w.index, :3] ** 2, axis=1)))
        return float(ec), float(eb), ew

    def energy_ledger(self):
        """Energy ledger (J): kinetic, stored, dissipated, work in, and the balance error.
        Needs ``track_energy=True`` from the start of the run."""
        ec, eb, ew = self.stored_energy()
        e = dict(zip(core.ENERGY_NAMES, self.energy.tolist()))
        gpot = -float(np.sum(self.mass[self.active > 0] * (self.pos[self.active > 0] @ self.gravity)))
        led = dict(kinetic_J=self.kinetic_energy(), contact_elastic_J=ec, bond_elastic_J=eb,
                   wall_contact_elastic_J=ew, **e)
        led["dissipated_J"] = (e["contact_damping_J"] + e["friction_J"] + e["rolling_friction_J"]
                               + e["local_damping_J"] + e["bond_breakage_J"])
        led["stored_J"] = ec + eb + ew
        led["work_in_J"] = e["wall_work_J"] + e["gravity_work_J"] + e["external_work_J"]
        led["gravity_potential_J"] = gpot
        return led

    def fragments(self):
        """Fragment id per particle: connected components of intact bonds (active only)."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components
        n = self.n_particles
        ok = self.bond_intact.astype(bool)
        g = coo_matrix((np.ones(ok.sum()), (self.bond_i[ok], self.bond_j[ok])), shape=(n, n))
        _, lab = connected_components(g, directed=False)
        lab = lab.astype(np.int64)
        lab[self.active == 0] = -1
        return lab

    def contact_count(self):
        d = np.linalg.norm(self.pos[self.pair_i] - self.pos[self.pair_j], axis=1)
        return int(np.sum(d < self.radius[self.pair_i] + self.radius[self.pair_j]))

    # ------------------------------------------------------------------ checkpoints
    _STATIC = ("radius", "mass", "inertia", "mat", "cluster", "bond_i", "bond_j", "bond_rb",
               "bond_kn", "bond_ks", "bond_sc", "bond_tc", "wall_type", "wall_mat", "wall_param",
               "capture_zone")

    def save_checkpoint(self, path):
        """Write the complete state (npz): a run resumed from it continues bit for bit."""
        self._ensure_prepared()
        self._capture_arrays()
        arrays = {k: getattr(self, k) for k in self._STATE + self._STATIC}
        for w in self.walls:
            if w.mesh is not None:   # meshes, and a rotor's picture
                arrays[f"mesh_{w.index}_vertices"] = w.mesh[0]
                arrays[f"mesh_{w.index}_faces"] = w.mesh[1]
        meta = dict(version=CHECKPOINT_VERSION, time_s=self.time_s, step=self.step,
                    rebuilds=self.rebuilds, dt=self.dt, skin_ratio=self.skin_ratio,
                    captured_taken=int(getattr(self, "_captured_taken", -1)),
                    bond_fraction=self.bond_fraction,
                    local_damping=self.local_damping, track_energy=self.track_energy,
                    ke_limit_J=self.ke_limit_J, check_every=self.check_every,
                    gravity=self.gravity.tolist(),
                    walls=[dict(name=w.name, kind=w.kind, material=w.material) for w in self.walls],
                    materials=dict(
                        materials={m.name: dict(youngs_modulus_Pa=m.youngs_modulus_Pa,
                                                poisson_ratio=m.poisson_ratio,
                                                density_kg_m3=m.density_kg_m3)
                                   for m in self.materials.materials},
                        interactions=[dict(pair=sorted(k) if len(k) == 2 else [next(iter(k))] * 2,
                                           **asdict(v)) for k, v in self.materials.interactions.items()],
                        restitution_mode=self.materials.restitution_mode))
        tmp = str(path) + ".tmp.npz"
        np.savez(tmp, meta=np.array(json.dumps(meta)), **arrays)
        import os
        os.replace(tmp, path)

    @classmethod
    def load_checkpoint(cls, path):
        from model.materials import MaterialTable
        z = np.load(path, allow_pickle=False)
        meta = json.loads(str(z["meta"]))
        if meta["version"] != CHECKPOINT_VERSION:
            raise ValueError(f"checkpoint version {meta['version']} is not {CHECKPOINT_VERSION}")
        md = meta["materials"]
        mt = MaterialTable.from_dict(md, md.get("restitution_mode", "exact"))
        sim = cls(mt, gravity=meta["gravity"], skin_ratio=meta["skin_ratio"],
                  local_damping=meta["local_damping"], track_energy=meta["track_energy"],
                  ke_limit_J=meta["ke_limit_J"], check_every=meta["check_every"])
        for k in cls._STATE + cls._STATIC:
            if k in ("wall_near", "wall_ref", "captured_step", "capture_zone") and k not in z.files:
                continue  # written before wall culling / capture zones: made on loading
            setattr(sim, k, np.array(z[k]))
        if sim.wall_param.shape[1] < WALL_PARAMS:  # written before cylinder openings, rotors
            sim.wall_param = np.pad(sim.wall_param, ((0, 0), (0, WALL_PARAMS - sim.wall_param.shape[1])))
            for k, w in enumerate(meta["walls"]):  # or before the rotors stored their reach
                if w["kind"] == "rotor":
                    sim.wall_param[k, 12:14] = rotor_reach_of(sim.wall_param[k])
        sim.walls = []
        for k, w in enumerate(meta["walls"]):
            mesh = (np.array(z[f"mesh_{k}_vertices"]), np.array(z[f"mesh_{k}_faces"])) \
                if f"mesh_{k}_vertices" in z.files else None
            sim.walls.append(Wall(w["name"], w["kind"], w["material"], k, mesh))
        sim.time_s, sim.step, sim.rebuilds, sim.dt = meta["time_s"], meta["step"], meta["rebuilds"], meta["dt"]
        sim._captured_taken = int(meta.get("captured_taken", -1))
        sim.bond_fraction = meta.get("bond_fraction", BOND_FRACTION)
        sim._pairs_n = sim.n_particles
        saved = {k: getattr(sim, k).copy() for k in ("force", "torque", "_wall_force", "_wall_torque")}
        sim._prepare_from_checkpoint()
        for k, v in saved.items():
            setattr(sim, k, v)
        return sim

    def _prepare_from_checkpoint(self):
        self.material_tables = self.materials.tables()
        self._build_mesh_grids()
        n = self.n_particles
        self.skin = self.skin_ratio * self.radius[self.active.astype(bool)].max()
        if getattr(self, "wall_near", None) is None:
            self._update_wall_reach()
        self._upgrade_history()
        self._prepared = True

    def mesh_world_vertices(self, name):
        """Current world coordinates of a mesh wall's vertices (or an analytic rotor's
        picture), and its faces."""
        w = self.wall(name)
        if w.mesh is None:
            raise ParameterError(f"wall {name!r} ({w.kind}) has no mesh")
        v, f = w.mesh
        return v @ self.wall_R[w.index].T + self.wall_origin[w.index], f


def _with_normals(t):
    """Body-frame triangles (k, 3, 3) -> (k, 4, 3): row 3 is the unit face normal (zero for
    a degenerate triangle), for the contact search's plane test."""
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    l = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, l, out=np.zeros_like(n), where=l > 0)
    return np.ascontiguousarray(np.concatenate([t, n[:, None, :]], axis=1))


HIST_WIDTH = 4  # contact history columns: tangential spring (3), touching flag (1)


def capture_zone(origin, e1, e2, radius_m, centre_rad, half_span_rad, band_ratio,
                 half_length_m=math.inf, mark=False):
    """The parameters of a capture zone (``core.CAPTURE_PARAMS``, ``core.in_capture_band``):
    a sphere is in it where its surface comes within ``band_ratio`` x its radius of the
    cylinder (radius ``radius_m`` about the axis e1 x e2 through ``origin``), inside the arc
    ``centre_rad`` +- ``half_span_rad`` (angles from e1 towards e2) and within
    ``half_length_m`` of the origin along the axis. ``mark``: the zone notes the particles
    that visit it and takes none out (``core.capture_free``). Bad values are refused by
    name."""
    e1 = np.asarray(e1, float)
    e2 = np.asarray(e2, float)
    if e1.shape != (3,) or e2.shape != (3,) or not (np.all(np.isfinite(e1)) and np.all(np.isfinite(e2))):
        raise ParameterError("capture zone axes e1 and e2 must be finite 3-vectors")
    if abs(np.linalg.norm(e1) - 1) > 1e-9 or abs(np.linalg.norm(e2) - 1) > 1e-9 or abs(e1 @ e2) > 1e-9:
        raise ParameterError("capture zone axes e1 and e2 must be orthonormal")
    positive("radius_m", radius_m, unit="m")
    check_range("half_span_rad", half_span_rad, 0.0, math.pi, unit="rad")
    check_range("band_ratio", band_ratio, 0.0, 10.0)
    if not half_length_m > 0:
        raise ParameterError(f"half_length_m = {half_length_m} is outside the allowed range (0, inf] m")
    z = np.r_[np.asarray(origin, float).reshape(3), e1, e2, radius_m, centre_rad, half_span_rad,
              band_ratio, half_length_m, core.CAPTURE_MARK if mark else core.CAPTURE_TAKE_FREE]
    assert z.shape == (core.CAPTURE_PARAMS,)
    return z


def _no_impact_log():
    return (np.zeros(core.N_CHUNKS, np.int64), np.zeros((core.N_CHUNKS, 0, 3), np.int64),
            np.zeros((core.N_CHUNKS, 0, 2)))
