"""The hammer mill (``HammerMill``): its build (checks, packing, walls, parked segments),
its stepping (rotor speed, feed, screen) and its run-time control (the FMU's interface)."""
import math
import pickle

import numpy as np

from model import effects
from model.engine.simulation import Simulation
from model.parameters import RootModel, load_root_model
from model.scenarios.mill.coarse_graining import resolution_model
from model.scenarios.mill.feed import FeedMixin, feed_plan
from model.scenarios.mill.fines import KINETICS_BIN_S, FinesMixin
from model.scenarios.mill.geometry import (MillGeometry, SEGMENT_DIAMETER_M, SEGMENT_LENGTH_M,
                                           SHAFT_AXIS, build_parts, load_mill_geometry,
                                           rotation_about_y)
from model.scenarios.mill.recording import RecordingMixin
from model.scenarios.mill.screen import ScreenMixin
from model.scenarios.mill.settings import (MAX_FEED_RATE_KG_S, MillSettings, PACKING_SEEDS,
                                           check_settings, element_radius, rpm_at)
from model.scenarios.specimen import CylinderShape, pack
from model.validation import ParameterError, check_range


#: most steps in one engine call when the engine takes out what reaches the screen
LONG_CALL_STEPS = 1000


class HammerMill(FeedMixin, ScreenMixin, FinesMixin, RecordingMixin):
    """One mill run: build (checks, packing, walls, parked segments), then ``advance``."""

    def __init__(self, root: RootModel = None, settings: MillSettings = None, geometry=None,
                 log=None):
        self.log = log or (lambda *a: None)
        s = self.settings = settings or MillSettings()
        root = root or load_root_model()
        self.root = root
        geom = geometry if isinstance(geometry, MillGeometry) else load_mill_geometry(
            geometry or s.geometry_file, **(s.geometry_changes or {}))
        self.geometry = geom
        geom.check()
        self.knots = check_settings(s, geom)
        # the time step, the energy limit and the screen's chunking are sized for this speed
        self.rpm_max = float(max(self.knots[1].max(), s.max_rotor_speed_rpm or 0.0))
        self._rpm_input = None     # set_inputs: overrides the schedule from the next advance
        self.feed_rate_kg_s = float(s.feed_rate_kg_s or 0.0) if s.feed_mode == "controlled" else None
        self.feed_credit_kg = 0.0  # controlled feed: mass owed by the feed rate, not yet released
        self.pool_exhausted_s = None
        r_el = element_radius(root, s)
        self.parts = build_parts(geom, r_el)
        self.due, self.m_segment_nominal = feed_plan(s, root, self.parts, self.knots)
        self.root_el, self.resolution = resolution_model(root, r_el, s.resolution_correction, self.log)
        self.r_el = r_el
        self._build()

    # .................................................................. build
    def _build(self):
        s, root, parts = self.settings, self.root_el, self.parts
        spec = root.specimen
        # the packings the resolution correction was fitted on; segment k uses number
        # (seed + k) mod 4, turned about its axis by a random angle and flipped at random
        self.packings = [pack(CylinderShape(SEGMENT_DIAMETER_M, SEGMENT_LENGTH_M), self.r_el,
                              float(spec["solid_fraction"]), seed=q) for q in PACKING_SEEDS]
        self.packing = self.packings[0]
        z_to_y = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])
        tmpls, rhos = [], []
        for pk in self.packings:
            p = pk.positions_m - np.array([0.0, 0.0, 0.5 * SEGMENT_LENGTH_M])
            tmpls.append(p @ z_to_y.T)  # centred, axis along the shaft (z -> y)
            rhos.append(float(spec["bulk_density_kg_m3"]) / pk.solid_fraction)
        self.template_extent = max(float(np.max(np.hypot(t[:, 0], t[:, 2]) + pk.radii_m))
                                   for t, pk in zip(tmpls, self.packings))
        self.template_half_length = max(float(np.max(np.abs(t[:, 1]) + pk.radii_m))
                                        for t, pk in zip(tmpls, self.packings))
        self.particle_density = float(np.mean(rhos))
        rho_p = max(rhos)
        packing = self.packing
        mt = root.material_table()
        rng = np.random.default_rng(s.seed)
        n_seg = len(self.due)
        v_tip_max = self.parts.rotor_max_radius_m * self.rpm_max * 2 * math.pi / 60
        m_all = n_seg * rho_p * max(np.sum(4 / 3 * np.pi * pk.radii_m ** 3) for pk in self.packings)
        ke_limit = 50.0 * 0.5 * m_all * max(2 * v_tip_max, 5.0) ** 2
        sim = Simulation(mt, gravity=(0.0, 0.0, -9.81), ke_limit_J=ke_limit, check_every=100,
                         track_energy=s.track_energy, skin_ratio=s.skin_ratio)
        if s.threads:  # else the engine's rule: one thread below 1000 active particles
            import numba
            sim.threads = min(int(s.threads), numba.config.NUMBA_NUM_THREADS)
        bp = root.bond_parameters()
        gap = float(spec["bond_gap_ratio"])
        self.seg_range = []
        self.templates = []
        self.seg_packing = []
        for k in range(n_seg):
            q = (s.seed + k) % len(self.packings)
            R = rotation_about_y(rng.uniform(0, 2 * np.pi))
            if rng.uniform() < 0.5:  # end-for-end flip
                R = R @ np.diag([1.0, -1.0, -1.0])
            local = tmpls[q] @ R.T
            self.templates.append(local)
            self.seg_packing.append(PACKING_SEEDS[q])
            park = local + np.array([0.0, 0.0, -10.0 - 0.1 * k])
            idx = sim.add_particles(park, self.packings[q].radii_m, "astragalus",
                                    density_kg_m3=rhos[q])
            sim.bond_touching(gap, bp, indices=idx)
            self.seg_range.append((int(idx[0]), int(idx[-1]) + 1))
        self.rotor_name = parts.add_walls(sim, "steel", analytic_rotor=bool(s.analytic_rotor))
        self.rotor_index = sim.wall(self.rotor_name).index
        v_imp = max(2 * v_tip_max, 1.0)
        sim.bond_fraction = float(s.time_step_fraction)
        self.inertia_scale = 1.0
        if s.rotational_inertia_scale == "auto":
            # rotational inertia scaling: the rotational bond modes no slower than translation
            c = sim.stable_time_step(v_imp)
            if "bond_rotation_s" in c:
                self.inertia_scale = max(1.0, (c["bond_translation_s"] / c["bond_rotation_s"]) ** 2)
        else:
            self.inertia_scale = float(s.rotational_inertia_scale)
        if self.inertia_scale != 1.0:
            sim.scale_rotational_inertia(self.inertia_scale)
        self.dt = sim.set_time_step(s.dt_s, impact_speed_m_s=v_imp)
        self.stable = sim.stable_time_step(v_imp)
        sim.wall_torque(self.rotor_name)  # prepare (neighbour skin from the element radius)
        # parked segments: inactive, and their bonds switched off so the bond loop skips
        # them (switched on again when the segment is fed; a parked bond carries no load)
        sim.active[:] = 0
        sim.bond_intact[:] = 0
        self.sim = sim
        n = sim.n_particles
        # per-segment bonds (segments are contiguous, bonds sorted by i)
        self.seg_of = np.zeros(n, np.int64)
        for k, (a, b) in enumerate(self.seg_range):
            self.seg_of[a:b] = k
        self.bond_seg = self.seg_of[sim.bond_i]
        self.seg_bonds = np.bincount(self.bond_seg, minlength=n_seg)
        self.seg_mass = np.array([sim.mass[a:b].sum() for a, b in self.seg_range])
        self.seg_elements = np.array([b - a for a, b in self.seg_range])
        # bond adjacency (both directions) for the powder test
        bi, bj = sim.bond_i.astype(np.int64), sim.bond_j.astype(np.int64)
        src = np.concatenate([bi, bj])
        order = np.argsort(src, kind="stable")
        self.adj_nbr = np.concatenate([bj, bi])[order]
        self.adj_bond = np.concatenate([np.arange(len(bi)), np.arange(len(bi))])[order]
        self.adj_start = np.searchsorted(src[order], np.arange(n + 1)).astype(np.int64)
        self._done = np.zeros(n, np.int64)
        # state
        self.fed = np.zeros(n_seg, bool)
        self.fed_time = np.full(n_seg, np.nan)
        self.discharged = np.zeros(n, bool)
        self.discharged_intact_bonds = 0
        self.discharged_fragment_sizes = []
        self.discharged_fragment_masses = []
        self.next_seg = 0
        self.energy_J = 0.0
        self.omega = rpm_at(self.knots, 0.0) * 2 * math.pi / 60
        self.axis = SHAFT_AXIS.copy()
        self._occupancy_points()
        self._check_inlet()
        self.rows = []
        self.fragment_tables = {}
        self.stage = 0
        self.stage_times = {}
        self.wait_steps = 0
        self._fines_setup()
        self._screen_setup()

    # .................................................................. stepping
    def rpm(self, t):
        if self._rpm_input is not None:
            return self._rpm_input
        return rpm_at(self.knots, t)

    def advance(self, until_s, bar=None):
        """Run to ``until_s`` (s), handling the rotor speed, the screen and the feed: whole
        time steps, ending at the step nearest to ``until_s``."""
        sim = self.sim
        s = self.settings
        v_tip = max(self.parts.rotor_max_radius_m * self.rpm_max * 2 * math.pi / 60, 1.0)
        chunk = max(1, int(s.screen_capture_ratio * self.r_el / (1.5 * v_tip * self.dt)))
        chunk = min(chunk, LONG_CALL_STEPS)
        while sim.time_s < until_s - 0.5 * self.dt:
            # whole steps to the step nearest to until_s (at most dt/2 off; the loop's
            # condition makes it at least one)
            k = max(1, min(self._call_steps(chunk), int(round((until_s - sim.time_s) / self.dt))))
            t_mid = sim.time_s + 0.5 * k * self.dt
            self.omega = self.rpm(t_mid) * 2 * math.pi / 60
            sim.set_wall_motion(self.rotor_name, angular_velocity_rad_s=self.omega * self.axis)
            self._feed(k)
            L0 = float(sim.wall_angular_impulse(self.rotor_name) @ self.axis)
            sim.run(k, chunk_steps=k)
            L1 = float(sim.wall_angular_impulse(self.rotor_name) @ self.axis)
            work = self.omega * (L0 - L1)
            self.energy_J += work + self.power_loss_W(self.omega) * k * self.dt
            if getattr(self, "fines_on", False):
                self._fines_step(k * self.dt, work)
            else:
                self._discharge()
            if bar is not None:
                bar.update(k * self.dt)

    def _call_steps(self, chunk):
        """Steps in the next engine call: ``chunk`` (short enough that no element crosses
        the screen's capture band between two checks) where the screen is checked between
        calls, the rotor speed is changing (the speed is held over a call) or a segment is
        due or waiting at the inlet; else up to LONG_CALL_STEPS, ending when the next
        segment falls due (the engine takes out what reaches the screen at every step, or
        marks it: fines mode). In fines mode a long call also ends at the next boundary of
        the kinetics bins (``KINETICS_BIN_S``; a call is booked to the bin it ends in)."""
        if not getattr(self, "engine_screen", False):
            return chunk
        t = self.sim.time_s
        if self._rpm_input is None and len(self.knots[0]) > 1 and t < self.knots[0][-1]:
            return chunk
        k = LONG_CALL_STEPS
        if getattr(self, "fines_on", False):
            n = (KINETICS_BIN_S * (math.floor(t / KINETICS_BIN_S + 1e-9) + 1) - t) / self.dt
            to_bin = math.floor(n + 1e-9)
            if to_bin < 1:            # within a step of the boundary: on to the one after
                to_bin = math.floor(n + KINETICS_BIN_S / self.dt + 1e-9)
            k = min(k, to_bin)
        if self.next_seg < len(self.due):
            if self.settings.feed_mode == "controlled":
                # the call's feed is credited at its start (_feed_controlled): end this call
                # a chunk before the credit is due, so the segment goes at the start of a
                # call of ``chunk`` steps, as with the screen checked between calls
                rate = self.feed_rate_kg_s
                if rate > 0:
                    need = 0.5 * float(self.seg_mass[self.next_seg]) - self.feed_credit_kg
                    k = min(k, max(chunk, int(need / (rate * self.dt)) - chunk))
            else:
                wait = self.due[self.next_seg] - t
                if wait <= 1e-12:
                    return chunk
                k = min(k, max(1, math.ceil(wait / self.dt - 1e-9)))
        return k

    def power_loss_W(self, omega_rad_s):
        """Shaft power beyond the work on the material (the root model's effects, e.g.
        bearing friction and windage; 0 without them)."""
        return effects.power_loss_W(self.root.effects, omega_rad_s) if self.root.effects else 0.0

    # .................................................................. run-time control
    def set_inputs(self, rotor_speed_rpm=None, feed_rate_kg_s=None):
        """Set the rotor speed (r/min, any feed mode: it replaces the speed schedule) and the
        feed rate (kg/s, ``feed_mode="controlled"``; 0: no new material). Both hold from the
        next ``advance`` on, constant over it. Refused (ParameterError, the state unchanged)
        outside [0, max_rotor_speed_rpm] and [0, MAX_FEED_RATE_KG_S]."""
        if rotor_speed_rpm is not None:
            v = check_range("rotor_speed_rpm", rotor_speed_rpm, 0.0, self.rpm_max, unit="r/min")
        if feed_rate_kg_s is not None:
            if self.settings.feed_mode != "controlled":
                raise ParameterError(f"feed_rate_kg_s can be set at run time only with "
                                     f"feed_mode='controlled' (this mill: {self.settings.feed_mode!r})")
            f = check_range("feed_rate_kg_s", feed_rate_kg_s, 0.0, MAX_FEED_RATE_KG_S, unit="kg/s")
        if rotor_speed_rpm is not None:
            self._rpm_input = v
        if feed_rate_kg_s is not None:
            self.feed_rate_kg_s = f

    def observe(self):
        """The outputs now, as a ``record`` row (appended to ``rows``), with means over the
        interval since the previous ``observe`` (or the start): ``power_W``, ``torque_Nm`` and
        ``powder_flow_kg_s`` (powder discharged through the screen per second). With no DEM
        step since the previous call, that call's row again."""
        t0, e0, d0 = getattr(self, "_obs_prev", (0.0, 0.0, 0.0))
        last = getattr(self, "_obs_row", None)
        if last is not None and self.sim.time_s <= t0:  # no DEM step since: nothing new
            return dict(last)
        row, _ = self.record(t0, e0)
        dtau = row["time_s"] - t0
        row["powder_flow_kg_s"] = (row["discharged_mass_kg"] - d0) / dtau if dtau > 0 else 0.0
        row["feed_rate_kg_s"] = self.feed_rate_kg_s if self.feed_rate_kg_s is not None else math.nan
        self._obs_prev = (row["time_s"], self.energy_J, row["discharged_mass_kg"])
        self._obs_row = dict(row)
        return row

    def step_to(self, t_s):
        """Advance to ``t_s`` (s) and return ``observe()``. The DEM runs whole time steps:
        it stops at the step nearest to ``t_s`` (at most dt/2 off, never accumulating, since
        the target is absolute); the row's ``time_s`` is the DEM's time and the means are over
        the interval actually run."""
        self.advance(t_s)
        return self.observe()

    def get_state(self) -> bytes:
        """The whole run's state as bytes (particles, bonds with their history, contact
        history, walls, feed queue and credit, ledgers, recorded rows): ``from_state`` gives a
        mill that continues bit for bit."""
        return pickle.dumps(self, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def from_state(data: bytes, log=None) -> "HammerMill":
        import io
        m = _StateUnpickler(io.BytesIO(data)).load()
        if not isinstance(m, HammerMill):
            raise ValueError("not a hammer-mill state")
        m.log = log or (lambda *a: None)
        return m

    def __getstate__(self):
        d = dict(self.__dict__)
        d.pop("log", None)  # a callable of the caller's (may not pickle)
        return d

    def __setstate__(self, d):
        self.__dict__.update(d)
        self.log = lambda *a: None


# modules of states written before the mill had its own package (model/scenarios/mill/)
_FORMER_MODULES = {"model.scenarios.hammer_mill": "model.scenarios.mill",
                   "model.scenarios.mill_geometry": "model.scenarios.mill.geometry"}


class _StateUnpickler(pickle.Unpickler):
    """Reads states of this and of earlier versions (classes under their former modules)."""

    def find_class(self, module, name):
        return super().find_class(_FORMER_MODULES.get(module, module), name)
