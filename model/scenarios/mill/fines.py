"""Sub-grid fines in the mill (``screen_model="fines"``): what passes the 0.5 mm screen.

Every element carries the mass fractions of its material in the size classes of
``model.laws.fines`` (from the element's size down to the screen aperture, which comes from
the geometry); every impact the engine logs on it (hammers, ring, walls, other elements)
(contacts between two elements joined by an intact bond are not impacts: they are the
piece's own vibration) moves mass to finer classes by the law, with the parameters of
``model/parameters/fines_law.json`` (derived from the calibrated root model, see
``fines_calibration``; looked up by element size, ``load_fines_law``: a size's own fit, or a
finer size's fit carried where the file says so, and scaled to the mill's root model when its
bonds differ from those the fit was made with). Material finer than the aperture in an element that reaches the
screen (within ``screen_capture_ratio`` x r of it) passes: the element loses that mass. Its
radius stays (so its contacts and bonds keep their geometry and the time step stays
valid); its mass and rotational inertia shrink with it, down to ``fines_mass_floor`` of its
fed mass: below that the element is taken out of the simulation and what it still holds is
handed to its nearest elements of the hold-up that have room (``fines_floor_action =
"merge"``, the default: never above a receiver's fed mass, with its momentum); what finds
no room (or all of it, with ``"remove"``) stays in the chamber's ledger as "retained"
(unresolved) material. Mass is conserved to round-off: fed = in chamber (elements) +
retained + passed, class by class summed.

In this mode whole elements never pass the screen (a 3 mm element cannot pass a 0.5 mm
aperture): the breakage rate is eta = mass passed / mass fed, the study's m1 / m0. The
former fragment-based measure is still reported, as ``eta_fragments``.
"""
import json
import math

import numpy as np

from model.laws.fines import FinesLaw, FinesModel, size_classes
from model.parameters import HERE as PARAMS_DIR
from model.validation import ParameterError

FINES_LAW_FILE = PARAMS_DIR / "fines_law.json"


def fines_law_entries(path=None):
    """The fitted laws in a fines-law file, one per element radius: a list of dicts with
    ``element_radius_m`` and ``law`` (a file with one top-level ``law`` is one entry)."""
    p = FINES_LAW_FILE if path is None else path
    try:
        d = json.loads(open(p).read())
    except FileNotFoundError:
        raise ParameterError(f"fines law file {p} not found: run python -m "
                             f"model.scenarios.mill.fines_calibration") from None
    if "entries" in d:
        return d["entries"]
    r = d.get("meta", {}).get("element_diameter_m")
    return [dict(d, element_radius_m=0.5 * r if r else None)]


def _entry_at(entries, element_radius_m):
    for e in entries:
        r = e.get("element_radius_m")
        if r is None or element_radius_m is None or abs(r - element_radius_m) <= 1e-9:
            return e
    have = sorted(e["element_radius_m"] for e in entries)
    raise ParameterError(
        f"the fines law has no fit at element_radius_m = {element_radius_m:g} m (fitted at "
        f"{', '.join(f'{r:g}' for r in have)} m): run python -m "
        f"model.scenarios.mill.fines_calibration --element-radius {element_radius_m:g}")


def carried_law(law: FinesLaw, from_radius_m, to_radius_m) -> FinesLaw:
    """A law fitted at elements of radius ``from_radius_m`` carried to ``to_radius_m`` with
    the element-scale breakage kept: f_mat x_el and the element's threshold W_min =
    xW_min / x_el the same, so an element of either size breaks alike per J/kg (README,
    "resolution with the sub-grid fines")."""
    q = float(from_radius_m) / float(to_radius_m)
    return FinesLaw(f_mat_kg_J_m=law.f_mat_kg_J_m * q, xWmin_J_m_kg=law.xWmin_J_m_kg / q,
                    progeny_exponent=law.progeny_exponent, class_ratio=law.class_ratio)


def bond_failure_energy(bond):
    """The elastic energy (J) a parallel bond holds when it fails in tension and in shear,
    added: A (sigma_c^2 / k_n + tau_c^2 / k_s) / 2, A = pi r_b^2 (k per area: F = k A delta)."""
    area = math.pi * bond["bond_radius_m"] ** 2
    return 0.5 * area * (bond["critical_normal_stress_Pa"] ** 2 / bond["normal_stiffness_per_area_N_m3"]
                         + bond["critical_shear_stress_Pa"] ** 2 / bond["shear_stiffness_per_area_N_m3"])


def strength_scaled_law(law: FinesLaw, fitted_bond, bond) -> FinesLaw:
    """The law of a root whose bonds differ from those it was fitted with: the breakage per
    J/kg falls as the energy a bond holds at failure rises, f_mat x e_fit / e (the threshold
    is not resolved above zero by any fit and is kept)."""
    k = bond_failure_energy(fitted_bond) / bond_failure_energy(bond)
    return FinesLaw(f_mat_kg_J_m=law.f_mat_kg_J_m * k, xWmin_J_m_kg=law.xWmin_J_m_kg,
                    progeny_exponent=law.progeny_exponent, class_ratio=law.class_ratio)


def load_fines_law(path=None, element_radius_m=None, root=None) -> FinesLaw:
    """The law at this element radius (the element-scale breakage of the calibrated model
    depends on the resolution: README, "sub-grid fines"); an entry without a radius (a
    hand-written law) applies to any. An entry with ``carry_from_element_radius_m`` uses the
    fit at that radius, carried (``carried_law``): the file says which and why. With
    ``root`` (a root model) whose bonds differ from the ``root_bond`` the fit recorded, the
    law is scaled to its bonds (``strength_scaled_law``)."""
    entries = fines_law_entries(path)
    e = _entry_at(entries, element_radius_m)
    src_r = e.get("carry_from_element_radius_m")
    if src_r is None:
        law = FinesLaw(**e["law"])
    else:
        src = _entry_at([x for x in entries if x.get("element_radius_m") is not None], src_r)
        if src.get("carry_from_element_radius_m") is not None:
            raise ParameterError(f"the fines law at element_radius_m = {src_r:g} m is itself "
                                 f"carried: carry from a fitted entry")
        law, e = carried_law(FinesLaw(**src["law"]), src_r, e["element_radius_m"]), src
    fitted_bond = (e.get("meta") or {}).get("root_bond")
    if root is not None and fitted_bond is not None and dict(root.bond) != dict(fitted_bond):
        law = strength_scaled_law(law, fitted_bond, root.bond)
    return law


#: width of the kinetics bins (s)
KINETICS_BIN_S = 1e-3


def broken_from_change(change_kg, b):
    """Mass broken out of each class from the change of the class masses that breakage
    made: change_k = -broken_k + sum_{j<k} b_kj broken_j, solved coarse to fine (the
    finest class does not break)."""
    K = len(change_kg)
    broken = np.zeros(K)
    for k in range(K - 1):
        broken[k] = -change_kg[k] + float(b[k, :k] @ broken[:k])
    return np.maximum(broken, 0.0)


class FinesMixin:
    """The fines methods of ``HammerMill`` (model.scenarios.mill.mill)."""

    def _fines_setup(self):
        s = self.settings
        self.fines_on = s.screen_model == "fines"
        if not self.fines_on:
            return
        law = load_fines_law(s.fines_law_file, self.r_el, self.root)
        aperture = float(self.geometry.screen.aperture_m)
        self.fines = FinesModel(law, size_classes(2.0 * self.r_el, aperture, law.class_ratio))
        sim = self.sim
        K = self.fines.classes.n
        self.fines_frac = np.zeros((sim.n_particles, K))
        self.fines_frac[:, 0] = 1.0
        self.mass_fed = sim.mass.copy()       # each element's mass when fed
        self.inertia_fed = sim.inertia.copy()
        self.passed_kg = np.zeros(K)          # through the screen, per class (the finest)
        self.retained_kg = np.zeros(K)        # in elements taken out below the floor
        self.fines_impacts = 0
        self.fines_removed = 0
        sim.record_impacts = True
        # breakage kinetics as the DEM realises them, in bins of KINETICS_BIN_S (the
        # reduced-order model's calibration, model.scenarios.mill.population_balance):
        # per bin [t0, duration, impacts, energy J, mass broken out of each class (kg),
        # class masses in the chamber x time (kg s), mass passed (kg), impact energy (J)]
        self.kinetics_bins = []

    def _kinetics_bin(self):
        K = self.fines.classes.n
        t = self.sim.time_s
        bins = self.__dict__.setdefault("kinetics_bins", [])   # states of older versions
        b = bins[-1] if bins else None
        if b is None or t >= b["t0_s"] + KINETICS_BIN_S - 1e-12:
            b = dict(t0_s=KINETICS_BIN_S * math.floor(t / KINETICS_BIN_S + 1e-9), duration_s=0.0,
                     impacts=0, energy_J=0.0, broken_kg=np.zeros(K), class_kg_s=np.zeros(K),
                     passed_kg=0.0, removed_kg=0.0, selection_kg=np.zeros(K),
                     impact_energy_J=0.0)
            bins.append(b)
        return b

    def _entered_chamber(self, act):
        """Mask over ``act``: the elements that have been inside the ring at least once."""
        sim = self.sim
        ent = self.__dict__.get("entered_chamber")
        if ent is None or ent.size != sim.n_particles:   # states of older versions
            ent = self.entered_chamber = np.zeros(sim.n_particles, bool)
        inside = np.hypot(sim.pos[act, 0], sim.pos[act, 2]) < self.parts.chamber_radius_m
        ent[act[inside]] = True
        return ent[act]

    def _fines_step(self, dt_s=0.0, energy_J=0.0):
        """Apply this call's impacts (the call ran ``dt_s`` and put ``energy_J`` into the
        material) and let the fines of the elements that were at the screen pass, in time
        order per element: the impacts up to an element's last step at the screen, then its
        pass, then its later impacts (a long engine call would otherwise pass fines made
        after the element had left the screen); then the mass floor."""
        sim = self.sim
        log = sim.take_impacts()
        p, q = log["particle"], log["partner"]
        kb = self._kinetics_bin()
        act = np.flatnonzero(sim.active)
        # the grinding chamber's hold-up: elements that have been inside the ring (fed material
        # still falling down the chute is not yet held; material thrown back up into the
        # chute's window, 6-10 % of the batch at 2840 r/min between 0.1 and 0.3 s, still is)
        act = act[self._entered_chamber(act)]
        if dt_s > 0 and act.size:
            kb["duration_s"] += dt_s
            kb["energy_J"] += energy_J
            kb["class_kg_s"] += (sim.mass[act][:, None] * self.fines_frac[act]).sum(axis=0) * dt_s
        visitors, at_screen_step = self._screen_visitors()
        use = early = np.zeros(len(p), bool)
        if len(p):
            # a contact between two elements joined by an intact bond is the piece's own
            # internal stress (its elements touch and part as it vibrates), not an impact
            ok = sim.bond_intact.astype(bool)
            n = np.int64(sim.n_particles)
            keys = np.concatenate([sim.bond_i[ok] * n + sim.bond_j[ok],
                                   sim.bond_j[ok] * n + sim.bond_i[ok]])
            bonded = (q >= 0) & np.isin(p * n + np.maximum(q, 0), keys)
            use = ~bonded
            last = np.full(sim.n_particles, -1, np.int64)
            last[visitors] = at_screen_step
            early = log["step"] <= last[p]
            self.fines_bonded_contacts = getattr(self, "fines_bonded_contacts", 0) + int(bonded.sum())
        self._apply_impacts(kb, log, use & early)
        below = self._pass_fines(kb, visitors)
        self._apply_impacts(kb, log, use & ~early)
        if below is not None:
            self._leave_below_floor(kb, *below)

    def _apply_impacts(self, kb, log, sel):
        """Grind the classes by the impacts ``sel`` of ``log`` (in their order) and book
        them in the kinetics bin ``kb``."""
        if not sel.any():
            return
        sim = self.sim
        p = log["particle"][sel]
        W = log["specific_energy_J_kg"][sel]
        hit = np.unique(p)
        before = sim.mass[hit][:, None] * self.fines_frac[hit]
        self.fines.apply(self.fines_frac, p, W)
        change = (sim.mass[hit][:, None] * self.fines_frac[hit] - before).sum(axis=0)
        kb["broken_kg"] += broken_from_change(change, self.fines.b)
        # what each impact would break of a class, weighted by the element's mass: the
        # impact-energy spectrum's selection rate, defined also for classes still empty
        fm = self.fines
        s = -np.expm1(-fm.f_x[None, :] * np.maximum(0.0, W[:, None] - np.minimum(fm.w_min, 1e300)[None, :]))
        kb["selection_kg"] += (sim.mass[p][:, None] * s).sum(axis=0)
        # the impact energy (element mass x specific energy): the spectrum's total,
        # independent of the law
        kb["impact_energy_J"] = kb.get("impact_energy_J", 0.0) + float(sim.mass[p] @ W)
        kb["impacts"] += int(p.size)
        self.fines_impacts += int(p.size)

    def _pass_fines(self, kb, cand):
        """The finest class of the elements ``cand`` passes the screen: their masses and
        inertias follow. Returns (the elements now below the mass floor, their masses), or
        None."""
        if cand.size == 0:
            return None
        sim = self.sim
        K = self.fines.classes.n
        sel = self.fines_frac[cand, K - 1] > 0.0
        if not sel.any():
            return None
        idx = cand[sel]
        m = sim.mass[idx]
        dm = m * self.fines_frac[idx, K - 1]
        self.passed_kg[K - 1] += math.fsum(dm)
        kb["passed_kg"] += math.fsum(dm)
        keep = 1.0 - self.fines_frac[idx, K - 1]
        new_m = m - dm
        self.fines_frac[idx, K - 1] = 0.0
        self.fines_frac[idx] /= keep[:, None]
        sim.mass[idx] = new_m
        out = new_m < self.settings.fines_mass_floor * self.mass_fed[idx]
        stay = idx[~out]
        sim.inertia[stay] = self.inertia_fed[stay] * (new_m[~out] / self.mass_fed[stay])
        if not out.any():
            return None
        return idx[out], new_m[out].copy()

    def _leave_below_floor(self, kb, gone, rest):
        """Elements below the mass floor leave the simulation; their material goes to the
        nearest hold-up elements with room (merge) or is retained (remove)."""
        sim = self.sim
        vel = sim.vel[gone].copy()
        sim.deactivate(gone)
        self.fines_removed += int(gone.size)
        total = float(rest.sum())
        if getattr(self.settings, "fines_floor_action", "remove") == "merge":
            rest = self._merge_into_neighbours(gone, rest, vel)
            kb["merged_kg"] = kb.get("merged_kg", 0.0) + total - float(rest.sum())
        self.retained_kg += (rest[:, None] * self.fines_frac[gone]).sum(axis=0)
        kb["removed_kg"] += float(rest.sum())
        sim.mass[gone] = rest

    def _screen_visitors(self):
        """The elements at the screen and the (last) step they were there: those the
        engine's marking zone noted since the last call (every step of a long call), else
        those in its band now (the check between short calls)."""
        sim = self.sim
        if not getattr(self, "engine_screen", False):
            idx = self._screen_candidates()
            return idx, np.full(idx.size, sim.step, np.int64)
        idx, steps = sim.take_captured()
        keep = sim.active[idx] != 0
        return idx[keep], steps[keep]

    def _merge_into_neighbours(self, gone, mass_kg, vel_m_s):
        """Hand the material of elements leaving below the mass floor to the nearest elements
        of the hold-up (active, in the chamber once) that have room (mass below their fed mass), nearest first, never above
        a receiver's fed mass: the elements are carriers of material, merged as parcels are,
        so nothing is stranded and every element's mass stays within [floor, fed] (the time
        step, computed with the fed masses, stays valid). A receiver takes the donor's class
        fractions by mass and its momentum (mass-weighted velocity). Returns what found no
        room (kept as retained)."""
        sim = self.sim
        left = np.asarray(mass_kg, float).copy()
        cand = np.flatnonzero(sim.active.astype(bool) & self._fed_elements())
        cand = cand[self._entered_chamber(cand)]       # the hold-up only (not the chute)
        for n, g in enumerate(gone):
            room = self.mass_fed[cand] - sim.mass[cand]
            ok = room > 1e-15 * self.mass_fed[cand]
            if not ok.any() or left[n] <= 0.0:
                continue
            c = cand[ok]
            order = np.argsort(((sim.pos[c] - sim.pos[g]) ** 2).sum(axis=1), kind="stable")
            for r in c[order]:
                dm = min(left[n], self.mass_fed[r] - sim.mass[r])
                m_r = sim.mass[r]
                m_new = m_r + dm
                self.fines_frac[r] = (m_r * self.fines_frac[r] + dm * self.fines_frac[g]) / m_new
                sim.vel[r] = (m_r * sim.vel[r] + dm * vel_m_s[n]) / m_new
                sim.mass[r] = m_new
                sim.inertia[r] = self.inertia_fed[r] * (m_new / self.mass_fed[r])
                left[n] -= dm
                if left[n] <= 1e-15 * self.mass_fed[g]:
                    left[n] = 0.0
                    break
        return left

    def fines_ledger(self):
        """Masses per class (kg): fed, in the chamber's elements, retained, passed."""
        sim = self.sim
        K = self.fines.classes.n
        fed_el = self._fed_elements()
        act = sim.active.astype(bool) & fed_el
        chamber = (sim.mass[act][:, None] * self.fines_frac[act]).sum(axis=0)
        fed = np.zeros(K)
        fed[0] = math.fsum(self.mass_fed[fed_el])
        return dict(classes=self.fines.classes.names(), fed_kg=fed, chamber_kg=chamber,
                    retained_kg=self.retained_kg.copy(), passed_kg=self.passed_kg.copy())
