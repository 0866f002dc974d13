"""Hammer mill simulation with the calibrated root model (the study's mill check).

    result = run_mill(load_root_model(), MillSettings(rotor_speed_rpm=2840, duration_s=0.2))
    result.series["eta"], result.series["power_W"], result.summary

Command line (writes the time series CSV, fragment size distributions, VTK snapshots and a
JSON summary into DIR; ``python -m cosim.studies.mill_sweep --plot-run DIR`` draws them):

    python -m model.scenarios.mill --rotor-speed 2840 --duration 0.2 --out DIR

The package, one file per concern:

    settings.py         MillSettings, their checks, the speed schedule, constants
    geometry.py         the parts (parametric or STL): chamber, rotor, toothed ring, screen, chute
    coarse_graining.py  the root model at the element size, with its compression-fitted corrections
    feed.py             the feed plan and the release of segments down the chute
    screen.py           which fragments reach and pass the screen, and their discharge
    recording.py        the mass ledger, time-series rows, fragments and size distributions
    mill.py             HammerMill: build, stepping, run-time control (the FMU's interface)
    run.py              run_mill (settings to files) and the command line

Feed. Bonded root segments (14 mm x 37.5 mm, the root model's packing and bonds) are
released at the top of the feed chute (``geometry.py``), lying along the
shaft, with a speed ``feed_speed_m_s`` down the chute (default 2 m/s: dropped from about
0.2 m, a hopper above the chute), and fall through the inlet opening into the chamber. A
segment is released only when it would overlap no element and, for a release point within
the hammers' reach, when no hammer is in the way; it waits otherwise. A flap across the
chute (``inlet.flap``, default on, a one-way wall) lets the segments fall through and stops
what the hammers throw back up. The next segment is released only when the inlet (the
chute and the opening, outside the hammers' tip circle) holds no large piece (a fragment of
``ENTRY_CLEAR_FRACTION`` = 1/4 of a segment or more): the last one has been drawn
into the chamber, so two segments never meet in the chute (side by side they arch across
it and stop the feed: measured). Every segment a run may need is created at the start, inactive and parked far
outside the chamber; feeding one moves it to the release point and activates it (the
engine has no "add particles mid-run"). Batch mode: ``n_segments``
(default 5, the study's batch) one after the other, ``batch_interval_s`` apart, from
``feed_start_s`` (default: when the rotor has reached speed, as in the study). Rate mode:
one segment every m_segment / ``feed_rate_kg_s`` seconds. Controlled mode (the FMU's): a
pool of ``n_segments`` segments, released by a feed rate that ``set_inputs`` may change at
any time (a segment once the integral of the feed rate owes half of it, see
``_feed_controlled``); with ``set_inputs(rotor_speed_rpm=...)`` the rotor speed, too, is set
at run time (up to ``max_rotor_speed_rpm``, which sizes the time step), and ``step_to(t)``
advances and returns the outputs over the interval (``observe``). The fed mass counts fed segments
only. The model's bulk density is 912 kg/m^3, so a segment weighs 5.26 g and the batch of 5
26.3 g (the study's 5 segments weighed 20.5 g: its roots were lighter than its stated
density); eta is a mass ratio and does not depend on this.

Powder and the screen. A DEM element (radius ``element_radius_m``, about 1 mm) cannot pass
a 0.5 mm aperture, so the screen cannot be resolved geometrically. Powder is defined by
fragment size instead: a fragment (connected set of elements joined by intact bonds) of at
most ``powder_max_elements`` elements (default 1: single elements whose bonds have all
broken) is powder, i.e. material ground below the model's resolution, which in the real
mill would pass the screen. When any element of a powder fragment comes within
``screen_capture_ratio`` x r of the screen (the lower arc of the chamber wall, or the STL
screen), the whole fragment leaves the chamber (it is deactivated) and its mass counts as
discharged. With single elements as powder and the arc screen (the default;
``screen_in_engine``), the engine itself takes a free element out in the step after which it
is within the band (``Simulation.set_capture_zone``), so the mill runs long engine calls;
in fines mode it marks the elements that visit the band at every step, and their
sub-aperture fines pass at the end of the call; otherwise (larger powder, STL screens) the
screen is checked between calls short enough that no element crosses the band unseen.
Larger fragments stay and are hit again. Breakage rate (the study's eq. 5):
eta = m1 / m0, m1 = powder mass (discharged + still in the chamber), m0 = the batch's mass
(batch mode, as in the study) or the mass fed so far (rate mode); ``eta_discharged`` counts
only the discharged powder, ``eta_fed`` divides by the mass fed so far in both modes. Bonds
only break and powder is never re-bonded, so in a batch eta never decreases.

Resolution (coarse graining). Element radius r' = s r, r = the root model's element radius
(its calibration resolution, 0.5 mm). Scaling rule, from keeping the continuum response of
the bonded packing: a parallel bond between elements of radius r acts as a bar of area
A = pi R_B^2 and length ~ 2r; its axial stiffness is k_n = S_n A, so the apparent Young's
modulus of the packing is E ~ k_n (2r) / (2r)^2 ~ S_n R_B^2 / r. With R_B' = s R_B it stays
the same when S' = S / s (normal and shear). Bond stresses F/A and M R_B/J are intensive, so
the critical stresses are unchanged; the bulk density is unchanged (912 kg/m^3, particle
density 912 / solid fraction). Fewer elements across the 14 mm diameter change the fracture
statistics (and the packing), so the rule is checked with the compression test at r': when
the mean F_R or L of the 4 packings ``PACKING_SEEDS`` is more than 5 % off the value at r
(packing 0), correction factors on the critical stresses (a) and on the stiffnesses (b) are
found by a secant (Broyden) iteration on log F_R, log L and stored in
``model/parameters/coarse_grain_corrections.json``, keyed by the root model's content, r',
the packings' digests and the compression test's settings (``calibrate_resolution``; done
automatically on first use, see ``resolution_correction``). The batch's segments cycle
through the same 4 packings. Measured with the base root model (reference F_R = 2579 N,
L = 5.45 mm at r = 0.5 mm): the rule alone gives F_R -13 % / -23 % / -58 % at r' = 1 / 1.5 /
2 mm; the corrections are a = 1.19 / 1.45 / 2.87, b = 1.25 / 1.64 / 2.37, and the packings
scatter by 6 % / 23 % / 67 % (1 sigma of F_R). r' = 2 mm (3.5 elements across) is too
coarse: one of its 4 packings jams and carries almost no load.

Time step. The coarse bonds set it (Hertz impacts at twice the tip speed allow ~5x more):
``time_step_fraction`` (default 0.375; the engine's own default, used by the compression
test, is 0.15) of the bonds' Verlet limit 2/omega, and optionally rotational inertia scaling
(``rotational_inertia_scale``: a factor >= 1 or "auto", so rotation limits the step no more
than translation; default 1 = none). 0.375 gives dt 1.14e-6 s instead of 4.5e-7 s at r' =
1.5 mm and keeps the breakage rate and power within their seed scatter of 0.3 (README,
"Mill speed", session 22: 4 seeds at 1500 r/min, 8 at 2840 and 3500; 0.3 was checked
against 0.15 the same way), 0.45 moved the power at 2840 r/min by 2.9 standard errors; the
cost is Verlet's dispersion on the fastest bond mode, +3.3 % at 0.375 (+2.0 % at 0.3;
tests/engine/test_engine_time_step_options.py). The inertia
scaling moves the results beyond their scatter (eta at 0.2 s 0.670 -> 0.800 at 2840 r/min,
power 1129 -> 1010 W), so it is not the default.

Power. The rotor is one kinematic wall turning at the prescribed speed. Shaft torque about
the rotor axis T = -(angular impulse of the particles on the rotor about its axis) / dt,
the sign making T > 0 when the rotor drives the material; over each output interval the
mean torque comes from the engine's cumulative angular impulse, the energy from
sum(omega_chunk x torque impulse_chunk) with omega constant within a chunk, so
power = torque x angular speed holds exactly at constant speed, and the energy equals the
rotor's share of the engine's wall-work ledger. This is net power: no-load losses
(bearings, windage) are not in a DEM. Specific energy = energy / powder mass (kWh/t).

Stages (the study's three), from the intact-bond fraction f_b and the fragment sizes,
evaluated at every output time and never going back (f_b and the masses refer to the
batch, its segments not fed yet counting as intact; with a feed rate, to the mass fed):
I intact cluster: at least ``stage_I_intact_mass`` (90 %) of the mass is in fragments
of more than half a segment; III fine fragments with few bonds left: f_b <=
``stage_III_bond_fraction`` (0.2) and the largest fragment <= ``stage_III_largest_fraction``
(10 %) of a segment; II (dispersion with large-scale bond breakage) in between.
"""
from model.scenarios.mill.coarse_graining import (calibrate_resolution, coarse_compression,
                                                  find_correction, reference_compression,
                                                  resolution_model, scaled_root)
from model.scenarios.mill.feed import feed_plan, segment_mass_kg
from model.scenarios.mill.geometry import (MillGeometry, MillParts, build_parts,
                                           load_mill_geometry)
from model.scenarios.mill.mill import HammerMill
from model.scenarios.mill.recording import SERIES_COLUMNS, MillResult
from model.scenarios.mill.run import main, run_mill, write_outputs, write_snapshot
from model.scenarios.mill.settings import (COMPRESSION_TOLERANCE, DEFAULT_ELEMENT_RADIUS_M,
                                           DEFAULT_RPM, MAX_FEED_RATE_KG_S, PACKING_SEEDS,
                                           REFERENCE_SEEDS, MillSettings, rpm_at, speed_schedule)
