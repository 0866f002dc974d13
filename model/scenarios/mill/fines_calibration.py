"""The fines law's parameters from the calibrated root model itself (model.laws.fines).

    python -m model.scenarios.mill.fines_calibration --seeds 0,1 --until 0.15 \\
        --out model/parameters/fines_law.json

Derivation. The bonds of the calibrated root model (fitted to the compression test) decide
when a piece of the element's size breaks: an element breaks off its neighbours when one of
its bonds fails. The mill is run with the engine's impact log on; every impact of an
element on a wall (hammers, ring, chamber, chute) is a trial, and it is a breakage when a
bond of that element fails within ``window_s`` after it (the contact lasts some 10-50 us;
the default 0.1 ms lets the stress reach the bonds). The trials are fitted, by maximum
likelihood, with Vogel & Peukert's form at the element size x_el = 2 r',

    P(break | W) = 1 - (1 - p_0) exp(-f_mat x_el max(0, W - xW_min / x_el)),

where p_0 (a bond failing in the window for another reason: loading by the neighbours)
is a nuisance parameter. The law below the element size is this law continued with
Vogel & Peukert's size scaling (x W_min constant, f_mat constant): the assumption, with the
progeny exponent q = 1 (Gaudin-Schuhmann) and the class ratio 2, is that the root's
tissue follows it below 3 mm, which no measurement of the study checks.

The fit runs the mill with the fragment screen (the trials are the bonds' own breakage) and
records the root model's bonds beside the law (``root_bond``): a mill with another root model
scales the law to its bonds (``model.scenarios.mill.fines.strength_scaled_law``: f_mat x
e_fit / e, e the elastic energy a bond holds at failure), so a stronger root makes fewer
fines without a new fit (``--root-model`` fits another root directly). An entry may instead
carry the fit of another element size (``carry_from_element_radius_m``; the committed 1.5 mm
entry carries the 1.0 mm fit, see its ``carry_note``); a new fit at such a size is stored as
its ``own_law`` and the carry stays.

Why not the compression test's energy directly: the work to F_R, F_R L / 2 = 3.2 J over the
segment's 5.3 g, is 611 J/kg at the segment's volume-equivalent diameter of 22 mm, so
x W_min = 13.6 J m/kg; every sub-element threshold would then be above 4.5 kJ/kg, far
above the largest specific impact energies in the mill (about 0.7 kJ/kg at 2840 r/min): no
fines at all, against the study's measured breakage. The quasi-static work stores energy
in the whole segment; an impact breaks from the contact, at far less energy per mass.
"""
import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from model.parameters import HERE as PARAMS_DIR
from model.validation import ParameterError, check_range

DEFAULT_OUT = PARAMS_DIR / "fines_law.json"
WALL_PARTS = ("rotor", "toothed_ring", "chamber", "inlet_chute", "end_wall_front",
              "end_wall_back", "screen")


def impact_trials(mill, until_s, window_s=1e-4, step_s=2e-3, log=print):
    """Run ``mill`` to ``until_s`` with the impact log; returns (W J/kg, broke 0/1) of every
    wall impact on an element that had an intact bond."""
    sim = mill.sim
    sim.record_impacts = True
    intact0 = sim.bond_intact.copy()  # parked segments' bonds are switched on when fed
    rows = []
    t_end = float(until_s)
    walls = [-1 - w.index for w in sim.walls if w.name in WALL_PARTS]
    while sim.time_s < t_end - 0.5 * mill.dt:
        mill.advance(min(sim.time_s + step_s, t_end))
        lg = sim.take_impacts()
        sel = np.isin(lg["partner"], walls)
        rows.append((lg["particle"][sel], lg["time_s"][sel], lg["specific_energy_J_kg"][sel]))
        log(f"  t = {sim.time_s:.4f} s: {int(sel.sum())} wall impacts")
    sim.record_impacts = False
    p = np.concatenate([r[0] for r in rows])
    t = np.concatenate([r[1] for r in rows])
    W = np.concatenate([r[2] for r in rows])
    # bonds of each particle that were ever intact during the run, with their break times
    ever = (sim.bond_intact == 1) | (sim.bond_break_time > 0) | (intact0 == 1)
    bt = np.where(sim.bond_intact == 1, np.inf, sim.bond_break_time)
    bi, bj = sim.bond_i[ever], sim.bond_j[ever]
    btv = bt[ever]
    ends = np.concatenate([bi, bj])
    times = np.concatenate([btv, btv])
    order = np.lexsort((times, ends))
    ends, times = ends[order], times[order]
    start = np.searchsorted(ends, np.arange(sim.n_particles + 1))
    fed_at = np.full(sim.n_particles, np.inf)
    for k, (a, b) in enumerate(mill.seg_range):
        if mill.fed[k]:
            fed_at[a:b] = mill.fed_time[k]
    W_out, broke = [], []
    for k in range(len(p)):
        i = p[k]
        ti = times[start[i]:start[i + 1]]
        if ti.size == 0 or t[k] < fed_at[i]:
            continue
        alive = ti > t[k]
        if not alive.any():
            continue  # a loose element: nothing left to break at the element scale
        W_out.append(W[k])
        broke.append(bool(np.any((ti > t[k]) & (ti <= t[k] + window_s))))
    return np.array(W_out), np.array(broke, dtype=float)


def _prob(theta, W, x_el):
    f, xw, p0 = theta
    return 1.0 - (1.0 - p0) * np.exp(-f * x_el * np.maximum(0.0, W - xw / x_el))


def fit_element_breakage(W, broke, x_el):
    """Maximum likelihood (f_mat, xW_min, p_0) of the trials; with standard errors from
    the observed information (numerical Hessian of the log-likelihood)."""
    from scipy.optimize import minimize
    W = np.asarray(W, float)
    y = np.asarray(broke, float)
    if len(W) < 20 or y.sum() < 5:
        raise ParameterError(f"too few trials to fit the fines law: {len(W)} impacts, "
                             f"{int(y.sum())} breakages (need >= 20 and >= 5): run longer")

    def nll(z):
        theta = (math.exp(z[0]), math.exp(z[1]), 1.0 / (1.0 + math.exp(-z[2])))
        p = np.clip(_prob(theta, W, x_el), 1e-12, 1 - 1e-12)
        return -float(np.sum(y * np.log(p) + (1 - y) * np.log(1 - p)))
    best = None
    for w0 in np.percentile(W, [30, 60, 80, 90]):  # starts: thresholds over the spectrum
        for f0 in (0.1, 1.0, 10.0):
            z0 = [math.log(f0), math.log(max(w0, 1.0) * x_el), -3.0]
            r = minimize(nll, z0, method="Nelder-Mead",
                         options=dict(xatol=1e-6, fatol=1e-8, maxiter=4000))
            if best is None or r.fun < best.fun:
                best = r
    z = best.x
    theta = (math.exp(z[0]), math.exp(z[1]), 1.0 / (1.0 + math.exp(-z[2])))
    # standard errors in the log parameters from a numerical Hessian
    h = 1e-3
    H = np.zeros((3, 3))
    for a in range(3):
        for b in range(3):
            e_a = np.eye(3)[a] * h
            e_b = np.eye(3)[b] * h
            H[a, b] = (nll(z + e_a + e_b) - nll(z + e_a - e_b) - nll(z - e_a + e_b)
                       + nll(z - e_a - e_b)) / (4 * h * h)
    try:
        cov = np.linalg.inv(H)
        se_log = np.sqrt(np.maximum(np.diag(cov), 0.0))
    except np.linalg.LinAlgError:
        se_log = np.full(3, np.nan)
    null = -float(np.sum(y * np.log(y.mean()) + (1 - y) * np.log(1 - y.mean())))
    return dict(f_mat_kg_J_m=theta[0], xWmin_J_m_kg=theta[1], background_p0=theta[2],
                relative_se_f_mat=float(se_log[0]), relative_se_xWmin=float(se_log[1]),
                log_likelihood=-best.fun, log_likelihood_constant_p=-null,
                likelihood_ratio=2 * (null - best.fun), n_trials=int(len(W)),
                n_breakages=int(y.sum()))


def binned_table(W, broke, edges=(0, 10, 30, 60, 100, 150, 200, 300, 400, 600, 1e9)):
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        s = (W >= a) & (W < b)
        if s.sum():
            out.append(dict(W_from_J_kg=a, W_to_J_kg=b if b < 1e8 else None, n=int(s.sum()),
                            breakage_fraction=float(broke[s].mean())))
    return out


def _git_commit():
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).resolve().parents[3], timeout=10).stdout.strip()
    except Exception:  # noqa: BLE001 (provenance only)
        return None


def _one_seed(args):
    seed, until, rpm, window, r_el, root_file = args
    import warnings
    from model.parameters import load_root_model
    from model.scenarios.mill import HammerMill, MillSettings
    root = load_root_model(root_file) if root_file else None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        # the fragment screen: the trials are the bonds' own breakage, which the fines
        # law's mass loss and screen passage must not feed back on (the fits of every
        # committed entry were made so)
        mill = HammerMill(root, MillSettings(seed=seed, duration_s=until, rotor_speed_rpm=rpm,
                                             element_radius_m=r_el, screen_model="fragments"))
    W, y = impact_trials(mill, until, window, log=lambda *a: None)
    return seed, W, y, float(2 * mill.r_el)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m model.scenarios.mill.fines_calibration",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--until", type=float, default=0.15, help="simulated s per seed")
    ap.add_argument("--rotor-speed", type=float, default=2840.0, help="r/min")
    ap.add_argument("--window", type=float, default=1e-4, help="s after an impact")
    ap.add_argument("--element-radius", type=float, default=1.5e-3,
                    help="m (the law's element size; the default is the mill's)")
    ap.add_argument("--root-model", default=None,
                    help="root model file (default: the calibrated one)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=str(DEFAULT_OUT))
    a = ap.parse_args(argv)
    check_range("until", a.until, 0.0, 10.0, lo_open=True, unit="s")
    check_range("window", a.window, 0.0, 1e-2, lo_open=True, unit="s")
    seeds = [int(s) for s in a.seeds.split(",")]
    t0 = time.time()
    jobs = [(s, a.until, a.rotor_speed, a.window, a.element_radius, a.root_model) for s in seeds]
    if a.workers > 1 and len(jobs) > 1:
        from concurrent.futures import ProcessPoolExecutor
        with ProcessPoolExecutor(min(a.workers, len(jobs))) as ex:
            res = list(ex.map(_one_seed, jobs))
    else:
        res = [_one_seed(j) for j in jobs]
    W = np.concatenate([r[1] for r in res])
    y = np.concatenate([r[2] for r in res])
    x_el = res[0][3]
    fit = fit_element_breakage(W, y, x_el)
    from model.parameters import load_root_model
    from model.scenarios.mill.coarse_graining import root_hash
    root = load_root_model(a.root_model)
    out = dict(
        meta=dict(
            name="fines_law", law="model.laws.fines (Vogel & Peukert 2003 selection, "
                                  "Gaudin-Schuhmann progeny)",
            derivation=__doc__.split("\n\n", 2)[2].strip(),
            assumptions=["the law below the element size continues the element-scale "
                         "breakage of the calibrated bonds with x W_min and f_mat constant "
                         "(Vogel & Peukert's size scaling)",
                         "progeny exponent q = 1 and class ratio 2 (not measured)",
                         f"a breakage is a bond of the struck element failing within "
                         f"{a.window:g} s of a wall impact"],
            root_model=root.name if hasattr(root, "name") else "astragalus_root_calibrated",
            root_model_hash=root_hash(root), root_bond=dict(root.bond),
            element_diameter_m=x_el,
            command="python -m model.scenarios.mill.fines_calibration " + " ".join(
                argv if argv is not None else sys.argv[1:]),
            seeds=seeds, until_s=a.until, rotor_speed_rpm=a.rotor_speed, window_s=a.window,
            element_radius_m=a.element_radius,
            commit=_git_commit(), date=time.strftime("%Y-%m-%d"),
            wall_s=round(time.time() - t0, 1)),
        law=dict(f_mat_kg_J_m=fit["f_mat_kg_J_m"], xWmin_J_m_kg=fit["xWmin_J_m_kg"],
                 progeny_exponent=1.0, class_ratio=2.0),
        fit=fit, trials=binned_table(W, y),
        thresholds_J_kg={f"{x * 1e3:g} mm": fit["xWmin_J_m_kg"] / x
                         for x in (x_el, x_el / 2, x_el / 4, 0.5e-3)})
    out["element_radius_m"] = a.element_radius
    entries = []
    if Path(a.out).exists():  # one entry per element radius: replace this radius's
        from model.scenarios.mill.fines import fines_law_entries
        same = lambda e: (e.get("element_radius_m") is not None  # noqa: E731
                          and abs(e["element_radius_m"] - a.element_radius) <= 1e-9)
        old = [e for e in fines_law_entries(a.out) if same(e)]
        entries = [e for e in fines_law_entries(a.out) if not same(e)]
        if old and old[0].get("carry_from_element_radius_m") is not None:
            # this radius uses a carried law (the file says why): the new fit is kept as
            # its own law beside it, the choice stays
            out["own_law"] = out.pop("law")
            out.update({k: old[0][k] for k in ("carry_from_element_radius_m", "carry_note")
                        if k in old[0]})
            print(f"element_radius_m = {a.element_radius:g} m uses the law carried from "
                  f"{out['carry_from_element_radius_m']:g} m; this fit is stored as 'own_law'")
    entries = sorted(entries + [out], key=lambda e: e.get("element_radius_m") or 0.0)
    Path(a.out).write_text(json.dumps(dict(entries=entries), indent=2) + "\n")
    print(json.dumps(dict(law=out.get("law", out.get("own_law")), fit=fit), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
