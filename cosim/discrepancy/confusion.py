"""How often the workflow names a hidden effect right: the confusion table of the README.

    python -m cosim.discrepancy.confusion --out DIR [--strengths 0.5,1,1.5] [--seeds 0]
        [--null-seeds 0,1] [--effects all] [--design default] [--confirm]

For every effect, strength and seed: synthetic data with the effect hidden
(:mod:`cosim.discrepancy.synthesize`), then the workflow on them (by default without step
4's confirmation runs: the table scores the naming). All runs share one store
(``DIR/store``) and every finished data set keeps its verdict, so an interrupted campaign
resumes where it stopped. Writes ``DIR/confusion.csv`` (one row per data set) and
``DIR/confusion.md`` (counts per effect and strength: named right, named wrong, ambiguous,
missed; false alarms on null data).
"""
import argparse
import csv
import json
import sys
from collections import Counter
from pathlib import Path

from cosim.discrepancy.synthesize import synthesize
from cosim.discrepancy.workflow import run_workflow
from model import effects as effects_lib

OUTCOMES = ("right", "wrong", "ambiguous", "missed")


def outcome(hidden, v):
    if hidden == "none":
        return "correct" if v["status"] == "no_disagreement" else "false_alarm"
    if v["status"] == "named":
        return "right" if v["effect"] == hidden else "wrong"
    if v["status"] == "ambiguous":
        return "ambiguous"
    return "missed"


def run(out, effects, strengths, seeds, null_seeds, design="default", confirm=False, workers=2,
        model_seeds=tuple(range(8)), mill_seeds=(0, 1), store=None, log=print):
    out = Path(out)
    store = Path(store) if store else out / "store"
    cases = [(e, s, sd) for e in effects for s in strengths for sd in seeds]
    cases += [("none", 1.0, sd) for sd in null_seeds]
    rows = []
    for e, s, sd in cases:
        name = f"{e}_x{s:g}_seed{sd}"
        vpath = out / "verdicts" / name / "verdict.json"
        if not vpath.exists():
            data = out / "data" / name
            synthesize(e, s, sd, data, design=design, workers=workers, store_dir=store,
                       truth=out / "truth" / f"{name}.json", progress=False)
            run_workflow(data, vpath.parent, seeds=model_seeds, mill_seeds=mill_seeds,
                         workers=workers, store_dir=store, progress=False,
                         log=lambda *a: None, confirm=confirm)
        v = json.loads(vpath.read_text())
        rows.append(dict(effect=e, strength=s, seed=sd, status=v["status"],
                         named=v["effect"] or "", between=",".join(v.get("ambiguous_between") or []),
                         outcome=outcome(e, v)))
        log(f"{name}: {v['status']} {v['effect'] or ''} -> {rows[-1]['outcome']}")
    with open(out / "confusion.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (out / "confusion.md").write_text(table_md(rows))
    return rows


def table_md(rows):
    L = ["| hidden effect | strength | data sets | named right | named wrong | ambiguous | missed |",
         "|---|---|---|---|---|---|---|"]
    keys = list(dict.fromkeys((r["effect"], r["strength"]) for r in rows if r["effect"] != "none"))
    for e, s in keys:
        sel = [r for r in rows if r["effect"] == e and r["strength"] == s]
        c = Counter(r["outcome"] for r in sel)
        wrong = ", ".join(sorted({r["named"] for r in sel if r["outcome"] == "wrong"}))
        L.append(f"| {e} | {s:g} | {len(sel)} | {c['right']} | {c['wrong']}"
                 + (f" ({wrong})" if wrong else "") + f" | {c['ambiguous']} | {c['missed']} |")
    null = [r for r in rows if r["effect"] == "none"]
    if null:
        fa = sum(r["outcome"] == "false_alarm" for r in null)
        L += ["", f"Null data (nothing hidden): {fa} false alarm(s) in {len(null)} data set(s)."]
    return "\n".join(L) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m cosim.discrepancy.confusion")
    ap.add_argument("--out", required=True)
    ap.add_argument("--effects", default="all")
    ap.add_argument("--strengths", default="0.5,1,1.5")
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--null-seeds", default="0,1")
    ap.add_argument("--design", default="default")
    ap.add_argument("--confirm", action="store_true", help="also run step 4's full runs")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--store", help="run store (default: OUT/store)")
    a = ap.parse_args(argv)
    eff = list(effects_lib.EFFECTS) if a.effects == "all" else a.effects.split(",")
    ints = lambda s: [int(x) for x in s.split(",") if x != ""]
    run(a.out, eff, [float(x) for x in a.strengths.split(",")], ints(a.seeds), ints(a.null_seeds),
        a.design, a.confirm, a.workers, store=a.store)
    print(f"table: {a.out}/confusion.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
