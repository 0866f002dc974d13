"""Command line for designs, analyses and desirability optimisation.

    python -m cosim.calibration.doe analyse  --design bbd --runs RUNS.csv --factors A,B,D,E --responses F_R,L
    python -m cosim.calibration.doe optimise --runs RUNS.csv --factors A,B,D,E --target F_R=1451.8 \\
        --target L=4.43 --range A=4.55e6:6.25e6 --range B=9.15e6:9.41e6 --fix D=8.55e6 --range E=0.635:0.645
    python -m cosim.calibration.doe design   --type bbd --factors A=4.55e6:6.25e6,B=9.15e6:9.41e6,E=0.625:0.645 \\
        --centre 5 --out sheet.csv
    python -m cosim.calibration.doe design   --type ascent --runs PB.csv --factors A,B,D,E --response F_R \\
        --base A --step-coded 0.5 --steps 8 --out path.csv

Input errors print ``error: ...`` on stderr and exit with status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from itertools import combinations
from pathlib import Path

from cosim.calibration import analysis as an
from cosim.calibration import designs as de

DEFAULT_MODEL = {"pb": "linear", "factorial": "linear", "bbd": "quadratic", "ccd": "quadratic"}


class CLIError(ValueError):
    pass


def _names(text: str, what: str) -> list[str]:
    names = [s.strip() for s in (text or "").split(",") if s.strip()]
    if not names:
        raise CLIError(f"--{what}: no names given")
    if len(set(names)) != len(names):
        raise CLIError(f"--{what}: duplicate names in {names}")
    return names


def _pair(text: str, opt: str, colon: bool = False):
    """'NAME=v' -> (NAME, float) ; with colon: 'NAME=lo:hi' -> (NAME, (lo, hi))."""
    if "=" not in text:
        raise CLIError(f"{opt} {text!r}: expected NAME={'lo:hi' if colon else 'value'}")
    name, val = (s.strip() for s in text.split("=", 1))
    try:
        if colon:
            lo, hi = val.split(":")
            return name, (float(lo), float(hi))
        return name, float(val)
    except ValueError:
        raise CLIError(f"{opt} {text!r}: expected NAME={'lo:hi' if colon else 'value'} with numbers") from None


def _write_json(path, obj):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj, indent=2))
    print(f"wrote {path}")


# -------------------------------------------------------------------------------- analyse
def cmd_analyse(args) -> int:
    factors = _names(args.factors, "factors")
    responses = _names(args.responses, "responses")
    raw = an.read_runs_csv(args.runs)
    data = an.validate_runs(raw, factors + (_names(args.dummies, "dummies") if args.dummies else []),
                            responses, source=str(args.runs))
    model = args.model or DEFAULT_MODEL[args.design]
    coding = an.infer_coding(data, factors, args.design)
    print("coding: " + "; ".join(f"{f.name} -1 = {f.low:g}, +1 = {f.high:g}" for f in coding))
    out = {"design": args.design, "runs": str(args.runs), "factors": factors, "responses": {}}
    for r in responses:
        fit = an.fit_response_surface(data, factors, r, model, coding=coding,
                                      backward=args.backward, alpha_out=args.alpha_out)
        entry = fit.to_dict()
        print()
        if args.design == "pb":
            pb = an.plackett_burman_analysis(data, factors, r, coding=coding,
                                             dummies=_names(args.dummies, "dummies") if args.dummies else None)
            print(pb.summary_text())
            print()
            entry["screening"] = pb.to_dict()
            if args.plots:
                from cosim.calibration.plots import pareto_chart
                print(f"wrote {pareto_chart(pb, Path(args.plots) / f'pareto_{r}.png')}")
        print(fit.summary_text())
        out["responses"][r] = entry
        if args.plots and args.design != "pb":
            from cosim.calibration.plots import contour_plot, surface_plot
            hold = dict(_pair(h, "--hold") for h in args.hold or [])
            for x, y in combinations(factors, 2):
                contour_plot(fit, x, y, Path(args.plots) / f"contour_{r}_{x}_{y}.png", hold)
                surface_plot(fit, x, y, Path(args.plots) / f"surface_{r}_{x}_{y}.png", hold)
            print(f"wrote contour and surface plots of {r} to {args.plots}")
    if args.json:
        _write_json(args.json, out)
    return 0


# -------------------------------------------------------------------------------- optimise
def cmd_optimise(args) -> int:
    from cosim.calibration.desirability import Goal, optimise_desirability

    factors = _names(args.factors, "factors")
    limits = dict(_pair(t, "--limits", colon=True) for t in args.limits or [])
    weights = dict(_pair(t, "--weight") for t in args.weight or [])
    importance = dict(_pair(t, "--importance") for t in args.importance or [])
    goals = []

    def goal(resp, kind, **kw):
        lo, hi = limits.get(resp, (None, None))
        kw.setdefault("low", lo)
        kw.setdefault("high", hi)
        goals.append(Goal(resp, kind, weight=weights.get(resp, 1.0), importance=importance.get(resp, 1.0), **kw))

    for t in args.target or []:
        r, v = _pair(t, "--target")
        goal(r, "target", target=v)
    for r in args.maximise or []:
        goal(r, "maximise")
    for r in args.minimise or []:
        goal(r, "minimise")
    for t in args.in_range or []:
        r, (lo, hi) = _pair(t, "--in-range", colon=True)
        goal(r, "in_range", low=lo, high=hi)
    if not goals:
        raise CLIError("give at least one goal (--target, --maximise, --minimise, --in-range)")
    responses = list(dict.fromkeys(g.response for g in goals))
    if len(responses) != len(goals):
        raise CLIError("each response may have only one goal")
    data = an.validate_runs(an.read_runs_csv(args.runs), factors, responses, source=str(args.runs))
    coding = an.infer_coding(data, factors, args.design)
    fits = [an.fit_response_surface(data, factors, r, args.model, coding=coding,
                                    backward=args.backward, alpha_out=args.alpha_out) for r in responses]
    bounds = dict(_pair(t, "--range", colon=True) for t in args.range or [])
    fixed = dict(_pair(t, "--fix") for t in args.fix or [])
    res = optimise_desirability(fits, goals, bounds, fixed, n_starts=args.starts, seed=args.seed,
                                max_solutions=args.solutions)
    print(f"{args.model} models of {', '.join(responses)} fitted to {args.runs} ({len(data)} runs)")
    print(res.summary_text(args.solutions))
    if args.json:
        _write_json(args.json, res.to_dict())
    return 0


# -------------------------------------------------------------------------------- design
def cmd_design(args) -> int:
    if args.type == "ascent":
        return _design_ascent(args)
    factors = de.parse_factor_spec(args.factors)
    kw = {"randomise": args.randomise, "seed": args.seed}
    centre = args.centre
    if args.type == "pb":
        d = de.plackett_burman(factors, args.n_runs, **kw)
    elif args.type == "bbd":
        d = de.box_behnken(factors, 3 if centre is None else centre, **kw)
    elif args.type == "ccd":
        d = de.central_composite(factors, args.alpha, 5 if centre is None else centre, **kw)
    elif args.fraction:
        d = de.fractional_factorial(factors, args.fraction, centre or 0, **kw)
    else:
        d = de.full_factorial(factors, centre or 0, **kw)
    print(d.run_sheet().to_string(index=False))
    if args.out:
        print(f"wrote {d.to_csv(args.out)} ({d.n_runs} runs)")
    return 0


def _design_ascent(args) -> int:
    if not args.runs or not args.response:
        raise CLIError("--type ascent needs --runs and --response (the first-order model is fitted to them)")
    factors = _names(args.factors, "factors")
    data = an.validate_runs(an.read_runs_csv(args.runs), factors, [args.response], source=str(args.runs))
    fit = an.fit_response_surface(data, factors, args.response, "linear")
    if (args.step_coded is None) == (args.step_natural is None):
        raise CLIError("give one of --step-coded or --step-natural")
    direction = "target" if args.target is not None else args.direction
    path = de.steepest_ascent_path(
        fit.linear_coefficients(), fit.factors, base=args.base, step_coded=args.step_coded,
        step_natural=args.step_natural, steps=args.steps, direction=direction, target=args.target,
        intercept=float(fit.params[0]), fixed=dict(_pair(t, "--fix") for t in args.fix or []))
    print(f"first-order model of {args.response}: " + ", ".join(
        f"{k} {v:+.5g}" for k, v in fit.linear_coefficients().items()) + f" (intercept {fit.params[0]:.6g})")
    print(f"base factor {path.attrs['base']}, coded step {path.attrs['step_coded']:g}, {path.attrs['direction']}; "
          "natural step " + ", ".join(f"{k} {v:+.4g}" for k, v in path.attrs["step_natural"].items()))
    print(path.to_string(index=False))
    if args.out:
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        path.to_csv(out, index=False, float_format="%.10g")
        print(f"wrote {out}")
    return 0


# -------------------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m cosim.calibration.doe",
                                description="Designs of experiments, response surfaces and desirability.")
    sub = p.add_subparsers(dest="command", required=True)

    a = sub.add_parser("analyse", aliases=["analyze"], help="regression + ANOVA of a runs CSV")
    a.add_argument("--design", choices=sorted(DEFAULT_MODEL), required=True)
    a.add_argument("--runs", required=True, help="CSV with factor and response columns (# comments allowed)")
    a.add_argument("--factors", required=True, help="comma-separated factor columns")
    a.add_argument("--responses", required=True, help="comma-separated response columns")
    a.add_argument("--model", choices=an.MODELS, help="default: linear for pb/factorial, quadratic for bbd/ccd")
    a.add_argument("--dummies", help="pb: dummy columns present in the CSV (default: reconstructed)")
    a.add_argument("--backward", action="store_true", help="hierarchical backward elimination")
    a.add_argument("--alpha-out", type=float, default=0.10)
    a.add_argument("--json", help="write the results as JSON")
    a.add_argument("--plots", help="folder for PNG plots")
    a.add_argument("--hold", action="append", help="plots: NAME=value for factors not on the axes")
    a.set_defaults(func=cmd_analyse)

    o = sub.add_parser("optimise", aliases=["optimize"], help="desirability optimisation")
    o.add_argument("--runs", required=True)
    o.add_argument("--factors", required=True)
    o.add_argument("--design", choices=sorted(DEFAULT_MODEL), default="bbd", help="for the coding of factors")
    o.add_argument("--model", choices=an.MODELS, default="quadratic")
    o.add_argument("--backward", action="store_true")
    o.add_argument("--alpha-out", type=float, default=0.10)
    o.add_argument("--target", action="append", help="RESPONSE=value")
    o.add_argument("--maximise", "--maximize", action="append", help="RESPONSE")
    o.add_argument("--minimise", "--minimize", action="append", help="RESPONSE")
    o.add_argument("--in-range", action="append", help="RESPONSE=lo:hi")
    o.add_argument("--limits", action="append", help="RESPONSE=lo:hi desirability limits (default: data range)")
    o.add_argument("--weight", action="append", help="RESPONSE=w")
    o.add_argument("--importance", action="append", help="RESPONSE=r")
    o.add_argument("--range", action="append", help="FACTOR=lo:hi (natural units; default the design box)")
    o.add_argument("--fix", action="append", help="FACTOR=value")
    o.add_argument("--starts", type=int, default=20)
    o.add_argument("--seed", type=int, default=0)
    o.add_argument("--solutions", type=int, default=3)
    o.add_argument("--json")
    o.set_defaults(func=cmd_optimise)

    d = sub.add_parser("design", help="write a run sheet")
    d.add_argument("--type", choices=["pb", "bbd", "ccd", "factorial", "ascent"], required=True)
    d.add_argument("--factors", required=True, help="A=lo:hi,B=lo:hi,... (ascent: factor names)")
    d.add_argument("--centre", "--center", type=int, help="centre points (default bbd 3, ccd 5, factorial 0)")
    d.add_argument("--n-runs", type=int, help="pb: number of runs (default: smallest multiple of 4 > k)")
    d.add_argument("--alpha", default="rotatable", help="ccd: rotatable, face or a number")
    d.add_argument("--fraction", help='factorial: pyDOE3 generators, e.g. "a b c abc"')
    d.add_argument("--randomise", "--randomize", action="store_true")
    d.add_argument("--seed", type=int)
    d.add_argument("--out")
    d.add_argument("--runs", help="ascent: runs CSV of the first-order design")
    d.add_argument("--response", help="ascent: response to climb")
    d.add_argument("--base", help="ascent: base factor (default: largest |coefficient|)")
    d.add_argument("--step-coded", type=float)
    d.add_argument("--step-natural", type=float)
    d.add_argument("--steps", type=int, default=8)
    d.add_argument("--direction", choices=["ascent", "descent"], default="ascent")
    d.add_argument("--target", type=float, help="ascent: move toward this response value")
    d.add_argument("--fix", action="append", help="ascent: FACTOR=value kept constant (listed)")
    d.set_defaults(func=cmd_design)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except BrokenPipeError:  # output piped into e.g. `head`
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (ValueError, OSError) as exc:  # our errors are ValueError subclasses
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
