"""python -m cosim.discrepancy --measured DIR --out DIR: see cosim/discrepancy/workflow.py."""
import argparse
import sys

from model.validation import ParameterError


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m cosim.discrepancy",
                                 description="locate, name and add the effect the model misses")
    ap.add_argument("--measured", required=True, help="folder with compression.csv, "
                    "compression_summary.csv and/or mill.csv")
    ap.add_argument("--out", required=True, help="output folder (verdict.json, report.md, ...)")
    ap.add_argument("--root-model", help="root model file (default: the calibrated one)")
    ap.add_argument("--seeds", type=int, default=8, help="packing seeds per compression configuration")
    ap.add_argument("--mill-seeds", type=int, default=2, help="seeds per mill condition")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--store", help="run store shared between workflows (default: OUT/runs)")
    ap.add_argument("--candidates", help="comma-separated effect names (default: all)")
    a = ap.parse_args(argv)
    from cosim.discrepancy.workflow import run_workflow
    try:
        res = run_workflow(a.measured, a.out, a.root_model, seeds=tuple(range(a.seeds)),
                           mill_seeds=tuple(range(a.mill_seeds)), workers=a.workers,
                           store_dir=a.store,
                           candidates=a.candidates.split(",") if a.candidates else None)
    except ParameterError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    v = res["verdict"]
    print(f"verdict: {v['status']}" + (f" ({v['effect']})" if v.get("effect") else "")
          + (f" (between {', '.join(v['candidates'])})" if v.get("candidates") else ""))
    print(f"report: {a.out}/report.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
