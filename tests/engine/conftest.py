"""Shared set-up of the engine verification suite (tests/engine).

Every test compares the engine with an analytic solution that the test derives itself; the
helpers here only build materials and measure signals, they hold no expected values.
"""
import math
import sys
from pathlib import Path

import numba
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from model.materials import Material, MaterialTable  # noqa: E402

# One numba thread for the suite: the engine's results do not depend on the thread count
# (test_engine_infrastructure checks 1 vs 2 threads bit for bit), and on a machine whose
# cores are busy every parallel region of the OpenMP layer can wait milliseconds for its
# second thread (measured: 50 ms per step with 2 threads vs 9 us with 1 on 2 busy cores).
numba.set_num_threads(1)

# the root-tissue element and the steel of the mill, as in the project's base model
ROOT_E, ROOT_NU, ROOT_RHO = 1.0e8, 0.25, 1546.0
STEEL_E, STEEL_NU, STEEL_RHO = 2.08e10, 0.3, 7850.0
R = 0.5e-3  # element radius (m)


def make_materials(pp=(0.51, 0.43, 0.15), pw=(0.45, 0.22, 0.10), mode="exact"):
    """Material table with 'root' and 'steel'; pp / pw = (restitution, friction, rolling)
    of root-root and root-steel."""
    mt = MaterialTable(restitution_mode=mode)
    mt.add(Material("root", ROOT_E, ROOT_NU, ROOT_RHO))
    mt.add(Material("steel", STEEL_E, STEEL_NU, STEEL_RHO))
    mt.set_interaction("root", "root", *pp)
    mt.set_interaction("root", "steel", *pw)
    return mt


def sphere_mass(r=R, rho=ROOT_RHO):
    return rho * 4.0 / 3.0 * math.pi * r ** 3


def e_star(E1, nu1, E2, nu2):
    """Hertz effective modulus, 1/E* = (1 - nu1^2)/E1 + (1 - nu2^2)/E2 (Johnson 1985, 4.22)."""
    return 1.0 / ((1.0 - nu1 ** 2) / E1 + (1.0 - nu2 ** 2) / E2)


def wall_hertz_force(sim, contacts):
    """Force of a wall on sphere 0 at rest (radius R) from its contact vectors (centre minus
    each closest point of the wall's solids), merged as the engine merges wall contacts
    (normals within 2.6 degrees: the deepest kept); returns (force, number of contacts)."""
    merged = []
    for d_vec in contacts:
        d = np.linalg.norm(d_vec)
        if d >= R:
            continue
        n, delta = d_vec / d, R - d
        for j, (n2, delta2) in enumerate(merged):
            if n @ n2 > 0.999:
                if delta > delta2:
                    merged[j] = (n, delta)
                break
        else:
            merged.append((n, delta))
    f = np.zeros(3)
    for n, delta in merged:
        f += hertz_normal(sim, n, delta)
    return f, len(merged)


def hertz_normal(sim, n, delta):
    """Hertz's force of wall 0 at depth delta along the unit normal n on sphere 0 at rest."""
    from model.laws.hertz_mindlin import hertz_mindlin
    E, G, C, MU, MUR = sim.material_tables
    a, b = sim.mat[0], sim.wall_mat[0]
    fn = hertz_mindlin(delta, *n, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                       E[a, b], G[a, b], R, sim.mass[0], C[a, b], MU[a, b], 0.0)[0]
    return fn * np.asarray(n, float)


def crossing_times(t, x, level=0.0):
    """Times where x crosses ``level`` (linear interpolation between samples)."""
    t = np.asarray(t, float)
    x = np.asarray(x, float) - level
    s = np.signbit(x)
    k = np.flatnonzero(s[1:] != s[:-1])
    return t[k] - x[k] * (t[k + 1] - t[k]) / (x[k + 1] - x[k])


def zero_crossing_frequency(t, x):
    """Angular frequency of an oscillation about its mean from the mean spacing of the
    zero crossings (first to last, many periods)."""
    x = np.asarray(x, float)
    tc = crossing_times(t, x - x.mean())
    assert len(tc) >= 20, f"only {len(tc)} zero crossings: too few periods recorded"
    half_period = (tc[-1] - tc[0]) / (len(tc) - 1)
    return math.pi / half_period


class Recorder:
    """Run callback that stores f(sim) after every chunk, together with the time."""

    def __init__(self, f):
        self.f = f
        self.t = []
        self.v = []

    def __call__(self, sim):
        self.t.append(sim.time_s)
        self.v.append(np.array(self.f(sim), dtype=float))
        return False

    def arrays(self):
        return np.asarray(self.t), np.asarray(self.v)


@pytest.fixture
def materials():
    return make_materials
