"""Mill settings (``MillSettings``), their checks, the speed schedule and the mill's constants."""
import math
from dataclasses import dataclass, field

import numpy as np

from model.parameters import HERE as PARAMS_DIR, RootModel
from model.scenarios.mill.geometry import MillGeometry
from model.validation import ParameterError, check_range, positive


DEFAULT_RPM = 2840.0
DEFAULT_ELEMENT_RADIUS_M = 1.5e-3
MAX_TIP_SPEED_M_S = 120.0
CORRECTIONS_FILE = PARAMS_DIR / "coarse_grain_corrections.json"
COMPRESSION_TOLERANCE = 0.05
# Packings of a segment at the coarse resolution: the correction is fitted to their mean
# response, and the batch's segments cycle through them (few elements across a 14 mm segment
# make the compression response scatter from packing to packing).
PACKING_SEEDS = (0, 1, 2, 3)
REFERENCE_SEEDS = (0,)
CHAMBER_FILL_LIMIT = 0.3  # holdup: at most this share of the free chamber volume, bulk density
# the next segment is released only when the inlet (the chute prism between the hammers' tip
# circle and the lid) holds no fragment of this share of a segment or more: the last one has
# been drawn into the chamber (two side by side in the chute arch across it)
ENTRY_CLEAR_FRACTION = 0.25
J_PER_KG_PER_KWH_PER_T = 3600.0
MAX_FEED_RATE_KG_S = 1.0  # controlled feed: far above what the inlet passes (segments wait)


# ---------------------------------------------------------------------- settings
@dataclass
class MillSettings:
    rotor_speed_rpm: float = DEFAULT_RPM
    max_rotor_speed_rpm: float = None    # time step and limits sized for this speed (None:
                                         # the schedule's top speed); set_inputs may go up to it
    speed_schedule: list = None          # [[t_s, rpm], ...] piecewise linear (overrides the above)
    ramp_s: float = 0.0                  # > 0: linear ramp from rest to rotor_speed_rpm
    duration_s: float = 0.2
    feed_mode: str = "batch"             # batch | rate | controlled (see set_inputs)
    n_segments: int = 5                  # batch: the batch; controlled: the segment pool
    feed_rate_kg_s: float = None
    feed_start_s: float = None           # None: when the rotor reaches speed
    batch_interval_s: float = 0.004
    feed_speed_m_s: float = 2.0          # release speed down the chute: a drop of ~0.2 m
    element_radius_m: float = DEFAULT_ELEMENT_RADIUS_M
    coarse_grain: float = None           # alternative to element_radius_m: s = r' / r
    resolution_correction: str = "auto"  # auto | none | require
    powder_max_elements: int = 1
    screen_capture_ratio: float = 0.5
    screen_in_engine: bool = True        # the arc screen in the engine (long engine calls):
                                         # fragments of one element are taken out after the
                                         # step that brings them to it; fines mode: the
                                         # visitors are marked, their fines pass at the call's
                                         # end; False: checked between short calls (always so
                                         # for larger powder and STL screens)
    analytic_rotor: bool = True          # True: the generated rotor as solids (hub cylinder,
                                         # hammer boxes); False: its triangle mesh (an STL
                                         # rotor always is; the same results within their
                                         # seed scatter, README "speed, sixth round")
    screen_model: str = "fines"          # fines: only material finer than the screen's
                                         # aperture passes (the sub-grid fines law, fines.py:
                                         # eta = mass through the screen / mass fed);
                                         # fragments: fragments of one element pass whole
                                         # (the measure before session 18)
    fines_law_file: str = None           # None: model/parameters/fines_law.json
    fines_mass_floor: float = 0.25       # fines: an element below this share of its fed mass
                                         # leaves the simulation; its rest:
    fines_floor_action: str = "merge"    # "merge": joins the nearest elements with room (below
                                         # their fed mass), so it is ground on; "remove":
                                         # retained, never passes (before session 16)
    output_every_s: float = 0.005
    snapshot_times_s: list = None        # VTK; None: start, middle, end
    fragment_times_s: list = None        # size distributions; None: 4 evenly spaced + end
    stage_I_intact_mass: float = 0.9
    stage_III_bond_fraction: float = 0.2
    stage_III_largest_fraction: float = 0.1
    seed: int = 0
    dt_s: float = None
    time_step_fraction: float = 0.375    # share of the bonds' Verlet limit 2/omega in dt, 2.5x
                                         # fewer steps than 0.15 (README, "speed, eighth round":
                                         # against 0.15, 8 seeds, eta within 0.3 standard errors,
                                         # power +3.6 % at 3500 r/min, one seed sd, 2.2 SE)
    rotational_inertia_scale: object = 1.0  # >= 1, or "auto": rotation's limit = translation's
    skin_ratio: float = 0.6              # neighbour-list skin / element radius (fast fragments)
    threads: int = None                  # None: the engine's choice (1 below 1000 particles)
    progress: bool = False
    track_energy: bool = False
    geometry_file: str = None
    geometry_changes: dict = field(default_factory=dict)


def element_radius(root: RootModel, s: MillSettings):
    r0 = float(root.specimen["particle_radius_m"])
    if s.coarse_grain is not None:
        return check_range("coarse_grain", s.coarse_grain, 0.5, 8.0) * r0
    return check_range("element_radius_m", s.element_radius_m, 0.25e-3, 4e-3, unit="m")


def speed_schedule(s: MillSettings):
    """(times_s, rpm) knots of the rotor speed, piecewise linear, constant after the last."""
    if s.speed_schedule:
        a = np.asarray(s.speed_schedule, float)
        if a.ndim != 2 or a.shape[1] != 2 or len(a) < 1:
            raise ParameterError("speed_schedule must be a list of [time_s, rpm] pairs")
        if np.any(np.diff(a[:, 0]) <= 0) or a[0, 0] < 0:
            raise ParameterError("speed_schedule times must start at >= 0 and increase")
        t, rpm = a[:, 0], a[:, 1]
        if t[0] > 0:
            t, rpm = np.r_[0.0, t], np.r_[rpm[0], rpm]
    elif s.ramp_s and s.ramp_s > 0:
        t, rpm = np.array([0.0, s.ramp_s]), np.array([0.0, s.rotor_speed_rpm])
    else:
        t, rpm = np.array([0.0]), np.array([float(s.rotor_speed_rpm)])
    return t, rpm


def rpm_at(knots, t):
    kt, kr = knots
    return float(np.interp(t, kt, kr)) if len(kt) > 1 else float(kr[0])


def check_settings(s: MillSettings, geom: MillGeometry):
    """Input checks that need no particles (rotor speed, feed, times)."""
    knots = speed_schedule(s)
    rpm = knots[1]
    if s.max_rotor_speed_rpm is not None:
        check_range("max_rotor_speed_rpm", s.max_rotor_speed_rpm, 0.0, math.inf, lo_open=True,
                    unit="r/min")
        if rpm.max() > s.max_rotor_speed_rpm:
            raise ParameterError(
                f"rotor speed = {rpm.max():g} r/min is above max_rotor_speed_rpm = "
                f"{s.max_rotor_speed_rpm:g} r/min; allowed [0, {s.max_rotor_speed_rpm:g}] r/min")
        rpm = np.r_[rpm, s.max_rotor_speed_rpm]
    if not np.all(np.isfinite(rpm)):
        raise ParameterError("rotor speed is not a finite number")
    if rpm.min() < 0:
        raise ParameterError(
            f"rotor speed = {rpm.min():g} r/min is negative; give a speed >= 0 (the sense of "
            f"rotation is fixed by the geometry: +y, hammers moving from the inlet over the screen)")
    tip = geom.tip_speed_m_s(rpm.max()) if geom.rotor.stl is None else None
    rmax_rpm = MAX_TIP_SPEED_M_S / (2 * math.pi / 60 * geom.tip_radius_m) if tip is not None else 20000.0
    if rpm.max() > rmax_rpm:
        raise ParameterError(
            f"rotor speed = {rpm.max():g} r/min is absurd for this mill: tip speed "
            f"{geom.tip_speed_m_s(rpm.max()):.0f} m/s; allowed up to {rmax_rpm:.0f} r/min "
            f"({MAX_TIP_SPEED_M_S:.0f} m/s at the hammer tips)")
    check_range("ramp_s", s.ramp_s or 0.0, 0.0, 60.0, unit="s")
    positive("duration_s", s.duration_s, "s")
    positive("output_every_s", s.output_every_s, "s")
    if s.output_every_s > s.duration_s:
        raise ParameterError(f"output_every_s = {s.output_every_s} s is longer than the run "
                             f"({s.duration_s} s)")
    if s.feed_mode not in ("batch", "rate", "controlled"):
        raise ParameterError(f"feed_mode = {s.feed_mode!r}; allowed: 'batch', 'rate', 'controlled'")
    if s.feed_mode in ("batch", "controlled"):
        n = s.n_segments
        if int(n) != n or not 1 <= n <= 200:
            raise ParameterError(f"n_segments = {n!r} must be an integer in [1, 200]")
        check_range("batch_interval_s", s.batch_interval_s, 0.0, 60.0, unit="s")
    if s.feed_mode == "controlled":
        check_range("feed_rate_kg_s", s.feed_rate_kg_s or 0.0, 0.0, MAX_FEED_RATE_KG_S, unit="kg/s")
    elif s.feed_mode == "rate":
        if s.feed_rate_kg_s is None:
            raise ParameterError("feed_mode = 'rate' needs feed_rate_kg_s")
        positive("feed_rate_kg_s", s.feed_rate_kg_s, "kg/s")
    check_range("feed_speed_m_s", s.feed_speed_m_s, 0.0, 20.0, unit="m/s")
    if s.feed_start_s is not None:
        check_range("feed_start_s", s.feed_start_s, 0.0, s.duration_s, hi_open=True, unit="s")
    n = s.powder_max_elements
    if int(n) != n or not 1 <= n <= 1000:
        raise ParameterError(f"powder_max_elements = {n!r} must be an integer in [1, 1000]")
    check_range("screen_capture_ratio", s.screen_capture_ratio, 0.0, 2.0, lo_open=True)
    if s.analytic_rotor not in (True, False):
        raise ParameterError(f"analytic_rotor = {s.analytic_rotor!r}; allowed: true, false")
    if s.screen_model not in ("fragments", "fines"):
        raise ParameterError(f"screen_model = {s.screen_model!r}; allowed: 'fragments', 'fines'")
    check_range("fines_mass_floor", s.fines_mass_floor, 0.0, 1.0, lo_open=True, hi_open=True)
    if s.fines_floor_action not in ("merge", "remove"):
        raise ParameterError(f"fines_floor_action = {s.fines_floor_action!r}; allowed: 'merge', "
                             f"'remove'")
    from model.engine.timestep import check_bond_fraction
    check_bond_fraction(s.time_step_fraction, "time_step_fraction")
    if s.rotational_inertia_scale != "auto":
        try:
            ok = float(s.rotational_inertia_scale) >= 1.0 and math.isfinite(float(s.rotational_inertia_scale))
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise ParameterError(f"rotational_inertia_scale = {s.rotational_inertia_scale!r}: allowed "
                                 "'auto' or a number in [1, inf)")
    if s.resolution_correction not in ("auto", "none", "require"):
        raise ParameterError(f"resolution_correction = {s.resolution_correction!r}; allowed: "
                             f"'auto', 'none', 'require'")
    return knots
