"""Measured data with a hidden effect, from the model itself.

    python -m cosim.discrepancy.synthesize --effect NAME --strength X --seed S --out DIR
    python -m cosim.discrepancy.synthesize --list

Runs the current root model with the effect switched on at ``strength`` x its documented
typical size (``--effect none``: nothing added), on its own packings (seeds 10000 + ..., never
the workflow's), and writes ``compression.csv`` and ``mill.csv`` in the measured formats,
with measurement noise of a documented size (``NOISE``) and nothing that tells the effect.
``--truth FILE`` writes what was hidden to a file of your choice (keep it out of DIR).

The default design (``DESIGNS["default"]``) holds what separates the library's effects:
two specimen sizes (half and three-quarter size segments of the study's shape, 7 x 18.75 and
10.5 x 28.1 mm, to stay within 10 minutes on 2 cores), loading speeds over four decades
(axial 0.01, 10 and 100 mm/s, radial 0.01 and 10, the larger size at 0.1), both directions,
eight replicates per condition; the mill at three rotor speeds with feed and five without.
The workflow holds out the interior speed (axial at 10 mm/s): placed off the centre of the
fitted speeds' logarithms, so that a rate law missing from the model opens a gap there that
a re-fitted strength alone cannot close (at the former 0.1, 1 and 10 mm/s the held-out speed
sat at that centre, and the gap stayed at the noise level). ``--design small`` is the quick
one of the tests.
"""
import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from cosim.calibration.executor import RunStore, make_executor
from cosim.discrepancy import simulate as sim_
from cosim.discrepancy.data import write_table
from model import effects as effects_lib
from model.parameters import load_root_model
from model.validation import ParameterError

#: measurement noise: force 2 N + 0.5 % of the reading (load cell), displacement exact
#: (crosshead encoder); breakage rate 0.005 (sieving and weighing); shaft power 2 W + 1 %
#: (wattmeter), at no load 0.5 W + 2 % (read as >= 0)
NOISE = dict(force_N=(2.0, 0.005), breakage_rate=(0.005, 0.0), shaft_power_W=(2.0, 0.01),
             no_load_power_W=(0.5, 0.02))
SEED_BASE = 10_000
CURVE_POINTS = 150

DESIGNS = {
    "default": dict(
        compression=[("axial", 7.0, 18.75, 0.01), ("axial", 7.0, 18.75, 10.0),
                     ("axial", 7.0, 18.75, 100.0), ("radial", 7.0, 18.75, 0.01),
                     ("radial", 7.0, 18.75, 10.0), ("axial", 10.5, 28.125, 0.1)],
        replicates=8,
        mill_loaded=[1500.0, 2000.0, 2840.0], mill_segments=2,
        mill_times_s=[0.02, 0.04, 0.06, 0.08], mill_replicates=1,
        mill_no_load=[1000.0, 1500.0, 2000.0, 2840.0, 3500.0], no_load_replicates=2,
        no_load_times_s=[1.0, 2.0, 3.0]),
    "small": dict(
        compression=[("axial", 5.0, 10.0, 0.1), ("axial", 5.0, 10.0, 10.0),
                     ("radial", 5.0, 10.0, 0.1), ("axial", 6.0, 12.0, 0.1)],
        replicates=6,
        mill_loaded=[2840.0], mill_segments=1, mill_times_s=[0.01, 0.02], mill_replicates=2,
        mill_no_load=[1000.0, 2000.0, 3000.0], no_load_replicates=2,
        no_load_times_s=[1.0, 2.0]),
}


def hidden_root(root, effect, strength):
    if effect in (None, "none"):
        return root, {}
    eff = effects_lib.get_effect(effect)
    from model.validation import check_range
    check_range("strength", strength, 0.0, 3.0)
    params = eff.typical(strength)
    return root.with_effects(**{effect: params}), {effect: params}


def _noisy(rng, x, key):
    a, r = NOISE[key]
    x = np.asarray(x, float)
    return x + rng.normal(0.0, 1.0, x.shape) * (a + r * np.abs(x))


def synthesize(effect, strength, seed, out, design="default", workers=2, store_dir=None,
               root_model=None, truth=None, progress=True):
    if design not in DESIGNS:
        raise ParameterError(f"design = {design!r}; allowed: {', '.join(DESIGNS)}")
    D = DESIGNS[design]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    root = load_root_model(root_model)
    true_root, hidden = hidden_root(root, effect, strength)
    rng = np.random.default_rng([SEED_BASE, int(seed)])
    store = RunStore(store_dir or out / ".runs")
    base_seed = SEED_BASE + 1000 * int(seed)
    items, meta = [], []
    # effects on what the machine records (its compliance) act on the recorded curve, after
    # the DEM, exactly as the compression test applies them: the DEM runs leave them out, so
    # data sets differing only in them share runs
    curve_effects = {k: p for k, p in true_root.effects.items()
                     if effects_lib.get_effect(k).transform_curve is not None}
    dem_root = sim_.scaled_root(true_root, 1.0, {k: p for k, p in true_root.effects.items()
                                                 if k not in curve_effects})
    for ci, (direction, d, l, v) in enumerate(D["compression"]):
        cfg = (direction, d, l, v if sim_.reads_speed(true_root) else None)
        for r in range(D["replicates"]):
            items.append(sim_.compression_item(dem_root, cfg, base_seed + 10 * ci + r))
            meta.append(("c", ci, r))
    # the mill's DEM does not see its loss: the runs are the base model's, the loss is added
    # by the mill's own function (what HammerMill adds to its shaft power, tested equal)
    mill_effects = {k: p for k, p in true_root.effects.items()
                    if "mill" in effects_lib.get_effect(k).scenarios}
    fed = D["mill_segments"] * sim_.segment_mass_kg(root)
    for mi, rpm in enumerate(D["mill_loaded"]):
        for r in range(D["mill_replicates"]):
            items.append(sim_.mill_item(true_root, rpm, fed, D["mill_times_s"],
                                        base_seed + 500 + 10 * mi + r))
            meta.append(("m", mi, r))
    ex = make_executor(workers, progress=progress)
    try:
        outs = sim_.run_items(ex, store, items, "synthetic measurements")
    finally:
        ex.close()
    crow, mrow = [], []
    for (kind, i, r), (res, curve) in zip(meta, outs):
        if kind == "c":
            direction, d, l, v = D["compression"][i]
            disp = np.asarray(curve["displacement_mm"])
            f = np.asarray(curve["force_upper_N"])
            if curve_effects:
                dm, f = effects_lib.transform_curve(curve_effects, disp * 1e-3, f)
                disp = dm * 1e3
            keep = np.flatnonzero(disp >= 0)
            pick = keep[np.unique(np.linspace(0, keep.size - 1, CURVE_POINTS).round().astype(int))]
            fn = _noisy(rng, f[pick], "force_N")
            tid = f"C{i + 1:02d}-{r + 1}"
            for x, y in zip(disp[pick], fn):
                crow.append(dict(test_id=tid, direction=direction, diameter_mm=d, length_mm=l,
                                 loading_speed_mm_s=v, displacement_mm=x, force_N=y))
        else:
            rpm = D["mill_loaded"][i]
            eta = np.clip(_noisy(rng, res["breakage_rate"], "breakage_rate"), 0.0, 1.0)
            loss = effects_lib.power_loss_W(mill_effects, rpm * 2 * math.pi / 60)
            pw = np.maximum(_noisy(rng, np.asarray(res["shaft_power_W"]) + loss, "shaft_power_W"), 0.0)
            for t, e, p in zip(res["time_s"], eta, pw):
                mrow.append(dict(run_id=f"M{i + 1:02d}-{r + 1}", rotor_speed_rpm=rpm,
                                 fed_mass_kg=res["fed_mass_kg"], time_s=t, breakage_rate=e,
                                 shaft_power_W=p))
    # no-load runs: without material the model's shaft power is its loss alone (no DEM)
    for ni, rpm in enumerate(D["mill_no_load"]):
        w = rpm * 2 * math.pi / 60
        p0 = effects_lib.power_loss_W(mill_effects, w)
        for r in range(D["no_load_replicates"]):
            pw = np.maximum(_noisy(rng, np.full(len(D["no_load_times_s"]), p0), "no_load_power_W"), 0)
            for t, p in zip(D["no_load_times_s"], pw):
                mrow.append(dict(run_id=f"N{ni + 1:02d}-{r + 1}", rotor_speed_rpm=rpm,
                                 fed_mass_kg=0.0, time_s=t, breakage_rate=math.nan,
                                 shaft_power_W=p))
    write_table(out, "compression.csv", crow)
    if mrow:
        write_table(out, "mill.csv", mrow)
    info = dict(effect=effect or "none", strength=float(strength), seed=int(seed),
                parameters=hidden, design=design)
    if truth:
        Path(truth).parent.mkdir(parents=True, exist_ok=True)
        Path(truth).write_text(json.dumps(info, indent=2) + "\n")
    return info


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m cosim.discrepancy.synthesize",
                                 description="measured data with a hidden effect")
    ap.add_argument("--list", action="store_true", help="print the effect names, one per line")
    ap.add_argument("--effect", default="none", help="effect to hide ('none': nothing)")
    ap.add_argument("--strength", type=float, default=1.0, help="x the typical size (1 = typical)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", help="data folder to write")
    ap.add_argument("--design", default="default", choices=sorted(DESIGNS))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--store", help="run store to reuse between data sets (default: OUT/.runs)")
    ap.add_argument("--root-model", help="root model file (default: the calibrated one)")
    ap.add_argument("--truth", help="write what was hidden here (outside OUT)")
    a = ap.parse_args(argv)
    if a.list:
        print("\n".join(["none", *effects_lib.EFFECTS]))
        return 0
    if not a.out:
        ap.error("--out is required")
    try:
        if a.effect != "none":
            effects_lib.get_effect(a.effect)
        info = synthesize(a.effect, a.strength, a.seed, a.out, a.design, a.workers, a.store,
                          a.root_model, a.truth)
    except ParameterError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {a.out} ({info['design']} design; hidden: "
          f"{'nothing' if info['effect'] == 'none' else 'an effect'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
