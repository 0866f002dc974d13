"""What a run records: the mass ledger, the time-series rows, fragments and their size
distribution (``RecordingMixin`` of ``HammerMill``), the result and its files."""
import math
from dataclasses import dataclass

import numpy as np

from model.scenarios.mill.settings import J_PER_KG_PER_KWH_PER_T


# ---------------------------------------------------------------------- run + outputs
SERIES_COLUMNS = ("time_s", "rotor_speed_rpm", "eta", "eta_fragments", "fines_passed_kg",
                  "eta_discharged", "eta_fed", "fed_mass_kg",
                  "chamber_mass_kg", "discharged_mass_kg", "powder_mass_kg",
                  "powder_in_chamber_kg", "torque_Nm", "power_W", "energy_J",
                  "specific_energy_kWh_t", "intact_bond_fraction", "n_fragments",
                  "largest_fragment_mass_kg", "intact_segment_mass_fraction", "mean_speed_m_s",
                  "max_speed_m_s", "stage", "n_fed_segments", "n_chamber_elements",
                  "n_discharged_elements", "n_fed_elements", "n_escaped_elements")


@dataclass
class MillResult:
    series: dict
    summary: dict
    size_distributions: dict
    mill: object = None

    def column(self, name):
        return self.series[name]


class RecordingMixin:
    """The recording methods of ``HammerMill`` (model.scenarios.mill.mill)."""

    # .................................................................. observables
    def fragments(self):
        """(labels per particle (-1 inactive), sizes per label, masses per label)."""
        lab = self.sim.fragments()
        act = lab >= 0
        if not act.any():
            return lab, np.zeros(0, np.int64), np.zeros(0)
        nl = lab.max() + 1
        sizes = np.bincount(lab[act], minlength=nl)
        masses = np.bincount(lab[act], weights=self.sim.mass[act], minlength=nl)
        return lab, sizes, masses

    def _fed_elements(self):
        """Mask of the elements of the segments fed so far."""
        fed_el = np.zeros(self.sim.n_particles, bool)
        for k in np.flatnonzero(self.fed):
            a, b = self.seg_range[k]
            fed_el[a:b] = True
        return fed_el

    def ledger(self):
        """Element counts and masses: fed = in chamber + discharged (exact in counts)."""
        sim = self.sim
        fed_el = self._fed_elements()
        act = sim.active.astype(bool)
        escaped = act & self.parts.outside(sim.pos)
        mass_fed = self.mass_fed if getattr(self, "fines_on", False) else sim.mass
        return dict(n_fed=int(fed_el.sum()), n_chamber=int((act & fed_el).sum()),
                    n_discharged=int(self.discharged.sum()), n_escaped=int(escaped.sum()),
                    n_active_unfed=int((act & ~fed_el).sum()),
                    fed_mass_kg=float(math.fsum(mass_fed[fed_el])),
                    chamber_mass_kg=float(math.fsum(sim.mass[act & fed_el])),
                    discharged_mass_kg=float(math.fsum(sim.mass[self.discharged])))

    def record(self, t_prev, e_prev):
        sim = self.sim
        s = self.settings
        led = self.ledger()
        lab, sizes, masses = self.fragments()
        npow = int(s.powder_max_elements)
        # powder: discharged elements and the elements of small fragments in the chamber,
        # summed as one set with an exactly rounded sum. The set only grows (bonds never
        # re-form), so eta never decreases, not even by round-off
        in_powder = np.zeros(sim.n_particles, bool)
        if sizes.size:
            on = lab >= 0
            in_powder[on] = sizes[lab[on]] <= npow
        powder_in = float(math.fsum(sim.mass[in_powder]))
        powder = float(math.fsum(sim.mass[in_powder | self.discharged]))
        fed_m = led["fed_mass_kg"]
        # Batch mode: the whole batch is the reference (the study's m0), its segments not
        # fed yet count as intact, so eta and the bond fraction are monotonic. Rate mode:
        # the material fed so far.
        batch = s.feed_mode == "batch"
        fed_bond_mask = self.fed[self.bond_seg]
        intact = int(sim.bond_intact[fed_bond_mask].sum()) + self.discharged_intact_bonds
        ref_bonds = int(self.seg_bonds.sum() if batch else self.seg_bonds[self.fed].sum())
        if batch:
            intact += int(self.seg_bonds[~self.fed].sum())
        f_b = intact / ref_bonds if ref_bonds else 1.0
        seg_m = float(self.seg_mass.mean())
        big = float(masses[sizes > 0.5 * self.seg_elements.mean()].sum()) if sizes.size else 0.0
        m0 = float(self.seg_mass.sum()) if batch else fed_m
        if batch:
            big += float(self.seg_mass[~self.fed].sum())
        largest = float(masses.max()) if masses.size else 0.0
        act = sim.active.astype(bool)
        speed = np.linalg.norm(sim.vel[act], axis=1) if act.any() else np.zeros(1)
        dtau = sim.time_s - t_prev
        dE = self.energy_J - e_prev
        omega = self.omega
        torque = dE / (omega * dtau) if omega > 0 and dtau > 0 else (
            -float(sim.wall_torque(self.rotor_name) @ self.axis))
        power = dE / dtau if dtau > 0 else 0.0
        # stages (never going back)
        if fed_m > 0:
            st = 1 if big >= s.stage_I_intact_mass * m0 else 2
            if f_b <= s.stage_III_bond_fraction and largest <= s.stage_III_largest_fraction * seg_m:
                st = 3
            if st > self.stage:
                for q in range(self.stage + 1, st + 1):
                    self.stage_times.setdefault(q, sim.time_s)
                self.stage = st
        fines = getattr(self, "fines_on", False)
        if fines:
            # the fragment measure on the elements' fed masses (they shrink as their fines
            # pass), with the elements taken out below the mass floor
            gone = ~sim.active.astype(bool) & (self.mass_fed > sim.mass)
            powder = float(math.fsum(self.mass_fed[in_powder | gone]))
        eta_frag = powder / m0 if m0 > 0 else 0.0
        passed = float(self.passed_kg.sum()) if fines else math.nan
        # the study's eta: mass through the screen (fines) or powder (fragments) over m0
        eta = (passed / m0 if m0 > 0 else 0.0) if fines else eta_frag
        m_out = passed if fines else powder  # the product
        disch = passed if fines else led["discharged_mass_kg"]
        row = dict(time_s=sim.time_s, rotor_speed_rpm=omega * 60 / (2 * math.pi),
                   eta=eta, eta_fragments=eta_frag, fines_passed_kg=passed,
                   eta_discharged=disch / m0 if m0 > 0 else 0.0,
                   eta_fed=m_out / fed_m if fed_m > 0 else 0.0,
                   fed_mass_kg=fed_m, chamber_mass_kg=led["chamber_mass_kg"],
                   discharged_mass_kg=disch, powder_mass_kg=m_out,
                   powder_in_chamber_kg=powder_in, torque_Nm=torque, power_W=power,
                   energy_J=self.energy_J,
                   specific_energy_kWh_t=self.energy_J / (m_out * J_PER_KG_PER_KWH_PER_T)
                   if m_out > 0 else math.nan,
                   intact_bond_fraction=f_b, n_fragments=int((sizes > 0).sum()),
                   largest_fragment_mass_kg=largest, intact_segment_mass_fraction=big / m0
                   if m0 > 0 else 1.0,
                   mean_speed_m_s=float(speed.mean()), max_speed_m_s=float(speed.max()),
                   stage=self.stage, n_fed_segments=int(self.fed.sum()),
                   n_chamber_elements=led["n_chamber"], n_discharged_elements=led["n_discharged"],
                   n_fed_elements=led["n_fed"], n_escaped_elements=led["n_escaped"])
        self.rows.append(row)
        return row, (lab, sizes, masses)

    def size_distribution(self, frag=None):
        """Size distribution by mass, finest first; each row's ``part`` says what it holds.

        - ``fragments``: element-scale fragments (chamber + discharged powder) in
          element-count classes (1, 2-3, 4-7, ... elements; d_eq the diameter of a sphere of
          that mass at the bulk density);
        - with the fines screen model, also the material finer than an element (its size
          classes, ``model.laws.fines.size_classes``): ``passed`` (through the screen),
          ``sub-grid`` (inside the chamber's elements, and retained below the mass floor).
          A fragment row then holds only its elements' material of the element class, so
          the rows sum to the mass fed (tested)."""
        lab, sizes, masses = frag if frag is not None else self.fragments()
        fines = getattr(self, "fines_on", False)
        act = lab >= 0
        if fines and act.any():   # only the element class's material in the fragment rows
            w = self.sim.mass[act] * self.fines_frac[act, 0]
            masses = np.bincount(lab[act], weights=w, minlength=masses.size)
        keep = sizes > 0
        sizes = list(sizes[keep])
        mass = list(masses[keep])
        m_el = float(np.mean(self.sim.mass))
        sizes += self.discharged_fragment_sizes
        mass += self.discharged_fragment_masses
        sizes = np.asarray(sizes, float)
        mass = np.asarray(mass, float)
        top = max(1, int(self.seg_elements.max()))
        edges = [1]
        while edges[-1] < top:
            edges.append(edges[-1] * 2)
        edges = np.array(edges + [edges[-1] * 2])
        rho = float(self.root.specimen["bulk_density_kg_m3"])
        rows = []
        if fines:
            led = self.fines_ledger()
            up = self.fines.classes.upper_m
            K = self.fines.classes.n
            sub = led["chamber_kg"] + led["retained_kg"]
            rows.append(dict(part="passed", elements_min=0, elements_max=0, d_eq_min_mm=0.0,
                             d_eq_max_mm=1e3 * up[K - 1], n_fragments=0,
                             mass_kg=float(led["passed_kg"].sum())))
            for k in range(K - 1, 0, -1):
                rows.append(dict(part="sub-grid", elements_min=0, elements_max=0,
                                 d_eq_min_mm=1e3 * up[k + 1] if k + 1 < K else 0.0,
                                 d_eq_max_mm=1e3 * up[k],
                                 n_fragments=0, mass_kg=float(sub[k])))
            # element-class material retained below the floor: in the single-element row
            retained0 = float(led["retained_kg"][0])
        for lo, hi in zip(edges[:-1], edges[1:]):
            sel = (sizes >= lo) & (sizes < hi)
            d = lambda ne: (6 * ne * m_el / (math.pi * rho)) ** (1 / 3) * 1e3  # noqa: E731
            rows.append(dict(part="fragments", elements_min=int(lo), elements_max=int(hi - 1),
                             d_eq_min_mm=d(lo), d_eq_max_mm=d(hi - 1),
                             n_fragments=int(sel.sum()), mass_kg=float(mass[sel].sum())))
        if fines:
            rows[K]["mass_kg"] += retained0
        total = math.fsum(r["mass_kg"] for r in rows) or 1.0
        cum = 0.0
        for r in rows:
            cum += r["mass_kg"]
            r["mass_fraction"] = r["mass_kg"] / total
            r["cumulative_mass_fraction"] = cum / total
        return rows
