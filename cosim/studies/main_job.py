"""`make run`: the project's main job on embedded defaults.

1. A virtual uniaxial compression test of the 14 x 37.5 mm root segment at the paper's
   resolution with the default root model (the calibrated one once the campaign has
   written it), compared with the measured F_R = 1451.8 N, L = 4.43 mm.
2. A short batch mill run with that root (time series, plots, VTK).
3. The mill as an FMU (built when missing) and two studies through it, on a small
   configuration (one segment, 100 ms per run): a rotor-speed sweep and the casadi
   optimisation of the speed (least specific energy for a breakage rate under a power
   limit), verified in the FMU with fresh seeds; then the study's 30 s through the FMU's
   reduced fidelity (the batch grinding equation with the DEM's kinetics).

Everything lands under --out (default runs/main): CSV, JSON, PNG, VTK.
"""
import argparse
import json
import sys
import time
from pathlib import Path

from cosim.studies.compression import MEASURED, plot_curve


# the FMU studies' small configuration: one segment fed at 1 kg/s, 100 ms per run (the
# breakage rate is the mass through the 0.5 mm screen: the first fines pass at ~20 ms)
FMU_DEMO = dict(rpms=(2000.0, 2750.0, 3500.0), horizon_s=0.1, feed_mass_kg=0.005,
                parameters={"segment_pool": 1}, eta_required=0.2, power_limit_W=450.0,
                # the surrogate constraints tightened by 2 standard errors of the verification
                # mean: at an active limit the FMU's mean falls on either side of it about
                # equally often, and a recommended speed must meet the limit in the FMU
                constraint_backoff=2.0)


def fmu_studies(out):
    """Step 3: build the FMU if needed, a speed sweep through it and the speed optimisation
    (both in ``out``, sharing one run store)."""
    from cosim.studies import mill_sweep, optimise
    d = FMU_DEMO
    t = time.time()
    print("3/3 the mill as an FMU: build, a rotor-speed sweep through it and the casadi speed "
          "optimisation (one segment, 100 ms per run; the first use compiles the FMU's kernels, "
          "about 80 s) ...")
    from fmu.build import ensure_built
    ensure_built(mill_sweep.FMU_DEFAULT.parent, log=lambda m: print(f"   {m}"))
    runs, rows = mill_sweep.sweep(out, d["rpms"], horizons=(d["horizon_s"],), seeds=(0,),
                                  params={k: [v] for k, v in d["parameters"].items()},
                                  feed_mass_kg=d["feed_mass_kg"])
    for r in sorted(rows, key=lambda r: r["rotor_speed_rpm"]):
        print(f"   sweep {r['rotor_speed_rpm']:.0f} r/min: eta {r['breakage_rate']:.3f} at "
              f"{d['horizon_s']:g} s, mean power {r['mean_power_W']:.0f} W, "
              f"{r['specific_energy_kWh_t']:.2f} kWh/t")
    ev = mill_sweep.make_evaluator(out, d["horizon_s"], parameters=d["parameters"],
                                   feed_mass_kg=d["feed_mass_kg"])
    res = {}
    try:
        r = optimise.optimise_speed(
            ev, rpm_bounds=(min(d["rpms"]), max(d["rpms"])), at_time_s=d["horizon_s"],
            eta_required=d["eta_required"], power_limit_W=d["power_limit_W"],
            n_initial=len(d["rpms"]), max_rounds=2, out_dir=out,
            constraint_backoff=d["constraint_backoff"])
        print(f"   {r['message']}")
        res = dict(optimum=r["optimum"], status=r["status"], agreed=r["agreed"],
                   constraints_hold=r["constraints_hold"], n_evaluations=r["n_evaluations"],
                   prediction=r["prediction"], verification=r["verification"],
                   eta_required=d["eta_required"], power_limit_W=d["power_limit_W"],
                   at_time_s=d["horizon_s"])
    except optimise.Infeasible as e:
        print(f"   speed optimisation: infeasible: {e}")
        res = dict(status="infeasible", message=str(e))
    print(f"   {ev.count} FMU runs asked for by the optimisation, {ev.executed} run (the rest "
          f"from the sweep's store); {time.time() - t:.0f} s; sweep.csv, sweep.png, "
          f"optimise_speed.* and report.md in {out}")
    res_h = horizon_study(out)
    mill_sweep.write_provenance(out / "optimise_provenance.json", "mill_optimise (make run)",
                                dict(FMU_DEMO, rpms=list(d["rpms"]), seeds_fit=[0, 1],
                                     seeds_verify=[100, 101]), mill_sweep.FMU_DEFAULT,
                                d["parameters"])
    return dict(sweep=rows, optimise_speed=res, horizon=res_h)


def horizon_study(out):
    """The study's 30 s through the FMU's reduced fidelity (the DEM's breakage kinetics in
    the batch grinding equation): the batch of 5 segments at 2840 r/min."""
    import os
    import subprocess
    from cosim.studies import mill_sweep
    t = time.time()
    # in a fresh process that loads only the FMU, as an importer would
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "ASTRAMILL_NUMBA_CACHE_BASE")}
    p = subprocess.run([sys.executable, "-m", "cosim.studies.mill_horizon", "--fmu",
                        str(mill_sweep.FMU_DEFAULT), "--out", str(out)], capture_output=True,
                       text=True, env=env, timeout=600)
    if p.returncode != 0:     # reported, the other results stay
        print(f"   the study's horizon (fidelity reduced): failed: {p.stderr.strip()[-500:]}")
        return dict(status="failed", message=p.stderr.strip()[-2000:])
    rows = json.loads((out / "horizon_fmu.json").read_text())["at"]
    txt = ", ".join(f"{row['eta']:.1%} at {row['time_s']:g} s" for row in rows)
    print(f"   the study's horizon through the FMU (fidelity 'reduced', 26.3 g at 2840 r/min): "
          f"breakage rate {txt}; {rows[-1]['specific_energy_kWh_t']:.2f} kWh/t; "
          f"{time.time() - t:.1f} s; horizon_fmu.csv")
    return dict(status="ok", at=rows)


def _f(x, fmt):
    return format(x, fmt) if isinstance(x, (int, float)) and x == x else "-"


def calibration_verification(root) -> dict | None:
    """The calibrated root model's verification over unseen packings (mean, 95 % interval), or
    None for a model without one."""
    cal = (root.meta or {}).get("calibration", {})
    ver = cal.get("verification")
    if not ver or "ci_low" not in ver.get("F_R", {}):
        return None
    seeds = cal.get("verification_seeds", [])
    lvl = 100 * ver["F_R"].get("ci_level", 0.95)
    text = (f"the calibration's verification over {len(seeds)} unseen packings: "
            f"F_R = {ver['F_R']['mean']:.1f} N ({lvl:g} % CI {ver['F_R']['ci_low']:.1f}-{ver['F_R']['ci_high']:.1f}), "
            f"L = {ver['L']['mean']:.3f} mm ({lvl:g} % CI {ver['L']['ci_low']:.3f}-{ver['L']['ci_high']:.3f})")
    return dict(seeds=seeds, text=text, F_R=ver["F_R"], L=ver["L"], holds=cal.get("accepted"))


def write_report(out, summary):
    """runs/main/report.md: what make run computed, with its plots, naming the recommended
    rotor speed and its verification in the FMU."""
    c = summary["compression"]
    lines = ["# astramill: make run", "",
             f"Root model: `{summary['root_model']}`.", "",
             "## Virtual compression test (14 x 37.5 mm, r = 0.5 mm)", "",
             "| | simulated | measured | error |", "|---|---|---|---|",
             f"| F_R (N) | {c['F_R_N']:.1f} | 1451.8 | {c['error_F_R']:+.1%} |",
             f"| L (mm) | {c['L_mm']:.3f} | 4.43 | {c['error_L']:+.1%} |", ""]
    v = summary.get("calibration_verification")
    if v:
        lines[-1:-1] = [
            f"| F_R (N), calibration's verification, mean of {len(v['seeds'])} unseen packings (95 % CI) | "
            f"{v['F_R']['mean']:.1f} ({v['F_R']['ci_low']:.1f}-{v['F_R']['ci_high']:.1f}) | 1451.8 | "
            f"{v['F_R']['error_percent'] / 100:+.1%} |",
            f"| L (mm), same | {v['L']['mean']:.3f} ({v['L']['ci_low']:.3f}-{v['L']['ci_high']:.3f}) | 4.43 | "
            f"{v['L']['error_percent'] / 100:+.1%} |"]
    lines += ["The first rows are this run: one packing (seed 0).", "",
              "![force-displacement](compression/force_displacement.png)", ""]
    m = summary.get("mill")
    if m:
        f = m["final"]
        lines += ["## Hammer mill, short batch (2840 r/min)", "",
                  f"At t = {f['time_s']:.3f} s: breakage rate {f['eta']:.3f}, shaft power "
                  f"{f['power_W']:.0f} W, intact bonds {f['intact_bond_fraction']:.1%}; real-time "
                  f"factor {m['real_time_factor']:.0f}.", "",
                  "![mill](mill/mill_timeseries.png)", ""]
    fs = summary.get("fmu_studies")
    if fs:
        d = FMU_DEMO
        lines += ["## Through the FMU: rotor-speed sweep", "",
                  f"One segment ({d['feed_mass_kg'] * 1e3:g} g asked for at 1 kg/s), "
                  f"{d['horizon_s'] * 1e3:g} ms per run, packing seed 0 (small configuration; the "
                  f"README says how to run the study's).", "",
                  "| rotor speed (r/min) | breakage rate | mean shaft power (W) | specific energy (kWh/t) |",
                  "|---|---|---|---|"]
        for r in sorted(fs["sweep"], key=lambda r: r["rotor_speed_rpm"]):
            lines.append(f"| {r['rotor_speed_rpm']:.0f} | {r['breakage_rate']:.3f} | "
                         f"{r['mean_power_W']:.0f} | {_f(r['specific_energy_kWh_t'], '.2f')} |")
        lines += ["", "![sweep](fmu_studies/sweep.png)", "",
                  "![sweep eta(t)](fmu_studies/sweep_eta_time.png)", "",
                  "## Recommended rotor speed (casadi on surrogates, verified in the FMU)", ""]
        o = fs["optimise_speed"]
        if o.get("status") == "infeasible":
            lines += [f"Infeasible: {o['message']}", ""]
        else:
            rpm = o["optimum"]["rotor_speed_rpm"]
            v, pr = o["verification"], o["prediction"]
            lines += [f"Least specific energy with a breakage rate of at least "
                      f"{o['eta_required']:g} at {o['at_time_s']:g} s and a mean shaft power of at "
                      f"most {o['power_limit_W']:g} W: **{rpm:.0f} r/min** ({o['status']}; "
                      f"{o['n_evaluations']} FMU runs).", "",
                      "| quantity | surrogate | FMU, verification seeds (mean +- sd) |",
                      "|---|---|---|"]
            for k, lab in (("specific_energy_kWh_t", "specific energy (kWh/t)"),
                           ("eta", "breakage rate"), ("mean_power_W", "mean shaft power (W)")):
                if k in v:
                    lines.append(f"| {lab} | {_f(pr.get(k), '.4g')} | {_f(v[k]['mean'], '.4g')} "
                                 f"+- {_f(v[k]['sd'], '.2g')} |")
            lines += ["", f"Constraints hold in the FMU itself: {o['constraints_hold']}; surrogate "
                      f"and FMU agree: {o['agreed']}.", "",
                      "![optimisation](fmu_studies/optimise_speed.png)", "",
                      "Details: [fmu_studies/report.md](fmu_studies/report.md).", ""]
        h = fs.get("horizon") or {}
        if h.get("status") == "ok":
            lines += ["## The study's horizon (FMU, fidelity 'reduced')", "",
                      "The batch of 5 segments (26.3 g) at 2840 r/min over 30 s: the batch "
                      "grinding equation with the DEM's own breakage kinetics (README, \"The "
                      "study's horizon\"). Breakage rate = mass through the 0.5 mm screen / fed.", "",
                      "| time (s) | breakage rate | specific energy (kWh/t) |", "|---|---|---|"]
            lines += [f"| {r['time_s']:g} | {r['eta']:.1%} | {r['specific_energy_kWh_t']:.2f} |"
                      for r in h["at"]]
            lines += ["", "Series: [fmu_studies/horizon_fmu.csv](fmu_studies/horizon_fmu.csv).", ""]
    (out / "report.md").write_text("\n".join(lines) + "\n")
    return out / "report.md"


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m cosim.studies.main_job")
    ap.add_argument("--out", default="runs/main")
    ap.add_argument("--skip-mill", action="store_true")
    ap.add_argument("--skip-fmu", action="store_true")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    from model.parameters import load_root_model
    from model.scenarios.uniaxial_compression import run_compression_test, CompressionSettings
    root = load_root_model()
    print(f"root model: {root.name} ({root.source_path})")
    print("1/3 virtual compression test (14 x 37.5 mm, r = 0.5 mm) ...")
    t = time.time()
    res = run_compression_test(root, CompressionSettings(progress=True, vtk_every_m=0.5e-3),
                               out / "compression")
    plot_curve(res, out / "compression" / "force_displacement.png")
    eF = (res.F_R_N - MEASURED["F_R_N"]) / MEASURED["F_R_N"]
    eL = (res.L_mm - MEASURED["L_mm"]) / MEASURED["L_mm"]
    print(f"   F_R = {res.F_R_N:.1f} N (measured {MEASURED['F_R_N']}, error {eF:+.2%})")
    print(f"   L   = {res.L_mm:.3f} mm (measured {MEASURED['L_mm']}, error {eL:+.2%})")
    print(f"   {res.n_particles} spheres, {res.n_bonds} bonds, {res.broken_bonds} broken, "
          f"{time.time() - t:.0f} s; curve, plot and VTK in {out / 'compression'}")
    summary = dict(root_model=root.name, compression=dict(F_R_N=res.F_R_N, L_mm=res.L_mm,
                                                          error_F_R=eF, error_L=eL))
    ver = calibration_verification(root)
    if ver:  # one packing (seed 0) against the calibration's mean over its unseen packings
        print(f"   (one packing, seed 0; {ver['text']})")
        summary["calibration_verification"] = ver
    if not a.skip_mill:
        from cosim.studies import mill_sweep
        print("2/3 hammer mill: short batch run at 2840 r/min with the same root ...")
        t = time.time()
        m = mill_sweep.run(root, out / "mill")
        f = m["final"]
        print(f"   t = {f['time_s']:.3f} s: eta = {f['eta']:.4f}, shaft power = {f['power_W']:.1f} W, "
              f"intact bonds {f['intact_bond_fraction']:.1%}; real-time factor "
              f"{m['real_time_factor']:.0f} ({time.time() - t:.0f} s); outputs in {out / 'mill'}")
        summary["mill"] = m
    if not a.skip_fmu:
        summary["fmu_studies"] = fmu_studies(out / "fmu_studies")
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float) + "\n")
    rep = write_report(out, summary)
    fs = summary.get("fmu_studies")
    if fs:
        print("\n   rotor speed | breakage rate | mean power | specific energy")
        for r in sorted(fs["sweep"], key=lambda r: r["rotor_speed_rpm"]):
            print(f"   {r['rotor_speed_rpm']:6.0f} r/min | {r['breakage_rate']:13.3f} | "
                  f"{r['mean_power_W']:8.0f} W | {_f(r['specific_energy_kWh_t'], '.2f')} kWh/t")
        o = fs["optimise_speed"]
        if o.get("status") != "infeasible":
            v = o["verification"]
            print(f"   recommended rotor speed: {o['optimum']['rotor_speed_rpm']:.0f} r/min "
                  f"(verified in the FMU: eta {v['eta']['mean']:.3f} +- {v['eta']['sd']:.3f}, "
                  f"{v['mean_power_W']['mean']:.0f} W, constraints hold: {o['constraints_hold']})")
    print(f"summary: {out / 'summary.json'}, report: {rep}")
    return 0


if __name__ == "__main__":
    from cosim.fmu_driver import exit_after_fmu
    exit_after_fmu(main())
