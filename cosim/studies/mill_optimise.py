"""Command line of the mill's optimisation (the study itself: :mod:`cosim.studies.optimise`).

    python -m cosim.studies.mill_optimise --out runs/mill_optimise [--fmu FILE | --direct |
        --synthetic] [--eta-required 0.6] [--power-limit 1200] [--at-time 0.2]
        [--problems speed,fastest,design,pareto] [--param segment_pool=5] [--feed-mass KG]
        [--seeds-fit 0,1] [--seeds-verify 100,101] [--n-initial 5] [--workers 2]

By default every simulation run is the mill FMU in fmpy (``cosim.studies.mill_sweep.
make_evaluator``: each (point, seed) is one run of ``--at-time`` seconds, kept in the sweep's
run store under ``--out/runs``, so an interrupted or repeated optimisation reuses finished
runs); ``--synthetic`` uses the analytic stand-in. Exit status 0, 3 when a problem is
infeasible, 2 on bad arguments.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cosim.studies.optimise import (DEFAULT_DESIGN_BOUNDS, Infeasible, fastest_speed,
                                    optimise_design, optimise_speed, pareto_front,
                                    synthetic_evaluator)

# --------------------------------------------------------------------------- command line
PROBLEMS = ("speed", "fastest", "design", "pareto")


def main(argv=None, evaluate=None) -> int:
    """Run the problems; ``evaluate`` is the seam (None: ``--synthetic`` is required).
    Exit status 0, 3 when a problem is infeasible, 2 on bad arguments."""
    ap = argparse.ArgumentParser(prog="python -m cosim.studies.mill_optimise")
    ap.add_argument("--synthetic", action="store_true",
                    help="use the analytic synthetic mill (no FMU)")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--problems", default=",".join(PROBLEMS),
                    help=f"comma-separated subset of {','.join(PROBLEMS)}")
    # defaults for the batch at 0.2 s with the default screen model (the mass through the
    # screen: 0.35 at 2840 r/min, 1.4 kW; 0.55 at 3500 r/min, 1.9 kW; README)
    ap.add_argument("--eta-required", type=float, default=0.3)
    ap.add_argument("--power-limit", type=float, default=1600.0, help="W")
    ap.add_argument("--at-time", type=float, default=0.2, help="s")
    ap.add_argument("--rpm-min", type=float, default=1500.0)
    ap.add_argument("--rpm-max", type=float, default=3600.0)
    ap.add_argument("--max-rounds", type=int, default=3)
    ap.add_argument("--backoff", type=float, default=0.0,
                    help="tighten the surrogate constraints by this many standard errors")
    ap.add_argument("--noise", type=float, default=0.06, help="synthetic mill: relative scatter")
    ap.add_argument("--fmu", default=None, help="the mill FMU (default build/AstragalusHammerMill"
                                                ".fmu, built when missing)")
    ap.add_argument("--direct", action="store_true",
                    help="run the mill's own API (the FMU's code path) instead of the FMU")
    ap.add_argument("--param", action="append",
                    help="NAME=VALUE a fixed FMU parameter for every run (e.g. segment_pool=2)")
    ap.add_argument("--feed-mass", type=float, default=None,
                    help="kg fed per run at 1 kg/s from t = 0 (default: the study's 5 segments)")
    ap.add_argument("--seeds-fit", default="0,1")
    ap.add_argument("--seeds-verify", default="100,101")
    ap.add_argument("--n-initial", type=int, default=5, help="speeds of the initial design")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--scheduler", default=None, help="dask.distributed scheduler address")
    a = ap.parse_args(argv)
    probs = [p.strip() for p in a.problems.split(",") if p.strip()]
    bad = [p for p in probs if p not in PROBLEMS]
    if bad:
        ap.error(f"--problems: unknown {bad}; choose from {', '.join(PROBLEMS)}")
    fmu_evaluator = evaluate is None and not a.synthetic
    if evaluate is None:
        if a.synthetic:
            evaluate = synthetic_evaluator(noise=a.noise)
        else:  # the FMU (or its code path), every run kept in the store under --out/runs
            from cosim.studies import mill_sweep
            try:
                fixed = {k: v[0] for k, v in mill_sweep._param_arg(a.param).items()}
                design = DEFAULT_DESIGN_BOUNDS if "design" in probs else {}
                mill_sweep.check_study_inputs(
                    [a.rpm_min, a.rpm_max], horizons=[a.at_time],
                    params=dict({k: [v] for k, v in fixed.items()},
                                **{k: list(v) for k, v in design.items() if k != "rotor_speed_rpm"}))
            except ValueError as e:
                print(f"error: {e}", file=sys.stderr)
                return 2
            kw = {} if a.feed_mass is None else dict(feed_mass_kg=a.feed_mass)
            evaluate = mill_sweep.make_evaluator(a.out, a.at_time, fmu=a.fmu, parameters=fixed,
                                                 direct=a.direct, workers=a.workers,
                                                 scheduler=a.scheduler, **kw)
    seeds = dict(seeds_fit=tuple(int(x) for x in a.seeds_fit.split(",")),
                 seeds_verify=tuple(int(x) for x in a.seeds_verify.split(",")))
    common = dict(at_time_s=a.at_time, eta_required=a.eta_required, power_limit_W=a.power_limit,
                  max_rounds=a.max_rounds, out_dir=a.out, constraint_backoff=a.backoff, **seeds)
    rb = (a.rpm_min, a.rpm_max)
    status = 0
    total = 0
    for p in probs:
        try:
            if p == "speed":
                r = optimise_speed(evaluate, rb, n_initial=a.n_initial, **common)
            elif p == "fastest":
                r = fastest_speed(evaluate, rb, n_initial=a.n_initial, **common)
            elif p == "design":
                r = optimise_design(evaluate, dict(DEFAULT_DESIGN_BOUNDS, rotor_speed_rpm=rb),
                                    **common)
            else:
                df = pareto_front(evaluate, rb, a.at_time, a.power_limit, out_dir=a.out,
                                  n_initial=a.n_initial, **seeds)
                r = df.attrs["result"]
                r["message"] = (f"pareto_front: {int((df['status'] == 'optimal').sum())} levels, "
                                f"{int(df['verified'].sum())} verified; {r['n_evaluations']} runs")
        except Infeasible as e:
            print(f"{p}: infeasible: {e}", file=sys.stderr)
            total += e.details.get("n_evaluations", 0)
            status = 3
            continue
        except ValueError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        total += r["n_evaluations"]
        print(r["message"])
    print(f"{total} simulation runs in all; outputs in {a.out}")
    if fmu_evaluator:
        from cosim.studies import mill_sweep
        mill_sweep.write_provenance(
            Path(a.out) / "optimise_provenance.json", "mill_optimise", dict(vars(a)),
            None if a.direct else Path(a.fmu or mill_sweep.FMU_DEFAULT),
            {k: v[0] for k, v in mill_sweep._param_arg(a.param).items()})
    return status


if __name__ == "__main__":
    from cosim.fmu_driver import exit_after_fmu
    exit_after_fmu(main())
