"""The screen: which elements reach it, which of them are small enough fragments to pass,
and their discharge (``ScreenMixin`` of ``HammerMill``)."""

import numpy as np
from numba import njit

from model.engine.core import in_capture_band
from model.engine.geometry_kernels import closest_point_triangle
from model.engine.simulation import capture_zone


@njit(cache=True)
def _screen_arc_hits(pos, radius, active, zone):
    out = np.empty(pos.shape[0], np.int64)
    m = 0
    for i in range(pos.shape[0]):
        if active[i] != 0 and in_capture_band(pos[i, 0], pos[i, 1], pos[i, 2], radius[i], zone):
            out[m] = i
            m += 1
    return out[:m]


@njit(cache=True)
def _screen_mesh_hits(pos, radius, active, tri, lo, hi, capture_ratio):
    out = np.empty(pos.shape[0], np.int64)
    m = 0
    for i in range(pos.shape[0]):
        if active[i] == 0:
            continue
        reach = radius[i] * (1.0 + capture_ratio)
        if (pos[i, 0] < lo[0] - reach or pos[i, 1] < lo[1] - reach or pos[i, 2] < lo[2] - reach
                or pos[i, 0] > hi[0] + reach or pos[i, 1] > hi[1] + reach or pos[i, 2] > hi[2] + reach):
            continue
        for k in range(tri.shape[0]):
            qx, qy, qz = closest_point_triangle(
                pos[i, 0], pos[i, 1], pos[i, 2], tri[k, 0, 0], tri[k, 0, 1], tri[k, 0, 2],
                tri[k, 1, 0], tri[k, 1, 1], tri[k, 1, 2], tri[k, 2, 0], tri[k, 2, 1], tri[k, 2, 2])
            d2 = (pos[i, 0] - qx) ** 2 + (pos[i, 1] - qy) ** 2 + (pos[i, 2] - qz) ** 2
            if d2 < reach * reach:
                out[m] = i
                m += 1
                break
    return out[:m]


@njit(cache=True)
def _small_fragments(cands, nmax, adj_start, adj_nbr, adj_bond, bond_intact, active, done):
    """Members (and the candidate number of their fragment) of the fragments (intact-bond
    components) of the candidates that have at most nmax elements. ``done`` (int64, zero)
    labels the particles visited by each search and is reset on return. A search that
    reaches a particle labelled by an earlier search is in that search's component, which
    was left unfinished because it was too big: so this one is too big as well."""
    out = np.empty(cands.shape[0] * nmax, np.int64)
    frag = np.empty(cands.shape[0] * nmax, np.int64)
    m = 0
    queue = np.empty(nmax + 1, np.int64)
    touched = np.empty(cands.shape[0] * (nmax + 1), np.int64)
    nt = 0
    for c in range(cands.shape[0]):
        i0 = cands[c]
        if done[i0] != 0:
            continue
        label = c + 1
        queue[0] = i0
        done[i0] = label
        touched[nt] = i0
        nt += 1
        q = 1
        h = 0
        big = False
        while h < q and not big:
            i = queue[h]
            h += 1
            for e in range(adj_start[i], adj_start[i + 1]):
                if bond_intact[adj_bond[e]] == 0:
                    continue
                j = adj_nbr[e]
                if done[j] == label:
                    continue
                if done[j] != 0 or q >= nmax:
                    big = True
                    break
                done[j] = label
                touched[nt] = j
                nt += 1
                queue[q] = j
                q += 1
        if not big:
            for k in range(q):
                out[m] = queue[k]
                frag[m] = c
                m += 1
    for k in range(nt):
        done[touched[k]] = 0
    return out[:m], frag[:m]


class ScreenMixin:
    """The screen methods of ``HammerMill`` (model.scenarios.mill.mill)."""

    def _screen_setup(self):
        """The engine's capture zone for the arc screen (``Simulation.set_capture_zone``),
        with the test of ``_screen_candidates`` at every step: in fragments mode with single
        elements as powder (``powder_max_elements`` 1) it takes them out; in fines mode it
        marks the elements that visit it, bonded or not, and their sub-aperture fines pass
        at the end of the engine call (``_fines_step``). Either way the mill runs long
        engine calls. An STL screen, larger powder or ``screen_in_engine=False``: checked
        between short calls."""
        s = self.settings
        p = self.parts
        self.engine_screen = bool(getattr(s, "screen_in_engine", False) and p.screen_mesh is None
                                  and (s.screen_model == "fines"
                                       or int(s.powder_max_elements) == 1))
        if self.engine_screen:
            self.sim.capture_zone = self._screen_zone(mark=s.screen_model == "fines")

    def _screen_zone(self, mark=False):
        """The arc screen as a capture zone: the chamber's cylinder about the shaft (y), the
        angle atan2(z, x) within the screen's span (``mark``: visits noted, nothing taken
        out)."""
        p = self.parts
        return capture_zone((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0),
                            p.chamber_radius_m, p.screen_center_rad, p.screen_half_span_rad,
                            self.settings.screen_capture_ratio, mark=mark)

    def _screen_candidates(self):
        """Active elements within screen_capture_ratio x r of the screen."""
        sim = self.sim
        p = self.parts
        cap = self.settings.screen_capture_ratio
        if p.screen_mesh is None:
            return _screen_arc_hits(sim.pos, sim.radius, sim.active, self._screen_zone())
        if not hasattr(self, "_screen_tri"):
            self._screen_tri = np.ascontiguousarray(p.screen_mesh.triangles)
            self._screen_lo, self._screen_hi = p.screen_mesh.bounds()
        return _screen_mesh_hits(sim.pos, sim.radius, sim.active, self._screen_tri,
                                 self._screen_lo, self._screen_hi, cap)

    def _discharge(self):
        sim = self.sim
        if getattr(self, "engine_screen", False):
            members, _ = sim.take_captured()
            if members.size:
                self.discharged_fragment_sizes.extend([1] * members.size)
                self.discharged_fragment_masses.extend(sim.mass[members].tolist())
                self.discharged[members] = True
            return members.size
        cand = self._screen_candidates()
        if cand.size == 0:
            return 0
        members, frag = _small_fragments(cand, int(self.settings.powder_max_elements),
                                         self.adj_start, self.adj_nbr, self.adj_bond,
                                         sim.bond_intact, sim.active, self._done)
        if members.size == 0:
            return 0
        uf = np.unique(frag)
        self.discharged_fragment_sizes.extend(np.bincount(frag)[uf].tolist())
        self.discharged_fragment_masses.extend(
            np.bincount(frag, weights=sim.mass[members])[uf].tolist())
        # intact bonds inside the leaving fragments still count as intact material
        e = np.concatenate([np.arange(self.adj_start[i], self.adj_start[i + 1]) for i in members])
        bonds = np.unique(self.adj_bond[e])
        self.discharged_intact_bonds += int(sim.bond_intact[bonds].sum())
        sim.deactivate(members)
        self.discharged[members] = True
        return members.size
