"""Root specimens: dense sphere packings in a cylinder, box or STL shape, bonded.

Packing method: radius growth (Potyondy & Cundall 2004's "material genesis", simplified).
Spheres are dropped at random positions inside the shape at a small radius, then grown in
stages to (1 + ``overshoot``) times their final radius with frictionless, strongly damped
contacts against the shape's walls, relaxed, and finally shrunk to the final radius. The
shrink opens every residual overlap into a small gap, so the bonded specimen starts free of
contact prestress; bonds then span gaps up to (gap_ratio - 1)(r_i + r_j).

Packings are cached on disk under a key of all their inputs (``ASTRAMILL_CACHE`` or
``<repo>/.cache/packings``). A packing can be read from / written to a plain text file,
one sphere a line: ``x y z r`` in metres, ``#`` comments.
"""
import hashlib
import json
import math
import os
from dataclasses import dataclass, asdict
from pathlib import Path

import numpy as np

from model.geometry.mesh import closest_point_on_mesh, winding_inside
from model.materials import Material, MaterialTable
from model.validation import ParameterError, check_range, positive

PACKING_VERSION = 4
MAX_OVERLAP = 0.002  # largest sphere overlap left in a packing, as a share of the radius
REPO = Path(__file__).resolve().parents[2]


def cache_dir():
    d = Path(os.environ.get("ASTRAMILL_CACHE", REPO / ".cache" / "packings"))
    d.mkdir(parents=True, exist_ok=True)
    return d


# ---------------------------------------------------------------------- shapes
@dataclass(frozen=True)
class CylinderShape:
    """Cylinder of ``diameter_m`` x ``length_m``, axis z, from z = 0 to z = length."""
    diameter_m: float = 14e-3
    length_m: float = 37.5e-3

    def volume(self):
        return math.pi * (self.diameter_m / 2) ** 2 * self.length_m

    def bounds(self):
        r = self.diameter_m / 2
        return np.array([-r, -r, 0.0]), np.array([r, r, self.length_m])

    def min_size(self):
        return min(self.diameter_m, self.length_m)

    def inside(self, p, margin):
        r = self.diameter_m / 2 - margin
        return (p[:, 0] ** 2 + p[:, 1] ** 2 < r ** 2) & (p[:, 2] > margin) & \
            (p[:, 2] < self.length_m - margin)

    def add_walls(self, sim, material):
        sim.add_cylinder("mould", (0, 0, self.length_m / 2), (0, 0, 1), self.diameter_m / 2,
                         math.inf, inside=True, material=material)
        sim.add_plane("mould_bottom", (0, 0, 0), (0, 0, 1), material)
        sim.add_plane("mould_top", (0, 0, self.length_m), (0, 0, -1), material)

    def key(self):
        return dict(kind="cylinder", **asdict(self))


@dataclass(frozen=True)
class BoxShape:
    size_m: tuple = (10e-3, 10e-3, 10e-3)

    def volume(self):
        return float(np.prod(self.size_m))

    def bounds(self):
        return np.zeros(3), np.asarray(self.size_m, float)

    def min_size(self):
        return min(self.size_m)

    def inside(self, p, margin):
        s = np.asarray(self.size_m)
        return np.all((p > margin) & (p < s - margin), axis=1)

    def add_walls(self, sim, material):
        s = self.size_m
        for k, name in enumerate("xyz"):
            n = np.zeros(3)
            n[k] = 1
            sim.add_plane(f"mould_{name}0", (0, 0, 0), n, material)
            p = np.zeros(3)
            p[k] = s[k]
            sim.add_plane(f"mould_{name}1", p, -n, material)

    def key(self):
        return dict(kind="box", size_m=list(self.size_m))


class MeshShape:
    """Any closed triangle mesh (e.g. read from STL): the specimen fills its inside."""

    def __init__(self, mesh):
        mesh.check(require_closed=True)
        self.mesh = mesh

    def volume(self):
        return abs(self.mesh.volume())

    def bounds(self):
        return self.mesh.bounds()

    def min_size(self):
        lo, hi = self.bounds()
        return float(np.min(hi - lo))

    def inside(self, p, margin):
        """Inside the mesh (generalised winding number), and at least ``margin`` from its surface."""
        ok = winding_inside(self.mesh, p)
        if margin > 0 and ok.any():
            idx = np.flatnonzero(ok)
            for i in idx:
                if closest_point_on_mesh(p[i], self.mesh)[3] < margin:
                    ok[i] = False
        return ok

    def add_walls(self, sim, material):
        sim.add_mesh("mould", self.mesh, material)

    def key(self):
        h = hashlib.sha256(np.ascontiguousarray(self.mesh.vertices).tobytes()
                           + np.ascontiguousarray(self.mesh.faces).tobytes()).hexdigest()[:16]
        return dict(kind="mesh", sha=h)


# ---------------------------------------------------------------------- packing
@dataclass
class Packing:
    positions_m: np.ndarray
    radii_m: np.ndarray
    solid_fraction: float
    shape_volume_m3: float
    meta: dict

    @property
    def n(self):
        return len(self.radii_m)


def _sample_radii(rng, radius, spread, volume_target):
    """Radii drawn uniformly in radius*(1 +- spread) until their volume reaches the target."""
    vmean = 4 / 3 * math.pi * radius ** 3 * (1 + spread ** 2)  # E[r^3] for uniform spread
    n_guess = int(volume_target / vmean * 1.2) + 10
    r = radius * (1 + spread * rng.uniform(-1, 1, n_guess)) if spread > 0 else np.full(n_guess, radius)
    cum = np.cumsum(4 / 3 * math.pi * r ** 3)
    n = int(np.searchsorted(cum, volume_target)) + 1
    return r[:n]


def pack(shape=None, radius_m=0.5e-3, solid_fraction=0.59, seed=0, radius_spread=0.0,
         overshoot=0.012, stages=12, steps_per_stage=600, relax_steps=2000, use_cache=True,
         progress=False):
    """Dense random packing of spheres in ``shape`` (default: the 14 x 37.5 mm cylinder)."""
    shape = shape or CylinderShape()
    positive("radius_m", radius_m, "m")
    check_range("solid_fraction", solid_fraction, 0.3, 0.64)
    check_range("radius_spread", radius_spread, 0.0, 0.9, hi_open=True)
    if isinstance(shape, CylinderShape):
        positive("diameter_m", shape.diameter_m, "m")
        positive("length_m", shape.length_m, "m")
    if shape.min_size() < 4 * radius_m * (1 + radius_spread):
        raise ParameterError(
            f"specimen smallest size {shape.min_size():.4g} m is too small for particles of "
            f"radius {radius_m:.4g} m: it must be at least 4 particle radii "
            f"({4 * radius_m * (1 + radius_spread):.4g} m)")
    key = dict(version=PACKING_VERSION, shape=shape.key(), radius_m=radius_m,
               solid_fraction=solid_fraction, seed=seed, radius_spread=radius_spread,
               overshoot=overshoot, stages=stages, steps_per_stage=steps_per_stage,
               relax_steps=relax_steps)
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:20]
    path = cache_dir() / f"packing_{digest}.npz"
    if use_cache and path.exists():
        z = np.load(path)
        return _spatially_ordered(Packing(z["positions_m"], z["radii_m"], float(z["solid_fraction"]),
                                          float(z["shape_volume_m3"]), json.loads(str(z["meta"]))))
    from model.engine.simulation import Simulation
    rng = np.random.default_rng(seed)
    V = shape.volume()
    grow = 1.0 + overshoot
    radii = _sample_radii(rng, radius_m, radius_spread, solid_fraction * V)
    n = len(radii)
    lo, hi = shape.bounds()
    s0 = 0.45
    pts = np.zeros((0, 3))
    while len(pts) < n:
        cand = rng.uniform(lo, hi, size=(2 * n, 3))
        cand = cand[shape.inside(cand, s0 * radius_m * (1 + radius_spread))]
        pts = np.vstack([pts, cand])
    pts = pts[:n]
    # a soft, strongly damped, frictionless packing material (its stiffness only sets dt)
    mt = MaterialTable()
    mt.add(Material("pack", 2e6, 0.3, 1000.0))
    mt.add(Material("mould", 2e8, 0.3, 7850.0))
    mt.set_interaction("pack", "pack", 0.2, 0.0, 0.0)
    mt.set_interaction("pack", "mould", 0.2, 0.0, 0.0)
    sim = Simulation(mt, local_damping=0.3, skin_ratio=0.3, check_every=0)
    sim.add_particles(pts, radii * s0, "pack")
    shape.add_walls(sim, "mould")
    sim.set_radii(radii * grow)
    dt = sim.set_time_step(None, impact_speed_m_s=0.05)
    for k in range(stages):
        s = s0 + (grow - s0) * (k + 1) / stages
        sim.set_radii(radii * s)
        sim.dt = dt
        sim.vel[:] *= 0.0
        sim.run(steps_per_stage, chunk_steps=steps_per_stage, progress=False)
    sim.run(relax_steps, chunk_steps=relax_steps)
    # shrink to the final radius and let residual overlaps open up
    sim.set_radii(radii)
    sim.dt = dt
    sim.vel[:] *= 0.0
    sim.run(relax_steps // 2, chunk_steps=relax_steps)
    # A shape too narrow for the requested solid fraction jams: overlaps then survive the
    # shrink and would become contact prestress in the bonded specimen. Remove the most
    # overlapped spheres (1 % at a time) and relax, until no overlap exceeds MAX_OVERLAP.
    removed = 0
    for _ in range(20):
        ov = _overlap_per_particle(sim)
        if ov.max() <= MAX_OVERLAP * radius_m:
            break
        bad = np.argsort(-ov)[:max(1, int(0.01 * sim.active.sum()))]
        bad = bad[ov[bad] > MAX_OVERLAP * radius_m]
        sim.deactivate(bad)
        removed += len(bad)
        sim.run(relax_steps // 2, chunk_steps=relax_steps)
    keep = sim.active.astype(bool)
    pos = sim.pos.copy()
    inside = shape.inside(pos, 0.0) & keep
    pos, radii = pos[inside], radii[inside]
    phi = float(np.sum(4 / 3 * np.pi * radii ** 3) / V)
    meta = dict(key=key, n=int(len(radii)), method="radius growth", digest=digest,
                removed_for_overlap=removed, requested_solid_fraction=solid_fraction)
    packing = Packing(pos, radii, phi, V, meta)
    if use_cache:
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, positions_m=pos, radii_m=radii, solid_fraction=phi, shape_volume_m3=V,
                 meta=np.array(json.dumps(meta)))
        os.replace(tmp, path)
    return _spatially_ordered(packing)


def _spatially_ordered(p):
    """The packing with its spheres in Morton order of cells of one diameter (the engine's
    kernels run on contiguous index ranges: neighbours at nearby indices make them faster).
    The set of spheres, and so the packing's digest, is unchanged."""
    from model.engine.neighbour import spatial_order
    o = spatial_order(p.positions_m, 2.0 * float(np.max(p.radii_m))) if len(p.radii_m) else []
    return Packing(p.positions_m[o], p.radii_m[o], p.solid_fraction, p.shape_volume_m3,
                   dict(p.meta, order="morton"))


def _overlap_per_particle(sim):
    """Largest overlap (m) of each active sphere with another sphere or the mould walls."""
    from scipy.spatial import cKDTree
    a = np.flatnonzero(sim.active)
    ov = np.zeros(sim.n_particles)
    tree = cKDTree(sim.pos[a])
    pairs = tree.query_pairs(2 * sim.radius[a].max(), output_type="ndarray")
    if len(pairs):
        i, j = a[pairs[:, 0]], a[pairs[:, 1]]
        d = sim.radius[i] + sim.radius[j] - np.linalg.norm(sim.pos[i] - sim.pos[j], axis=1)
        np.maximum.at(ov, i, d)
        np.maximum.at(ov, j, d)
    return ov


def read_packing(path, shape_volume_m3=None):
    """Read ``x y z r`` lines (metres, '#' comments) into a Packing."""
    rows = []
    for ln, line in enumerate(Path(path).read_text().splitlines(), 1):
        s = line.split("#", 1)[0].strip()
        if not s:
            continue
        parts = s.replace(",", " ").split()
        if len(parts) != 4:
            raise ParameterError(f"{path}:{ln}: expected 4 numbers 'x y z r', got {len(parts)}")
        try:
            rows.append([float(x) for x in parts])
        except ValueError:
            raise ParameterError(f"{path}:{ln}: not a number in {s!r}") from None
    if not rows:
        raise ParameterError(f"{path}: no spheres found")
    a = np.array(rows)
    if np.any(a[:, 3] <= 0):
        raise ParameterError(f"{path}: radius must be positive")
    vol = float(np.sum(4 / 3 * np.pi * a[:, 3] ** 3))
    phi = vol / shape_volume_m3 if shape_volume_m3 else float("nan")
    return Packing(a[:, :3], a[:, 3], phi, shape_volume_m3 or float("nan"),
                   dict(source=str(path), n=len(a)))


def write_packing(path, packing, comment=""):
    with open(path, "w") as f:
        f.write(f"# astramill packing: {packing.n} spheres, solid fraction "
                f"{packing.solid_fraction:.4f}; columns x y z r in metres\n")
        if comment:
            f.write(f"# {comment}\n")
        for p, r in zip(packing.positions_m, packing.radii_m):
            f.write(f"{p[0]:.9e} {p[1]:.9e} {p[2]:.9e} {r:.9e}\n")
