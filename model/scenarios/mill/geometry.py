"""Geometry of the small hammer mill: parametric parts or user STL files, with checks.

Frame: the shaft lies along +y through the origin, gravity is -z, the rotor turns in the
x-z plane. Angles (``*_deg``) are measured in the x-z plane from +x towards +z, so 90 deg
is the top of the chamber (the inlet) and -90 deg the bottom (the screen). With a positive
rotor speed the rotor's angular velocity is +omega y: seen along -y the hammers move from
the top (inlet) towards +x and down over the screen.

Parts (each replaceable by an STL file given in the same world frame, shaft on the y axis):

- chamber: an analytic cylinder wall (radius ``inner_diameter_m / 2``, kept inside) and two
  planes at y = +-width/2 (the end walls). STL: one closed mesh with normals facing its
  inside; the end planes are then not added.
- rotor: a hub (cylinder about y) and ``hammer_count`` hammer plates, merged into one
  closed triangle mesh that moves rigidly about the shaft. The tip radius follows from the
  tip clearance: r_tip = ring inner radius - tip_clearance, the hub radius from the hammer
  length: r_hub = r_tip - hammer_length. ``mount = "swinging"`` is accepted but the engine's
  walls are kinematic, so a swinging hammer is modelled at full extension (radial), which
  is its position while the centrifugal moment dominates the impact moments; a warning
  says so.
- toothed ring: rectangular teeth (boxes) on the chamber wall at ``tooth_pitch_deg`` over
  ``arcs_deg`` (the wall outside the screen and the inlet), one static mesh.
- screen: an arc of the chamber wall (``center_deg`` +- ``span_deg``/2, full width). It is
  a wall like the rest of the chamber; the scenario removes powder that reaches it (see
  ``model.scenarios.mill``). STL: a closed (thin solid) mesh, added as a static
  wall; an STL chamber needs an STL screen.
- inlet: a vertical feed chute above the chamber, ``width_m`` wide (along x, its middle
  ``offset_m`` from the shaft towards +x, the side where the hammers run down into the
  chamber, so they draw the feed in rather than throw it back up) and the chamber's width
  along the shaft; its two side walls (thin plates, one static mesh) rise from the chamber
  wall to a lid (a plane) ``chute_height_m`` above the top of the chamber, the end walls
  close it along the shaft, and the chamber wall is open where the chute meets it (no
  teeth there). ``flap`` (default on): a check valve across the chute just above the
  chamber wall: a one-way plane (``Simulation.add_plane(..., one_way=True)``) that lets the feed fall
  through and stops what the hammers throw back up (inelastically, like a rubber flap). A segment is released at the top of the chute lying along the shaft and
  falls in; elements thrown back into the chute stay in the mill (they count as mass in the
  chamber) and fall again. A segment waits while its place at the top is occupied (by
  material thrown back: at high rotor speed this delays the feed). ``center_m`` moves the
  release point; an STL chamber needs it (and has no chute unless its STL models one).

Meshes are built with triangles no longer than about ``mesh_edge_m`` so the engine's
per-wall cell grid stays fine (a few triangles per cell).
"""
from __future__ import annotations

import copy
import json
import math
import warnings
from dataclasses import dataclass, field, asdict
from pathlib import Path

import numpy as np

from model.geometry.mesh import MeshError, TriMesh, read_stl, winding_inside
from model.validation import ParameterError, check_range, positive

HERE = Path(__file__).resolve().parent
PARAMS = HERE.parents[1] / "parameters"
DEFAULT_GEOMETRY = PARAMS / "hammer_mill_geometry.json"
SHAFT_AXIS = np.array([0.0, 1.0, 0.0])
SEGMENT_DIAMETER_M = 14e-3
SEGMENT_LENGTH_M = 37.5e-3


# ---------------------------------------------------------------------- parameters
@dataclass
class ChamberSpec:
    inner_diameter_m: float = 0.165
    width_m: float = 0.05
    stl: str | None = None
    stl_units: str = "mm"


@dataclass
class RotorSpec:
    hammer_count: int = 4
    hammer_length_m: float = 0.04
    hammer_width_m: float = 0.044
    hammer_thickness_m: float = 0.005
    tip_clearance_m: float = 0.003
    mount: str = "fixed"
    first_hammer_deg: float = 45.0
    hub_width_m: float = 0.044
    stl: str | None = None
    stl_units: str = "mm"


@dataclass
class RingSpec:
    tooth_height_m: float = 0.003
    tooth_width_m: float = 0.004
    tooth_pitch_deg: float = 10.0
    arcs_deg: list = field(default_factory=lambda: [[-30.0, 50.0], [90.0, 210.0]])
    stl: str | None = None
    stl_units: str = "mm"


@dataclass
class ScreenSpec:
    aperture_m: float = 0.5e-3
    center_deg: float = -90.0
    span_deg: float = 120.0
    stl: str | None = None
    stl_units: str = "mm"


@dataclass
class InletSpec:
    offset_m: float = 0.025
    width_m: float = 0.044
    chute_height_m: float = 0.03
    chute_wall_m: float = 0.003
    flap: bool = True
    center_m: list | None = None


_SECTIONS = dict(chamber=ChamberSpec, rotor=RotorSpec, toothed_ring=RingSpec,
                 screen=ScreenSpec, inlet=InletSpec)


@dataclass
class MillGeometry:
    chamber: ChamberSpec = field(default_factory=ChamberSpec)
    rotor: RotorSpec = field(default_factory=RotorSpec)
    toothed_ring: RingSpec = field(default_factory=RingSpec)
    screen: ScreenSpec = field(default_factory=ScreenSpec)
    inlet: InletSpec = field(default_factory=InletSpec)
    name: str = "hammer_mill"
    base_dir: str = "."        # relative STL paths are taken from here

    # derived sizes (parametric parts)
    @property
    def chamber_radius_m(self):
        return 0.5 * self.chamber.inner_diameter_m

    @property
    def ring_inner_radius_m(self):
        return self.chamber_radius_m - self.toothed_ring.tooth_height_m

    @property
    def tip_radius_m(self):
        return self.ring_inner_radius_m - self.rotor.tip_clearance_m

    @property
    def hub_radius_m(self):
        return self.tip_radius_m - self.rotor.hammer_length_m

    def tip_speed_m_s(self, rpm):
        return rpm * 2 * math.pi / 60 * self.tip_radius_m

    def to_dict(self):
        return {k: asdict(getattr(self, k)) for k in _SECTIONS} | dict(name=self.name)

    def with_changes(self, **dotted):
        """A copy with ``section__key=value`` (or {'section.key': value}) changes."""
        g = copy.deepcopy(self)
        for k, v in dotted.items():
            sec, _, key = k.replace("__", ".").partition(".")
            if sec not in _SECTIONS or not hasattr(getattr(g, sec), key):
                raise ParameterError(f"unknown mill geometry parameter {k!r}")
            setattr(getattr(g, sec), key, v)
        return g

    def check(self):
        """Raise ParameterError for values no mill can have (before any part is built)."""
        c, r, t, s, i = self.chamber, self.rotor, self.toothed_ring, self.screen, self.inlet
        check_range("chamber.inner_diameter_m", c.inner_diameter_m, 0.02, 2.0, unit="m")
        check_range("chamber.width_m", c.width_m, 0.005, 2.0, unit="m")
        if c.stl is None and c.width_m < SEGMENT_LENGTH_M + 2e-3:
            raise ParameterError(
                f"chamber.width_m = {c.width_m} m cannot take a {SEGMENT_LENGTH_M * 1e3} mm "
                f"segment lying along the shaft (needs >= {(SEGMENT_LENGTH_M + 2e-3) * 1e3:.1f} mm)")
        if r.stl is None:
            n = r.hammer_count
            if int(n) != n or not 1 <= n <= 64:
                raise ParameterError(f"rotor.hammer_count = {n!r} must be an integer in [1, 64]")
            positive("rotor.hammer_length_m", r.hammer_length_m, "m")
            positive("rotor.hammer_width_m", r.hammer_width_m, "m")
            positive("rotor.hammer_thickness_m", r.hammer_thickness_m, "m")
            positive("rotor.hub_width_m", r.hub_width_m, "m")
            check_range("rotor.tip_clearance_m", r.tip_clearance_m, -1.0, 1.0, unit="m")
            if r.mount not in ("fixed", "swinging"):
                raise ParameterError(f"rotor.mount = {r.mount!r}; allowed: 'fixed', 'swinging'")
            if r.tip_clearance_m <= 0:
                raise ParameterError(
                    f"the hammers intersect the {'toothed ring' if t.tooth_height_m > 0 else 'chamber wall'}: "
                    f"rotor.tip_clearance_m = {r.tip_clearance_m} m (hammer tip radius "
                    f"{self.tip_radius_m * 1e3:.2f} mm >= ring inner radius "
                    f"{self.ring_inner_radius_m * 1e3:.2f} mm); it must be > 0")
            if self.hub_radius_m < 0.1 * self.chamber_radius_m:
                raise ParameterError(
                    f"rotor.hammer_length_m = {r.hammer_length_m} m is too long for a "
                    f"{c.inner_diameter_m * 1e3:.0f} mm chamber with tip clearance "
                    f"{r.tip_clearance_m * 1e3:.1f} mm: the hub radius would be "
                    f"{self.hub_radius_m * 1e3:.1f} mm (< 10 % of the chamber radius)")
            for name, w in (("hammer_width_m", r.hammer_width_m), ("hub_width_m", r.hub_width_m)):
                if c.stl is None and w >= c.width_m:
                    raise ParameterError(
                        f"the hammers intersect the chamber end walls: rotor.{name} = {w} m "
                        f">= chamber.width_m = {c.width_m} m")
            # the corners of a plate reach beyond the tip radius
            corner = math.hypot(self.tip_radius_m, 0.5 * r.hammer_thickness_m)
            if corner >= self.ring_inner_radius_m:
                raise ParameterError(
                    f"the hammer corners (radius {corner * 1e3:.2f} mm) intersect the ring "
                    f"(inner radius {self.ring_inner_radius_m * 1e3:.2f} mm): increase "
                    f"rotor.tip_clearance_m or reduce rotor.hammer_thickness_m")
        if t.stl is None:
            check_range("toothed_ring.tooth_height_m", t.tooth_height_m, 0.0,
                        0.3 * self.chamber_radius_m, unit="m")
            if t.tooth_height_m > 0:
                positive("toothed_ring.tooth_width_m", t.tooth_width_m, "m")
                check_range("toothed_ring.tooth_pitch_deg", t.tooth_pitch_deg, 0.5, 360.0, unit="deg")
                for a in t.arcs_deg:
                    if len(a) != 2 or not a[1] > a[0]:
                        raise ParameterError(f"toothed_ring.arcs_deg entry {a!r} must be [start, end] "
                                             f"with end > start (deg)")
        check_range("screen.aperture_m", s.aperture_m, 0.0, 0.1, lo_open=True, unit="m")
        if s.stl is None:
            if c.stl is not None:
                raise ParameterError("an STL chamber needs an STL screen (screen.stl): the "
                                     "screen arc is defined on the analytic chamber wall")
            check_range("screen.span_deg", s.span_deg, 0.0, 360.0, lo_open=True, unit="deg")
        if i.center_m is None and c.stl is not None:
            raise ParameterError("with an STL chamber give the segment release point "
                                 "inlet.center_m (x, y, z in m)")
        if i.center_m is not None and len(i.center_m) != 3:
            raise ParameterError(f"inlet.center_m = {i.center_m!r} must be 3 numbers (m)")
        if c.stl is None:
            check_range("inlet.width_m", i.width_m, SEGMENT_DIAMETER_M, c.inner_diameter_m,
                        unit="m")
            check_range("inlet.chute_height_m", i.chute_height_m, SEGMENT_DIAMETER_M, 1.0,
                        unit="m")
            lim = self.chamber_radius_m - 0.5 * i.width_m
            check_range("inlet.offset_m", i.offset_m, -lim, lim, unit="m")
            check_range("inlet.chute_wall_m", i.chute_wall_m, 0.0, 0.05, lo_open=True, unit="m")
        for sec in ("chamber", "rotor", "toothed_ring", "screen"):
            u = getattr(self, sec).stl_units
            if u not in ("m", "mm"):
                raise ParameterError(f"{sec}.stl_units = {u!r}; allowed: 'm', 'mm'")
        return self


def load_mill_geometry(path=None, **changes) -> MillGeometry:
    """Read a geometry JSON (default: model/parameters/hammer_mill_geometry.json)."""
    p = Path(path) if path else DEFAULT_GEOMETRY
    if not p.exists():
        raise FileNotFoundError(f"mill geometry file {p} not found")
    try:
        d = json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise ParameterError(f"{p}: not valid JSON ({e})") from None
    g = MillGeometry(name=d.get("meta", {}).get("name", p.stem), base_dir=str(p.parent))
    for sec, cls in _SECTIONS.items():
        vals = d.get(sec, {})
        unknown = [k for k in vals if k not in cls.__dataclass_fields__]
        if unknown:
            raise ParameterError(f"{p} [{sec}]: unknown key(s) {unknown}; allowed: "
                                 f"{list(cls.__dataclass_fields__)}")
        setattr(g, sec, cls(**vals))
    return g.with_changes(**changes) if changes else g


# ---------------------------------------------------------------------- meshing helpers
def _weld(points, faces, tol):
    key = np.round(points / tol).astype(np.int64)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return points[first], inv.reshape(-1)[faces]


def _orient_convex(v, f, center):
    """Orient every face of a convex body outward (normal away from ``center``)."""
    t = v[f]
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    flip = np.einsum("ij,ij->i", n, t.mean(axis=1) - center) < 0
    f = f.copy()
    f[flip] = f[flip][:, ::-1]
    return f


def _grid_quad(o, u, v, nu, nv):
    """Points and triangles of the parallelogram o + a u + b v, split nu x nv."""
    a = np.linspace(0, 1, nu + 1)
    b = np.linspace(0, 1, nv + 1)
    A, B = np.meshgrid(a, b, indexing="ij")
    pts = o + A.reshape(-1, 1) * u + B.reshape(-1, 1) * v
    idx = np.arange((nu + 1) * (nv + 1)).reshape(nu + 1, nv + 1)
    p00, p10 = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    p11, p01 = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    tri = np.concatenate([np.stack([p00, p10, p11], 1), np.stack([p00, p11, p01], 1)])
    return pts, tri


def box_mesh(lo, hi, max_edge, name="box", divisions=(None, None, None)):
    """Closed box with outward normals and triangles no longer than ~max_edge (or
    ``divisions`` along x, y, z where given)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    d = hi - lo
    n = np.maximum(1, np.ceil(d / max_edge).astype(int))
    for k, nk in enumerate(divisions):
        if nk is not None:
            n[k] = int(nk)
    ex, ey, ez = np.diag(d)
    faces = [(lo, ez, ey, n[2], n[1]), (lo + ex, ey, ez, n[1], n[2]),
             (lo, ex, ez, n[0], n[2]), (lo + ey, ez, ex, n[2], n[0]),
             (lo, ey, ex, n[1], n[0]), (lo + ez, ex, ey, n[0], n[1])]
    P, F, off = [], [], 0
    for o, u, v, nu, nv in faces:
        p, t = _grid_quad(o, u, v, nu, nv)
        P.append(p)
        F.append(t + off)
        off += len(p)
    v, f = _weld(np.concatenate(P), np.concatenate(F), 1e-9 * max(1.0, float(d.max())) + 1e-12)
    return TriMesh(v, _orient_convex(v, f, 0.5 * (lo + hi)), name)


def hub_mesh(radius, width, max_edge, name="hub"):
    """Closed cylinder about y (centred at the origin), outward normals."""
    nt = max(24, int(math.ceil(2 * math.pi * radius / max_edge)))
    ny = max(1, int(math.ceil(width / max_edge)))
    nr = max(1, int(math.ceil(radius / max_edge)))
    th = 2 * math.pi * np.arange(nt) / nt
    P, F = [], []

    def ring(rad, y):
        return np.stack([rad * np.cos(th), np.full(nt, y), rad * np.sin(th)], 1)

    # side
    for j in range(ny + 1):
        P.append(ring(radius, -0.5 * width + width * j / ny))
    i = np.arange(nt)
    i1 = (i + 1) % nt
    for j in range(ny):
        a, b = j * nt, (j + 1) * nt
        F += [np.stack([a + i, a + i1, b + i1], 1), np.stack([a + i, b + i1, b + i], 1)]
    base = (ny + 1) * nt
    for y, ring0 in ((-0.5 * width, 0), (0.5 * width, ny * nt)):
        prev = ring0  # outer ring of the cap = side ring
        for k in range(nr - 1, 0, -1):
            P.append(ring(radius * k / nr, y))
            cur = base
            base += nt
            F += [np.stack([prev + i, prev + i1, cur + i1], 1), np.stack([prev + i, cur + i1, cur + i], 1)]
            prev = cur
        P.append(np.array([[0.0, y, 0.0]]))
        c = base
        base += 1
        F.append(np.stack([prev + i, prev + i1, np.full(nt, c)], 1))
    v = np.concatenate(P)
    f = np.concatenate(F)
    return TriMesh(v, _orient_convex(v, f, np.zeros(3)), name)


def rotation_about_y(theta_rad):
    """Rotation taking local x (radial) to (cos t, 0, sin t) and local z (tangential) to
    (-sin t, 0, cos t): a turn by +t in the x-z plane (from +x towards +z)."""
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


def _merge(meshes, name):
    v, f, off = [], [], 0
    for m in meshes:
        v.append(m.vertices)
        f.append(m.faces + off)
        off += m.n_vertices
    return TriMesh(np.concatenate(v), np.concatenate(f), name)


def radial_extent(mesh, y_range=None):
    """(min, max) distance of a mesh's surface from the shaft axis (y), exact for the max
    (at a vertex) and for the min (closest point of each triangle's projection on the
    x-z plane to the axis). ``y_range``: only triangles reaching into (y0, y1)."""
    t = mesh.triangles
    if y_range is not None:
        keep = (t[:, :, 1].max(axis=1) > y_range[0]) & (t[:, :, 1].min(axis=1) < y_range[1])
        t = t[keep]
    if len(t) == 0:
        return math.inf, 0.0
    q = t[:, :, [0, 2]]  # projection onto the x-z plane
    rmax = float(np.sqrt((q ** 2).sum(-1)).max())
    # min distance of the origin to each 2-D triangle: 0 if inside, else to its edges
    a, b, c = q[:, 0], q[:, 1], q[:, 2]

    def cross2(u, w):
        return u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0]
    s1, s2, s3 = cross2(b - a, -a), cross2(c - b, -b), cross2(a - c, -c)
    inside = ((s1 >= 0) & (s2 >= 0) & (s3 >= 0)) | ((s1 <= 0) & (s2 <= 0) & (s3 <= 0))

    def seg(p0, p1):
        d = p1 - p0
        L2 = np.maximum((d ** 2).sum(-1), 1e-300)
        u = np.clip((-p0 * d).sum(-1) / L2, 0, 1)
        return np.sqrt(((p0 + u[:, None] * d) ** 2).sum(-1))
    dmin = np.minimum(np.minimum(seg(a, b), seg(b, c)), seg(c, a))
    dmin[inside] = 0.0
    return float(dmin.min()), rmax


# ---------------------------------------------------------------------- built parts
@dataclass
class MillParts:
    geometry: MillGeometry
    chamber_radius_m: float          # analytic chamber (nan for an STL chamber)
    half_width_m: float              # analytic end walls at y = +-half_width (nan: STL)
    chamber_mesh: TriMesh | None     # STL chamber (normals inward)
    rotor_mesh: TriMesh              # world coordinates at t = 0 (rotor angle 0)
    teeth_mesh: TriMesh | None
    screen_mesh: TriMesh | None      # STL screen (else the arc of the analytic wall)
    screen_center_rad: float
    screen_half_span_rad: float
    inlet_center_m: np.ndarray       # a segment's centre where it is released
    rotor_min_radius_m: float
    rotor_max_radius_m: float
    teeth_min_radius_m: float
    wall_min_radius_m: float         # closest approach of the fixed walls to the shaft axis
    teeth_inside_volume_m3: float = 0.0  # parametric teeth: the part inside the chamber
    chute_mesh: TriMesh | None = None    # analytic chamber: the feed chute's side walls
    chute_axis: np.ndarray | None = None     # unit vector up the chute
    chute_tangent: np.ndarray | None = None  # across the chute (in the rotor plane)
    chute_offset_m: float = 0.0              # of its middle from the shaft, along the tangent
    chute_half_width_m: float = 0.0
    chute_top_m: float = 0.0                 # height of the lid above the shaft axis
    flap_mesh: TriMesh | None = None         # the flap across the chute (for pictures)
    flap_z_m: float = 0.0                    # its height: a one-way plane there
    rotor_solids: dict | None = None         # the generated rotor as solids (hub, hammers):
    #                                          add_rotor's arguments; None for an STL rotor
    warnings: list = field(default_factory=list)

    def in_chute(self, pos, radius=0.0):
        """True where a particle centre lies in the feed chute (outside the cylinder), at
        least ``radius`` from its side walls, its lid and the end walls."""
        pos = np.atleast_2d(pos)
        if self.chute_mesh is None:
            return np.zeros(len(pos), bool)
        a = pos @ self.chute_axis
        return (np.abs(pos @ self.chute_tangent - self.chute_offset_m) + radius < self.chute_half_width_m) & \
            (a > 0) & (a + radius < self.chute_top_m) & (np.abs(pos[:, 1]) + radius < self.half_width_m)

    @property
    def tip_radius_m(self):
        return self.rotor_max_radius_m

    def chamber_volume_m3(self):
        if self.chamber_mesh is not None:
            return abs(self.chamber_mesh.volume())
        return math.pi * self.chamber_radius_m ** 2 * 2 * self.half_width_m

    def free_volume_m3(self):
        """Chamber volume minus the rotor's and the teeth's volumes."""
        v = self.chamber_volume_m3() - abs(self.rotor_mesh.volume())
        if self.teeth_mesh is not None and self.chamber_mesh is None:
            # parametric teeth stick 1 mm out through the wall and the end planes
            v -= self.teeth_inside_volume_m3
        elif self.teeth_mesh is not None:
            v -= abs(self.teeth_mesh.volume())
        return v

    def add_walls(self, sim, material="steel", analytic_rotor=False):
        """Add the walls to a Simulation; returns the rotor wall's name. With
        ``analytic_rotor`` the generated rotor is an analytic wall (hub cylinder and hammer
        boxes, ``Simulation.add_rotor``), else its mesh; an STL rotor is always its mesh."""
        if self.chamber_mesh is None:
            sim.add_cylinder("chamber", (0.0, 0.0, 0.0), SHAFT_AXIS, self.chamber_radius_m,
                             math.inf, inside=True, material=material,
                             opening_direction=self.chute_axis,
                             opening_width_m=2 * self.chute_half_width_m,
                             opening_offset_m=self.chute_offset_m)
            sim.add_plane("end_wall_front", (0.0, -self.half_width_m, 0.0), (0, 1, 0), material)
            sim.add_plane("end_wall_back", (0.0, self.half_width_m, 0.0), (0, -1, 0), material)
            sim.add_mesh("inlet_chute", self.chute_mesh, material, solid=True)
            if self.flap_mesh is not None:  # a check valve: lets the feed down, stops blowback
                sim.add_plane("inlet_flap", (0.0, 0.0, self.flap_z_m), (0.0, 0.0, -1.0), material,
                              one_way=True)
            sim.add_plane("inlet_lid", self.chute_top_m * self.chute_axis, -self.chute_axis,
                          material)
        else:
            sim.add_mesh("chamber", self.chamber_mesh, material)
        # the generated parts are closed with outward normals: solids (Simulation.add_mesh);
        # STL parts touch from either side of their triangles
        if self.teeth_mesh is not None:
            sim.add_mesh("toothed_ring", self.teeth_mesh, material,
                         solid=self.geometry.toothed_ring.stl is None)
        if self.screen_mesh is not None:
            sim.add_mesh("screen", self.screen_mesh, material)
        if analytic_rotor and self.rotor_solids is not None:
            sim.add_rotor("rotor", material=material, mesh=self.rotor_mesh, **self.rotor_solids)
        else:
            sim.add_mesh("rotor", self.rotor_mesh, material, origin=(0.0, 0.0, 0.0),
                         solid=self.rotor_solids is not None)
        return "rotor"

    def outside(self, pos):
        """True where a particle centre lies outside the chamber (it went through a wall)."""
        pos = np.atleast_2d(pos)
        if self.chamber_mesh is None:
            rho = np.hypot(pos[:, 0], pos[:, 2])
            out = (rho > self.chamber_radius_m) | (np.abs(pos[:, 1]) > self.half_width_m)
            return out & ~self.in_chute(pos)
        return ~winding_inside(self.chamber_mesh, pos)

    def inside_solids(self, pos, rotor_R=None, rotor_origin=None):
        """True where a particle centre is inside the rotor (at its current pose) or a
        tooth or the screen solid: it tunnelled into a wall part."""
        pos = np.atleast_2d(pos)
        out = np.zeros(len(pos), bool)
        if len(pos) == 0:
            return out
        R = np.eye(3) if rotor_R is None else rotor_R
        o = np.zeros(3) if rotor_origin is None else rotor_origin
        body = (pos - o) @ R  # world -> body (R maps body to world)
        lo, hi = self.rotor_mesh.bounds()
        near = np.all((body > lo) & (body < hi), axis=1)
        if near.any():
            out[near] |= winding_inside(self.rotor_mesh, body[near])
        for m in (self.teeth_mesh, self.screen_mesh, self.chute_mesh):
            if m is None:
                continue
            lo, hi = m.bounds()
            near = np.all((pos > lo) & (pos < hi), axis=1)
            if near.any():
                out[near] |= winding_inside(m, pos[near])
        return out

    def visual_meshes(self):
        """Meshes for VTK output: chamber shell (or STL), screen band, ring."""
        from model.geometry.primitives import cylinder
        out = {}
        if self.chamber_mesh is None:
            out["chamber"] = cylinder(self.chamber_radius_m, 2 * self.half_width_m, 96, axis="y",
                                      capped=True, inward=True, name="chamber")
            th = np.linspace(self.screen_center_rad - self.screen_half_span_rad,
                             self.screen_center_rad + self.screen_half_span_rad, 41)
            R = self.chamber_radius_m
            ring = np.stack([R * np.cos(th), np.zeros_like(th), R * np.sin(th)], 1)
            v = np.concatenate([ring + [0, -self.half_width_m, 0], ring + [0, self.half_width_m, 0]])
            i = np.arange(40)
            f = np.concatenate([np.stack([i, i + 1, 41 + i + 1], 1), np.stack([i, 41 + i + 1, 41 + i], 1)])
            out["screen"] = TriMesh(v, f, "screen")
        else:
            out["chamber"] = self.chamber_mesh
            out["screen"] = self.screen_mesh
        if self.teeth_mesh is not None:
            out["toothed_ring"] = self.teeth_mesh
        if self.chute_mesh is not None:
            out["inlet_chute"] = self.chute_mesh
        if self.flap_mesh is not None:
            out["inlet_flap"] = self.flap_mesh
        return out


def _read_part(spec, sec, base_dir, inward=False):
    p = Path(spec.stl)
    if not p.is_absolute():
        p = Path(base_dir) / p
    try:
        m = read_stl(p, units=spec.stl_units, require_closed=False)
        m.check(require_closed=True, inward=inward)
    except FileNotFoundError:
        raise ParameterError(f"{sec}.stl: file {p} not found") from None
    except MeshError as e:
        raise ParameterError(f"{sec}.stl: {e}") from None
    return m


def build_parts(geom: MillGeometry, element_radius_m: float, mesh_edge_m: float = None) -> MillParts:
    """Build (or read) every part and check that they fit together; raises ParameterError."""
    geom.check()
    r_el = positive("element_radius_m", element_radius_m, "m")
    edge = mesh_edge_m or max(3.0 * r_el, 2e-3)
    warns = []
    c, ro, tr, sc = geom.chamber, geom.rotor, geom.toothed_ring, geom.screen
    # chamber
    if c.stl:
        chamber_mesh = _read_part(c, "chamber", geom.base_dir, inward=True)
        R = math.nan
        hw = math.nan
    else:
        chamber_mesh = None
        R = geom.chamber_radius_m
        hw = 0.5 * c.width_m
    # rotor
    solids = None
    if ro.stl:
        rotor = _read_part(ro, "rotor", geom.base_dir)
        rotor.name = "rotor"
    else:
        if ro.mount == "swinging":
            warns.append("rotor.mount = 'swinging': the engine's walls are kinematic, so the "
                         "swinging hammers are modelled rigid at full extension (radial)")
        parts = [hub_mesh(geom.hub_radius_m, ro.hub_width_m, edge, "hub")]
        embed = min(2e-3, 0.5 * geom.hub_radius_m)
        for k in range(int(ro.hammer_count)):
            th = math.radians(ro.first_hammer_deg) + 2 * math.pi * k / ro.hammer_count
            b = box_mesh((geom.hub_radius_m - embed, -0.5 * ro.hammer_width_m, -0.5 * ro.hammer_thickness_m),
                         (geom.tip_radius_m, 0.5 * ro.hammer_width_m, 0.5 * ro.hammer_thickness_m),
                         edge, f"hammer_{k}")
            parts.append(b.transformed(rotation_about_y(th)))
        rotor = _merge(parts, "rotor")
        solids = dict(hub_radius_m=geom.hub_radius_m, hub_width_m=ro.hub_width_m,
                      hammer_count=int(ro.hammer_count),
                      first_hammer_rad=math.radians(ro.first_hammer_deg),
                      hammer_inner_radius_m=geom.hub_radius_m - embed,
                      hammer_outer_radius_m=geom.tip_radius_m,
                      hammer_width_m=ro.hammer_width_m, hammer_thickness_m=ro.hammer_thickness_m)
    rlo, rhi = rotor.bounds()
    rmin, rmax = radial_extent(rotor)
    yr = (rlo[1], rhi[1])
    # teeth
    teeth = None
    teeth_inside = 0.0
    if tr.stl:
        teeth = _read_part(tr, "toothed_ring", geom.base_dir)
    elif tr.tooth_height_m > 0 and chamber_mesh is None:
        boxes = []
        out = 1e-3  # teeth reach 1 mm into the wall and through the end planes
        for a0, a1 in tr.arcs_deg:
            n = int(math.floor((a1 - a0) / tr.tooth_pitch_deg + 1e-9)) + 1
            for k in range(n):
                th = math.radians(a0 + k * tr.tooth_pitch_deg)
                b = box_mesh((R - tr.tooth_height_m, -hw - out, -0.5 * tr.tooth_width_m),
                             (R + out, hw + out, 0.5 * tr.tooth_width_m), edge, "tooth")
                boxes.append(b.transformed(rotation_about_y(th)))
        if boxes:
            teeth = _merge(boxes, "toothed_ring")
            teeth_inside = len(boxes) * tr.tooth_height_m * tr.tooth_width_m * 2 * hw
    tmin = math.inf
    if teeth is not None:
        tmin = radial_extent(teeth, yr)[0]
    screen = _read_part(sc, "screen", geom.base_dir) if sc.stl else None
    wall_min = min(R if chamber_mesh is None else radial_extent(chamber_mesh, yr)[0], tmin)
    if screen is not None:
        wall_min = min(wall_min, radial_extent(screen, yr)[0])
    # --- fit checks
    if rmax >= wall_min:
        raise ParameterError(
            f"the hammers intersect the chamber wall: the rotor reaches {rmax * 1e3:.2f} mm from "
            f"the shaft, the fixed walls (chamber, toothed ring, screen) come to "
            f"{wall_min * 1e3:.2f} mm")
    if chamber_mesh is None and (rlo[1] <= -hw or rhi[1] >= hw):
        raise ParameterError(
            f"the rotor intersects the chamber end walls: it spans y = {rlo[1] * 1e3:.2f} .. "
            f"{rhi[1] * 1e3:.2f} mm, the end walls are at +-{hw * 1e3:.2f} mm")
    if chamber_mesh is not None:
        if not np.all(winding_inside(chamber_mesh, rotor.vertices)):
            raise ParameterError("the rotor STL is not inside the chamber STL")
    notes = []
    if wall_min - rmax < 1.8 * r_el:  # wedged elements overlap each wall by > 10 % of r
        warns.append(f"tip clearance {(wall_min - rmax) * 1e3:.2f} mm is below 0.9 element "
                     f"diameters ({1.8e3 * r_el:.2f} mm): elements will be wedged hard between "
                     f"the hammers and the wall")
    elif wall_min - rmax < 2 * r_el:
        notes.append(f"tip clearance {(wall_min - rmax) * 1e3:.2f} mm is a little below one "
                     f"element diameter ({2e3 * r_el:.2f} mm)")
    # inlet: the release point of a segment's centre, and the chute
    chute = dict()
    if chamber_mesh is None:
        chute = _chute(geom, edge)
        diag = math.hypot(SEGMENT_LENGTH_M, SEGMENT_DIAMETER_M)
        if geom.inlet.width_m < diag:
            warns.append(f"inlet.width_m = {geom.inlet.width_m * 1e3:.1f} mm is less than a "
                         f"segment's diagonal ({diag * 1e3:.1f} mm): a segment the hammers tip "
                         f"over can wedge across the feed chute and stop the feed")
        x0 = chute["chute_offset_m"] - chute["chute_half_width_m"]
        x1 = chute["chute_offset_m"] + chute["chute_half_width_m"]
        if teeth is not None:
            v = teeth.vertices
            if np.any((v[:, 0] > x0) & (v[:, 0] < x1) & (v[:, 2] > 0)):
                raise ParameterError(
                    f"the toothed ring reaches into the inlet opening (x = {x0 * 1e3:.1f} to "
                    f"{x1 * 1e3:.1f} mm at the top of the chamber): leave a wider gap in "
                    f"toothed_ring.arcs_deg")
        if screen is None:
            th0, th1 = math.acos(x1 / R), math.acos(x0 / R)  # the opening's angles (top half)
            s0 = math.radians(sc.center_deg) - math.radians(0.5 * sc.span_deg)
            s1 = s0 + math.radians(sc.span_deg)
            for k in (-1, 0, 1):  # the screen arc, turned by whole turns
                if s0 + 2 * math.pi * k < th1 and s1 + 2 * math.pi * k > th0:
                    raise ParameterError("the inlet opening overlaps the screen arc: move "
                                         "inlet.offset_m or screen.center_deg")
    if geom.inlet.center_m is not None:
        inlet = np.asarray(geom.inlet.center_m, float)
    else:
        inlet = np.array([chute["chute_offset_m"], 0.0,
                          chute["chute_top_m"] - 0.5 * SEGMENT_DIAMETER_M - 1.0 * r_el])
    for w in warns:
        warnings.warn(w, RuntimeWarning, stacklevel=2)
    parts = MillParts(geometry=geom, chamber_radius_m=R, half_width_m=hw, chamber_mesh=chamber_mesh,
                      rotor_mesh=rotor, teeth_mesh=teeth, screen_mesh=screen,
                      screen_center_rad=math.radians(sc.center_deg),
                      screen_half_span_rad=math.radians(0.5 * sc.span_deg),
                      inlet_center_m=inlet, rotor_min_radius_m=rmin, rotor_max_radius_m=rmax,
                      teeth_min_radius_m=tmin, wall_min_radius_m=wall_min,
                      teeth_inside_volume_m3=teeth_inside, rotor_solids=solids,
                      warnings=warns + notes, **chute)
    return parts


def _chute(geom: MillGeometry, edge):
    """The vertical feed chute of the analytic chamber: its side plates (one closed mesh),
    each from the chamber wall (its lower face follows the wall) up past the lid."""
    R = geom.chamber_radius_m
    i = geom.inlet
    hw = 0.5 * geom.chamber.width_m
    w2 = 0.5 * i.width_m
    top = R + i.chute_height_m
    out = 1e-3  # through the end planes, like the teeth
    plates = []
    for x_in, x_out in ((i.offset_m - w2, i.offset_m - w2 - i.chute_wall_m),
                        (i.offset_m + w2, i.offset_m + w2 + i.chute_wall_m)):
        lo, hi = min(x_in, x_out), max(x_in, x_out)
        z_top = top + i.chute_wall_m
        # a unit-height box whose heights are then mapped from the wall (z = 0) to the top
        nz = max(1, int(math.ceil((z_top - math.sqrt(max(R ** 2 - lo ** 2, 0.0))) / edge)))
        b = box_mesh((lo, -hw - out, 0.0), (hi, hw + out, 1.0), edge, "chute",
                     divisions=(None, None, nz))
        v = b.vertices.copy()
        z_bot = np.sqrt(np.maximum(R ** 2 - v[:, 0] ** 2, 0.0))  # on the chamber wall
        v[:, 2] = z_bot + v[:, 2] * (z_top - z_bot)
        plates.append(TriMesh(v, b.faces, "chute"))
    out_d = dict(chute_mesh=_merge(plates, "inlet_chute"), chute_axis=np.array([0.0, 0.0, 1.0]),
                 chute_tangent=np.array([1.0, 0.0, 0.0]), chute_offset_m=float(i.offset_m),
                 chute_half_width_m=w2, chute_top_m=top)
    if i.flap:
        # across the chute, just above the highest point of the chamber wall under it
        x0, x1 = i.offset_m - w2, i.offset_m + w2
        xmin = 0.0 if x0 < 0.0 < x1 else min(abs(x0), abs(x1))
        zf = math.sqrt(R ** 2 - xmin ** 2) + 0.5e-3
        out_d.update(flap_mesh=box_mesh((x0, -hw, zf), (x1, hw, zf + 1e-3), edge, "inlet_flap"),
                     flap_z_m=zf)
    return out_d
