"""The calibration campaign of the root's bond model with our engine (the study's procedure).

    python -m cosim.calibration.campaign --targets F_R=1451.8,L=4.43 --out runs/calibration

runs, without a person in the loop:

1. **Plackett-Burman screening** (12 runs) of the five bond parameters A-E at the two levels of
   ``levels.json`` (derived from the tissue's physics, see :func:`physics_levels`), packing
   seed ``seed``; effects and t-tests against the 6 dummy columns for F_R and L. One more run
   at the design centre (same seed) shows the curvature and is the origin of the ascent.
2. Factors with p > alpha (0.05) for both responses are fixed at their centre. At least 3
   factors go on (a Box-Behnken design needs 3; the most significant are kept), at most
   ``max_bbd_factors`` (4, as in the study). **Steepest ascent** on these from the design
   centre along the Gauss-Newton direction of the two PB first-order models: the smallest
   coded move that brings both predicted responses onto their targets,
   ``dx = pinv(J) r`` with ``J_ij = b_ij / T_i`` (coded coefficients over the targets) and
   ``r_i = (T_i - y0_i) / T_i``, y0 the simulated centre point (not the PB intercept, the
   corners' mean, which curvature can put on the wrong side of a target); the step is ``dx / steps_to_target``, so the linear models
   reach the targets after ``steps_to_target`` (4) steps. The path is built with
   :func:`cosim.calibration.designs.steepest_ascent_path`. Steps run in order (batches of
   as many runs as the executor has slots); the combined error
   ``e = sqrt(((F_R - F*)/F*)^2 + ((L - L*)/L*)^2)`` decides: the ascent stops after the error
   turned up, i.e. when ``ascent_patience`` (2) steps in a row are worse than the best one so
   far (one bad step can be the jitter of a brittle failure), and the best step is the centre
   of
3. a **Box-Behnken design** with ``centre_points`` (5) centre replicates on packing seeds
   ``seed, seed+1, ...`` (pure error = specimen-to-specimen scatter); the edge runs cycle
   through the same seeds, so the residual holds the same scatter (a valid lack-of-fit test)
   and the seeds of the centre points are not mistaken for curvature (``--bbd-seeds common``
   puts every edge run on ``seed`` instead). Half-range
   of each factor: one ascent step, at least ``bbd_min_half_range`` (0.25) of its PB
   half-range. Full quadratic models of F_R and L with ANOVA and lack of fit.
4. **Desirability optimum** (target goals for both responses, limits symmetric around the
   target) inside the Box-Behnken box (widened to +-``opt_extrapolate`` = 1.5 coded units only
   when the surfaces cannot reach the aim inside it); of the solutions with the best
   desirability, the one nearest the design centre (the best-supported prediction).
   **Bias correction** on the *correction seeds*: the optimum is run on them; unless both
   means are within ``tol`` (0.5 %), up to ``refine`` (2) more rounds aim the surfaces at
   target - the mean bias (mean - prediction) of all rounds so far, and after the last round
   the calibration is the optimum at that pooled aim. (A brittle specimen's response jitters
   with the parameters as well as with the packing, by ~4 % a run here, so each round's bias
   is a noisy estimate of the same surface bias: pooling averages that noise away, where
   re-aiming at the latest round's bias, or keeping the round that happened to land nearest
   the target, chases it.) How many correction seeds (``correction_seeds`` 0 = auto): the
   verified mean's error is the pooled bias's error (sd cv/sqrt(n_c R), R = refine + 1
   rounds) plus the verification's own noise (cv/sqrt(n_v)), cv the seed-to-seed scatter of
   the Box-Behnken centre points; n_c is the smallest number with
   ``reach_z x cv x sqrt(1/(n_c R) + 1/n_v) <= goal`` (1 x, 1.5 %) for both responses, within
   [``min_correction_seeds``, ``max_correction_seeds``] = [3, 12]; where even n_c -> inf
   cannot meet it (cv / sqrt(n_v) > goal / z), n_c = n_v: more correction seeds then buy
   little. The report states the resulting probability of meeting the goal.
5. **Verification** on ``verify_seeds`` (6) packings used for nothing else (from
   ``verification_seed0``, default ``seed + 100``), run once, at the end: the reported result
   is their mean with its ``ci_level`` (95 %) t-interval. The calibration *holds* when, for F_R
   and L, the interval contains the measured value and the mean is within ``goal_percent``
   (1.5 %) of it. Three seed sets, kept apart and written into the report and the parameter
   file: design seeds (``seed ...``: screening, ascent, Box-Behnken), correction seeds (the
   next ones), verification seeds.
6. The calibrated root model (the base model with the calibrated bond) is written with its
   provenance (targets, specimen, design tables, fits, verification, git hash, date) to
   ``model/parameters/astragalus_root_calibrated.json``, the loader's default - only for a
   campaign at the paper's specimen and resolution with the real engine; other campaigns
   write it to the output folder unless ``--write-params`` says otherwise.

Every run goes through one executor (:mod:`cosim.calibration.executor`) and its result is
stored under the key of its full inputs as soon as it finishes. Each stage decides its next
runs only from stored results, so an interrupted campaign resumes by running the same
command again, and the report (``OUT/report.md``, :mod:`cosim.calibration.report`) is the
same byte for byte (apart from its provenance block).

Running it::

    # the real campaign: paper specimen 14 x 37.5 mm, r = 0.5 mm (6505 spheres), 1 m/s,
    # local process pool with one worker per core (1 numba thread each); writes and makes
    # default model/parameters/astragalus_root_calibrated.json
    python -m cosim.calibration.campaign --targets F_R=1451.8,L=4.43 --out runs/calibration
    # interrupted (Ctrl-C, kill, reboot)? the same command resumes; only missing runs are run
    # quick look with a small specimen (targets scaled to equal stress/strain; parameters go
    # to OUT/astragalus_root_calibrated.json, the committed default is not touched)
    python -m cosim.calibration.campaign --preset quick --out runs/calibration-quick
    # on a Dask cluster (workers need this repository on PYTHONPATH and its .venv):
    #   dask scheduler   /   dask worker tcp://HOST:8786 --nworkers 8 --nthreads 1
    python -m cosim.calibration.campaign --out runs/calibration --scheduler tcp://HOST:8786

Targets are given for the study's 14 x 37.5 mm segment; for a smaller specimen (``--preset
quick``/``tiny``) they are scaled to the same stress (F by the cross-section) and strain (L by
the length) unless ``--no-scale-targets``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import pandas as pd

from cosim.calibration.analysis import fit_response_surface, plackett_burman_analysis
from cosim.calibration.designs import Factor, box_behnken, plackett_burman, steepest_ascent_path
from cosim.calibration.desirability import Goal, optimise_desirability
from cosim.calibration.executor import (SYNTHETIC_VERSION, RunStore, make_executor, model_code_tag,
                                        normalise, run_key)

REPO = Path(__file__).resolve().parents[2]
LEVELS_FILE = Path(__file__).resolve().with_name("levels.json")
DEFAULT_PARAMS = REPO / "model" / "parameters" / "astragalus_root_calibrated.json"
MEASURED = {"F_R": 1451.8, "L": 4.43}
REFERENCE_SPECIMEN = {"diameter_m": 14e-3, "length_m": 37.5e-3}
RESPONSES = ("F_R", "L")
UNITS = {"F_R": "N", "L": "mm"}
FACTORS = ("A", "B", "C", "D", "E")
PRESETS = {
    "paper": dict(diameter_m=14e-3, length_m=37.5e-3, particle_radius_m=0.5e-3),  # 6505 spheres
    "quick": dict(diameter_m=7e-3, length_m=15e-3, particle_radius_m=0.5e-3),     # ~650 spheres
    "tiny": dict(diameter_m=5e-3, length_m=10e-3, particle_radius_m=0.5e-3),      # ~220 spheres
}


class CampaignError(RuntimeError):
    """The campaign cannot go on (a failed run, an impossible design ...)."""


# --------------------------------------------------------------------------------------
# levels
# --------------------------------------------------------------------------------------
def _sig(x, digits):
    return float(f"{x:.{digits}g}")


def physics_levels(reference: dict) -> dict:
    """PB levels {factor: (low, high)} (E in mm) from the physics inputs of ``levels.json``.

    * A: S_n = E_t / l, l = 2r, E_t in ``tissue_modulus_range_Pa``;
    * B: S_s = ratio x centre S_n, ratio in ``shear_to_normal_stiffness_range``;
    * E: R_B = lambda r, lambda in ``bond_radius_ratio_range``;
    * C: bracket x s*, s* = sigma_f / a_b, sigma_f = F_R / (pi D^2/4), bonded area fraction
      a_b = (3/8) phi Z lambda_c^2 at the centre lambda_c;
    * D: C's levels x ``shear_to_normal_strength_ratio``.
    """
    r = reference["particle_radius_m"]
    n = int(reference.get("significant_digits", 2))
    l_bond = 2.0 * r
    e_lo, e_hi = reference["tissue_modulus_range_Pa"]
    a = (e_lo / l_bond, e_hi / l_bond)
    k_lo, k_hi = reference["shear_to_normal_stiffness_range"]
    sn_c = 0.5 * (a[0] + a[1])
    b = (k_lo * sn_c, k_hi * sn_c)
    lam_lo, lam_hi = reference["bond_radius_ratio_range"]
    e = (lam_lo * r * 1e3, lam_hi * r * 1e3)
    lam_c = 0.5 * (lam_lo + lam_hi)
    sigma_f = reference["measured_F_R_N"] / (math.pi * reference["specimen_diameter_m"] ** 2 / 4)
    a_b = 3.0 / 8.0 * reference["solid_fraction"] * reference["bonds_per_sphere"] * lam_c ** 2
    s_star = sigma_f / a_b
    f_lo, f_hi = reference["strength_bracket"]
    c = (f_lo * s_star, f_hi * s_star)
    q = reference["shear_to_normal_strength_ratio"]
    d = (c[0] * q, c[1] * q)
    return {k: (_sig(v[0], n), _sig(v[1], n)) for k, v in zip(FACTORS, (a, b, c, d, e))}


def load_levels(path=None) -> dict:
    lv = json.loads(Path(path or LEVELS_FILE).read_text())
    for f in FACTORS:
        if f not in lv["factors"]:
            raise CampaignError(f"levels file {path}: factor {f} missing")
        lo, hi = lv["factors"][f]["low"], lv["factors"][f]["high"]
        if not lo < hi:
            raise CampaignError(f"levels file: factor {f} low {lo} must be below high {hi}")
    return lv


# --------------------------------------------------------------------------------------
# configuration
# --------------------------------------------------------------------------------------
@dataclass
class CampaignConfig:
    out: str = "runs/calibration"
    targets: dict = field(default_factory=lambda: dict(MEASURED))
    reference_specimen: dict = field(default_factory=lambda: dict(REFERENCE_SPECIMEN))
    scale_targets: bool = True
    preset: str = "paper"
    diameter_m: float = 14e-3
    length_m: float = 37.5e-3
    particle_radius_m: float = 0.5e-3
    speed_m_s: float = 1.0
    seed: int = 0
    runner: str = "compression"       # compression | synthetic
    base_model: str = "astragalus_root_base"
    levels_file: str = str(LEVELS_FILE)
    alpha: float = 0.05
    pb_runs: int = 12
    min_bbd_factors: int = 3
    max_bbd_factors: int = 4
    steps_to_target: int = 4
    max_ascent_steps: int = 12
    ascent_patience: int = 2          # stop when this many steps in a row are worse than the best
    ascent_seeds: int = 1             # each ascent step (and the PB centre) on this many seeds, mean
    ascent_batch: int = 0             # 0: the executor's slots (does not change the result)
    bbd_min_half_range: float = 0.25
    bbd_seeds: str = "cycle"          # cycle | common (edge runs all on ``seed``)
    centre_points: int = 5
    verify_seeds: int = 6             # verification only, never looked at before the end
    verification_seed0: int | None = None  # first verification seed (default seed + 100)
    correction_seeds: int = 0         # 0: chosen from the Box-Behnken centre scatter (correction_count)
    min_correction_seeds: int = 3
    max_correction_seeds: int = 12
    reach_z: float = 1.0              # the rule: z x sd of the verified mean's error <= goal
    goal_percent: dict = field(default_factory=lambda: {"F_R": 1.5, "L": 1.5})
    ci_level: float = 0.95
    refine: int = 2
    tol_percent: dict = field(default_factory=lambda: {"F_R": 0.5, "L": 0.5})
    opt_starts: int = 30
    opt_extrapolate: float = 1.5      # widened box (coded) when the aim is out of the design box
    stop_drop_ratio: float = 0.6
    min_post_peak_strain: float = 0.02
    write_params: str | None = None   # None: default rule (see module doc); "" : do not write
    figures: bool = True

    def sim_targets(self) -> dict:
        """Targets for the simulated specimen (scaled to equal stress and strain)."""
        t = dict(self.targets)
        if self.scale_targets:
            ref = self.reference_specimen
            t["F_R"] = t["F_R"] * (self.diameter_m / ref["diameter_m"]) ** 2
            t["L"] = t["L"] * (self.length_m / ref["length_m"])
        return t

    def is_paper_resolution(self) -> bool:
        p = PRESETS["paper"]
        return (self.runner == "compression" and all(
            math.isclose(getattr(self, k), v, rel_tol=1e-9) for k, v in p.items()))

    def params_path(self) -> Path | None:
        if self.write_params == "":
            return None
        if self.write_params:
            return Path(self.write_params)
        return DEFAULT_PARAMS if self.is_paper_resolution() else Path(self.out) / "astragalus_root_calibrated.json"


def combined_error(F, L, targets) -> float:
    return float(math.hypot((F - targets["F_R"]) / targets["F_R"], (L - targets["L"]) / targets["L"]))


def _git(*args) -> str:
    try:
        return subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True,
                              timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def git_state() -> dict:
    head = _git("rev-parse", "HEAD")
    dirty = bool(_git("status", "--porcelain", "--untracked-files=no"))
    return {"commit": head or "unknown", "dirty": dirty}


# --------------------------------------------------------------------------------------
# campaign
# --------------------------------------------------------------------------------------
class Campaign:
    """The procedure. ``run()`` returns a result dict (tables, fits, decisions) that
    :func:`cosim.calibration.report.write_report` turns into the report."""

    def __init__(self, config: CampaignConfig, executor, store: RunStore | None = None, log=None):
        self.cfg = config
        self.ex = executor
        self.store = store or RunStore(config.out)
        self.log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
        self.levels = load_levels(config.levels_file)
        from model.parameters import load_root_model
        self.base = load_root_model(config.base_model)
        self.targets = config.sim_targets()
        self.code_tag = SYNTHETIC_VERSION if config.runner == "synthetic" else model_code_tag()
        self.pb_factors = [Factor(f, lv["low"], lv["high"], lv["unit"])
                           for f, lv in ((f, self.levels["factors"][f]) for f in FACTORS)]
        self.limits = {f: tuple(self.levels["limits"][f]) for f in FACTORS}
        self.used: dict[str, list[str]] = {}
        self._seed_of: dict[str, int] = {}

    # ---------------------------------------------------------------- inputs
    def settings(self) -> dict:
        from model.scenarios.uniaxial_compression import CompressionSettings
        s = CompressionSettings(diameter_m=self.cfg.diameter_m, length_m=self.cfg.length_m,
                                platen_speed_m_s=self.cfg.speed_m_s,
                                particle_radius_m=self.cfg.particle_radius_m,
                                stop_drop_ratio=self.cfg.stop_drop_ratio,
                                min_post_peak_strain=self.cfg.min_post_peak_strain)
        d = asdict(s)
        for k in ("seed", "packing_file", "vtk_every_m", "progress"):
            d.pop(k)
        return d

    def bond_si(self, natural: dict) -> dict:
        """Bond parameters (SI keys) from natural factor values {A..E} (E in mm)."""
        return {self.levels["factors"][f]["key"]: float(natural[f]) * float(self.levels["factors"][f]["to_si"])
                for f in FACTORS}

    def inputs(self, natural: dict, seed: int) -> dict:
        b = self.base
        model = {"materials": b.materials, "interactions": b.interactions, "specimen": b.specimen,
                 "bond": self.bond_si(natural)}
        return normalise({"runner": self.cfg.runner, "code": self.code_tag, "model": model,
                          "settings": self.settings(), "seed": int(seed)})

    def evaluate(self, rows: list[dict], seeds: list[int], stage: str, desc: str) -> list[dict]:
        items = [self.inputs(r, s) for r, s in zip(rows, seeds)]
        recs = self.ex.run(items, self.store, desc=desc)
        for r, s in zip(recs, seeds):
            self._seed_of[r["key"]] = int(s)
        self.used.setdefault(stage, [])
        for r in recs:
            if r["key"] not in self.used[stage]:
                self.used[stage].append(r["key"])
        return recs

    @staticmethod
    def _ok(rec) -> bool:
        return rec.get("status") == "ok" and all(
            isinstance(rec["result"].get(k), (int, float)) for k in RESPONSES)

    def _require_ok(self, recs, stage):
        bad = [r for r in recs if not self._ok(r)]
        if bad:
            first = bad[0]
            raise CampaignError(
                f"{len(bad)} run(s) of the {stage} failed; first: {first['key']} "
                f"({(first.get('error') or 'no responses').splitlines()[0]}). The failure is stored in "
                f"{self.store.path(first['key'])}; delete that file to retry the run.")

    def _table(self, rows, recs, seeds, extra=None) -> pd.DataFrame:
        df = pd.DataFrame(rows).reset_index(drop=True)
        df["seed"] = seeds
        for resp in RESPONSES:
            df[resp] = [r["result"].get(resp) if self._ok(r) else np.nan for r in recs]
        df["error"] = [combined_error(a, b, self.targets) if np.isfinite(a) and np.isfinite(b) else np.inf
                       for a, b in zip(df["F_R"], df["L"])]
        df["broken_fraction"] = [r["result"].get("broken_fraction", np.nan) if self._ok(r) else np.nan for r in recs]
        df["quasi_static_warnings"] = [len(r["result"].get("warnings", [])) if self._ok(r) else 0 for r in recs]
        df["key"] = [r["key"] for r in recs]
        for k, v in (extra or {}).items():
            df[k] = v
        return df

    def ascent_seeds(self) -> list[int]:
        return [self.cfg.seed + i for i in range(max(1, int(self.cfg.ascent_seeds)))]

    def _mean_table(self, rows, groups, seeds) -> pd.DataFrame:
        """Like :meth:`_table` for runs repeated on several seeds: responses are the means."""
        if len(seeds) == 1:
            return self._table(rows, [g[0] for g in groups], seeds * len(rows))
        df = pd.DataFrame(rows).reset_index(drop=True)
        df["seed"] = f"{seeds[0]}-{seeds[-1]}"
        for resp in RESPONSES:
            df[resp] = [float(np.mean([r["result"][resp] for r in g])) if all(self._ok(r) for r in g) else np.nan
                        for g in groups]
        df["error"] = [combined_error(a, b, self.targets) if np.isfinite(a) and np.isfinite(b) else np.inf
                       for a, b in zip(df["F_R"], df["L"])]
        df["broken_fraction"] = [float(np.mean([r["result"].get("broken_fraction", np.nan) for r in g]))
                                 if all(self._ok(r) for r in g) else np.nan for g in groups]
        df["quasi_static_warnings"] = [sum(len(r["result"].get("warnings", [])) for r in g if self._ok(r))
                                       for g in groups]
        df["key"] = [g[0]["key"] for g in groups]
        return df

    # ---------------------------------------------------------------- stage 1
    def screening(self) -> dict:
        cfg = self.cfg
        design = plackett_burman(self.pb_factors, n_runs=cfg.pb_runs)
        nat = design.natural
        rows = [dict(zip(FACTORS, (float(row[f]) for f in FACTORS))) for _, row in nat.iterrows()]
        seeds = [cfg.seed] * len(rows)
        centre = {f.name: f.centre for f in self.pb_factors}
        n_a = self.ascent_seeds()
        self.log(f"[1/5] Plackett-Burman screening: {len(rows)} runs + the centre point"
                 + (f" on {len(n_a)} seeds" if len(n_a) > 1 else ""))
        # the centre point (same seed(s) as the ascent) measures the curvature and is the
        # origin of the ascent
        recs = self.evaluate(rows + [centre] * len(n_a), seeds + n_a, "screening", "1/5 Plackett-Burman")
        self._require_ok(recs, "Plackett-Burman screening")
        crecs, recs = recs[len(rows):], recs[:len(rows)]
        table = self._table(rows, recs, seeds)
        table.insert(0, "run", np.arange(1, len(rows) + 1))
        data = table.copy()
        for d in design.dummies:
            data[d] = design.coded[d].to_numpy()
        analyses = {r: plackett_burman_analysis(data, list(FACTORS), r, dummies=design.dummies,
                                                alpha=cfg.alpha, coding=self.pb_factors)
                    for r in RESPONSES}
        p = pd.DataFrame({r: analyses[r].effects.set_index("term")["p"] for r in RESPONSES})
        p["min_p"] = p.min(axis=1)
        significant = [f for f in FACTORS if p.loc[f, "min_p"] <= cfg.alpha]
        order = sorted(FACTORS, key=lambda f: (p.loc[f, "min_p"], FACTORS.index(f)))
        chosen = [f for f in order if f in significant][: cfg.max_bbd_factors]
        notes = []
        if len(significant) > cfg.max_bbd_factors:
            notes.append(f"{len(significant)} factors are significant; the {cfg.max_bbd_factors} with the "
                         f"smallest p-values go on ({', '.join(chosen)}), "
                         f"{', '.join(f for f in significant if f not in chosen)} fixed at the centre")
        if len(chosen) < cfg.min_bbd_factors:
            extra = [f for f in order if f not in chosen][: cfg.min_bbd_factors - len(chosen)]
            notes.append(f"only {len(chosen)} significant factor(s); a Box-Behnken design needs "
                         f"{cfg.min_bbd_factors}, so the next most significant ({', '.join(extra)}) go on too")
            chosen += extra
        chosen = [f for f in FACTORS if f in chosen]
        fixed = {f: self.pb_factors[FACTORS.index(f)].centre for f in FACTORS if f not in chosen}
        cvals = {r: float(np.mean([c["result"][r] for c in crecs])) for r in RESPONSES}
        centre_info = dict(natural=centre, key=crecs[0]["key"], values=cvals, seeds=n_a,
                           error=combined_error(cvals["F_R"], cvals["L"], self.targets),
                           curvature={r: cvals[r] - float(table[r].mean()) for r in RESPONSES})
        return dict(design=design, table=table, analyses=analyses, p=p, significant=significant,
                    chosen=chosen, fixed=fixed, notes=notes, centre=centre_info)

    # ---------------------------------------------------------------- stage 2
    def ascent(self, pb: dict) -> dict:
        cfg = self.cfg
        chosen, fixed = pb["chosen"], pb["fixed"]
        facs = [self.pb_factors[FACTORS.index(f)] for f in chosen]
        T = np.array([self.targets[r] for r in RESPONSES])
        J = np.array([[pb["analyses"][r].fit.linear_coefficients()[f] for f in chosen] for r in RESPONSES])
        # from the simulated centre, not the PB intercept (the mean of the corners): the
        # responses are curved over the screening box, so the corners' mean can lie on the
        # other side of a target than the centre does
        y0 = np.array([pb["centre"]["values"][r] for r in RESPONSES])
        Jn = J / T[:, None]
        resid = (T - y0) / T
        dx = np.linalg.pinv(Jn) @ resid
        if not np.any(np.abs(dx) > 1e-12):
            raise CampaignError("the screening models give no direction towards the targets")
        step = float(np.max(np.abs(dx))) / cfg.steps_to_target
        path = steepest_ascent_path({f: float(v) for f, v in zip(chosen, dx)}, facs,
                                    step_coded=step, steps=cfg.max_ascent_steps, fixed=fixed)
        step_nat = dict(path.attrs["step_natural"])
        batch = cfg.ascent_batch or max(1, getattr(self.ex, "slots", 1) // len(self.ascent_seeds()))
        errors, recs_by_step, stop_reason = {}, {}, None
        best = 0
        s = 0
        last = int(path["step"].max())
        self.log(f"[2/5] steepest ascent on {', '.join(chosen)} (batches of {batch})")
        outside = {}
        for t in range(last + 1):
            row = path.loc[path.step == t].iloc[0]
            out = [f for f in FACTORS if not self.limits[f][0] <= float(row[f]) <= self.limits[f][1]]
            if out:
                outside[t] = out
        end = min(list(outside) + [last + 1])  # the path ends before its first step out of limits
        while stop_reason is None:
            todo = []
            for t in range(s, min(s + batch, end)):
                row = path.loc[path.step == t].iloc[0]
                todo.append((t, {f: float(row[f]) for f in FACTORS}))
            if not todo:
                stop_reason = (f"step {s} would leave the physical limits ({', '.join(outside[s])})"
                               if s in outside else f"end of the path ({last} steps) without the error turning up")
                break
            aseeds = self.ascent_seeds()
            recs = self.evaluate([n for _, n in todo for _ in aseeds], aseeds * len(todo), "ascent",
                                 f"2/5 ascent steps {todo[0][0]}-{todo[-1][0]}")
            for i, (t, _) in enumerate(todo):
                recs_by_step[t] = recs[i * len(aseeds):(i + 1) * len(aseeds)]
            # decide in step order, using only what the order up to each step shows
            while s in recs_by_step:
                grp = recs_by_step[s]
                e = combined_error(np.mean([r["result"]["F_R"] for r in grp]),
                                   np.mean([r["result"]["L"] for r in grp]), self.targets) \
                    if all(self._ok(r) for r in grp) else math.inf
                errors[s] = e
                if e < errors[best]:
                    best = s
                elif s - best >= cfg.ascent_patience:
                    stop_reason = (f"the error turned up at step {s} ({e:.4f} > {errors[best]:.4f} at step {best})"
                                   if math.isfinite(e) else f"step {s} failed")
                    break
                s += 1
        n_eval = max(errors) + 1
        steps = list(range(n_eval))
        rows = [{f: float(path.loc[path.step == t].iloc[0][f]) for f in FACTORS} for t in steps]
        table = self._mean_table(rows, [recs_by_step[t] for t in steps], self.ascent_seeds())
        table.insert(0, "step", steps)
        for f in chosen:
            table.insert(1 + chosen.index(f), f"{f}_coded", path.set_index("step").loc[steps, f"{f}_coded"].to_numpy())
        pred = {}
        for r, b, c in zip(RESPONSES, J, y0):
            pred[r] = [float(c + b @ (t * dx / np.max(np.abs(dx)) * step)) for t in steps]
        table["F_R_linear"] = pred["F_R"]
        table["L_linear"] = pred["L"]
        # the computed steps beyond the decision (batching) are not part of the result
        self.used["ascent"] = [r["key"] for t in steps for r in recs_by_step[t]]
        return dict(direction=dict(zip(chosen, dx.tolist())), J=J.tolist(), y0=y0.tolist(),
                    step_coded=step, step_natural=step_nat, base=path.attrs["base"], path=path,
                    table=table, best=best, best_row=rows[best], stop_reason=stop_reason,
                    chosen=chosen, fixed=fixed)

    # ---------------------------------------------------------------- stage 3
    def surface(self, pb: dict, asc: dict) -> dict:
        cfg = self.cfg
        chosen = asc["chosen"]
        centre = asc["best_row"]
        facs, notes, box = [], [], {}
        for f in chosen:
            pbf = self.pb_factors[FACTORS.index(f)]
            h = max(abs(asc["step_natural"].get(f, 0.0)), cfg.bbd_min_half_range * pbf.half_range)
            c = centre[f]
            llo, lhi = self.limits[f]
            if c - h < llo:
                c = llo + h
                notes.append(f"{f}: box shifted up to its physical limit {llo:g}")
            if c + h > lhi:
                h = min(h, 0.5 * (lhi - llo))
                c = lhi - h
                notes.append(f"{f}: box shifted down to its physical limit {lhi:g}")
            box[f] = (c, h)
            facs.append(Factor(f, c - h, c + h, pbf.unit))
        design = box_behnken(facs, centre=cfg.centre_points)
        coded = design.coded[chosen].to_numpy()
        is_centre = np.all(np.abs(coded) < 1e-12, axis=1)
        # centre replicates on seeds seed, seed+1, ...; edge runs cycle through the same seeds
        # ("cycle", default: residual and pure error both hold the specimen scatter, and the
        # curvature is not confounded with the seeds of the centre points) or all use ``seed``
        seeds, k, e = [], 0, 0
        for c in is_centre:
            if c:
                seeds.append(cfg.seed + k)
                k += 1
            else:
                seeds.append(cfg.seed + (e % cfg.centre_points if cfg.bbd_seeds == "cycle" else 0))
                e += 1
        rows = []
        for i in range(design.n_runs):
            row = dict(asc["fixed"])
            # natural = c + x h exactly, so the centre is the best step itself (its run is reused)
            row.update({f: box[f][0] + float(design.coded[f].iloc[i]) * box[f][1] for f in chosen})
            rows.append({f: row[f] for f in FACTORS})
        self.log(f"[3/5] Box-Behnken design on {', '.join(chosen)}: {design.n_runs} runs "
                 f"({int(is_centre.sum())} centre points on seeds {cfg.seed}-{cfg.seed + k - 1})")
        recs = self.evaluate(rows, seeds, "surface", "3/5 Box-Behnken")
        self._require_ok(recs, "Box-Behnken design")
        table = self._table(rows, recs, seeds)
        table.insert(0, "run", np.arange(1, len(rows) + 1))
        for f in reversed(chosen):
            table.insert(1, f"{f}_coded", design.coded[f].to_numpy())
        fits = {r: fit_response_surface(table, facs, r, "quadratic") for r in RESPONSES}
        centre_runs = table[is_centre]
        scatter = {r: dict(mean=float(centre_runs[r].mean()), sd=float(centre_runs[r].std(ddof=1)),
                           cv_percent=float(100 * centre_runs[r].std(ddof=1) / centre_runs[r].mean()))
                   for r in RESPONSES} if len(centre_runs) > 1 else {}
        return dict(design=design, factors=facs, table=table, fits=fits, is_centre=is_centre,
                    scatter=scatter, notes=notes, chosen=chosen, fixed=asc["fixed"])

    # ---------------------------------------------------------------- stage 4
    def _optimise(self, srf: dict, targets: dict, bounds=None):
        cfg = self.cfg
        goals = []
        for r in RESPONSES:
            y = srf["table"][r].to_numpy()
            t = targets[r]
            w = max(0.05, float(np.max(np.abs(y - t))) / abs(t) * 1.05)
            goals.append(Goal(r, "target", target=t, low=t * (1 - w), high=t * (1 + w)))
        res = optimise_desirability(srf["fits"], goals, bounds=bounds, n_starts=cfg.opt_starts, seed=0,
                                    max_solutions=10)
        dbest = res.best.desirability
        facs = {f.name: f for f in srf["factors"]}
        cands = [s_ for s_ in res.solutions if s_.desirability >= dbest - 1e-6]

        def dist(sol):
            return float(np.sqrt(sum(float(facs[n].to_coded(v)) ** 2 for n, v in sol.factors.items())))

        sol = min(cands, key=lambda s_: (round(dist(s_), 9), -s_.desirability))
        miss = max(abs(sol.predicted[r] - targets[r]) / abs(targets[r]) for r in RESPONSES)
        return dict(result=res, solution=sol, goals=goals, coded_distance=dist(sol), n_equal=len(cands),
                    miss=miss)

    def optimum(self, srf: dict, targets: dict) -> dict:
        """Desirability optimum inside the Box-Behnken box; when the surfaces cannot reach the aim
        there (predicted miss > 0.1 %), inside a box widened to +-``opt_extrapolate`` coded units
        (a mild extrapolation, stated in the report; the verification runs judge it)."""
        cfg = self.cfg
        opt = self._optimise(srf, targets)
        opt["extrapolated"] = None
        if opt["miss"] > 1e-3 and cfg.opt_extrapolate > 1.0:
            e = cfg.opt_extrapolate
            bounds = {f.name: (max(self.limits[f.name][0], float(f.to_natural(-e))),
                               min(self.limits[f.name][1], float(f.to_natural(e)))) for f in srf["factors"]}
            wide = self._optimise(srf, targets, bounds)
            if wide["miss"] < opt["miss"] - 1e-6:
                wide["extrapolated"] = e
                opt = wide
        natural = dict(srf["fixed"])
        natural.update({k: _sig(v, 8) for k, v in opt["solution"].factors.items()})
        opt["natural"] = {f: natural[f] for f in FACTORS}
        opt["targets"] = dict(targets)
        return opt

    # ---------------------------------------------------------------- seed sets
    def design_seeds(self) -> list[int]:
        """Screening, ascent and Box-Behnken: ``seed ...`` (centre points and ascent repeats)."""
        n = max(int(self.cfg.centre_points), len(self.ascent_seeds()))
        return [self.cfg.seed + i for i in range(n)]

    def correction_seed_list(self, n: int) -> list[int]:
        """The bias-correction rounds: the ``n`` seeds after the design seeds."""
        d = self.design_seeds()
        return [d[-1] + 1 + i for i in range(n)]

    def verification_seed_list(self) -> list[int]:
        """Verification only: ``verify_seeds`` seeds from ``verification_seed0`` (default seed + 100)."""
        s0 = self.cfg.seed + 100 if self.cfg.verification_seed0 is None else int(self.cfg.verification_seed0)
        return [s0 + i for i in range(int(self.cfg.verify_seeds))]

    def check_seed_sets(self):
        d = set(self.design_seeds())
        c = set(self.correction_seed_list(max(self.cfg.max_correction_seeds, self.cfg.correction_seeds)))
        v = set(self.verification_seed_list())
        clash = sorted((d | c) & v)
        if clash:
            raise CampaignError(
                f"verification seeds {sorted(v)} overlap the design/correction seeds (e.g. {clash[:3]}); "
                f"choose --verification-seed0 outside {min(d | c)}-{max(d | c)}")

    def correction_count(self, srf: dict) -> dict:
        """How many correction seeds, from the scatter the design runs measure (module doc)."""
        cfg = self.cfg
        n_v = int(cfg.verify_seeds)
        n_r = int(cfg.refine) + 1  # rounds whose biases are pooled (at most)
        z = float(cfg.reach_z)
        per = {}
        for r in RESPONSES:
            cv = float(srf["scatter"].get(r, {}).get("cv_percent", float("nan"))) if srf["scatter"] else float("nan")
            g = float(cfg.goal_percent[r])
            room = (g / (z * cv)) ** 2 - 1.0 / n_v if cv > 0 else float("inf")
            need = math.ceil(1.0 / (room * n_r) - 1e-9) if room > 0 and math.isfinite(room) else (
                1 if math.isinf(room) else math.inf)
            per[r] = dict(cv_percent=cv, goal_percent=g, needed=need)
        if cfg.correction_seeds > 0:
            n, how = int(cfg.correction_seeds), "given (--correction-seeds)"
        else:
            need = max(p["needed"] for p in per.values())
            if math.isinf(need):
                # the verification's own noise (cv / sqrt(n_v)) alone exceeds goal / z: no number
                # of correction seeds reaches the goal, and beyond n_v they buy little (the
                # verified error's sd falls from cv sqrt(2 / n_v) only to cv sqrt(1 / n_v))
                n = int(min(max(n_v, cfg.min_correction_seeds), cfg.max_correction_seeds))
                how = ("as many as verification seeds: at the scatter the design runs measure, the "
                       "verification's own noise alone exceeds the goal, so no number of correction "
                       "seeds reaches it with the rule's confidence (see P below)")
            else:
                n = int(min(max(need, cfg.min_correction_seeds), cfg.max_correction_seeds))
                how = ("chosen from the Box-Behnken centre points' scatter" if need <= cfg.max_correction_seeds
                       else f"capped at --max-correction-seeds {cfg.max_correction_seeds} (the rule asks "
                            f"for {need})")
        for r, p in per.items():
            sd = p["cv_percent"] * math.sqrt(1.0 / (n * n_r) + 1.0 / n_v)
            p["sd_of_verified_error_percent"] = sd
            p["probability_within_goal"] = (math.erf(p["goal_percent"] / (sd * math.sqrt(2.0)))
                                            if sd > 0 else 1.0)
        return dict(n=n, how=how, z=z, n_verify=n_v, rounds=n_r, per_response=per)

    def _stats(self, table: pd.DataFrame, opt: dict | None) -> dict:
        from scipy import stats as st
        T = self.targets
        out = {}
        for r in RESPONSES:
            v = table[r].to_numpy(dtype=float)
            n = len(v)
            sd = float(v.std(ddof=1)) if n > 1 else 0.0
            sem = sd / math.sqrt(n) if n > 1 else 0.0
            half = float(st.t.ppf(0.5 + self.cfg.ci_level / 2, n - 1)) * sem if n > 1 else float("nan")
            out[r] = dict(n=n, mean=float(v.mean()), sd=sd, min=float(v.min()), max=float(v.max()), sem=sem,
                          ci_low=float(v.mean() - half), ci_high=float(v.mean() + half),
                          ci_level=self.cfg.ci_level,
                          error_percent=float(100 * (v.mean() - T[r]) / T[r]),
                          cv_percent=100 * sd / float(v.mean()))
            if opt is not None:
                out[r]["predicted"] = float(opt["solution"].predicted[r])
        return out

    def correction(self, srf: dict) -> dict:
        """Desirability optimum, run on the correction seeds; up to ``refine`` bias-corrected
        rounds. Each round's bias (correction mean - surface prediction) is a noisy estimate of
        the same surface bias (a brittle specimen's response jitters with the parameters too),
        so the next aim is target - the mean bias of all rounds so far (pooled: its noise falls
        with every round), and after the last round the calibration is the optimum at that
        pooled aim. A round whose mean meets ``tol`` on every response ends the correction and
        is the calibration."""
        cfg = self.cfg
        rule = self.correction_count(srf)
        seeds = self.correction_seed_list(rule["n"])
        T = self.targets
        rounds = []
        aim = dict(T)
        final = None
        for j in range(cfg.refine + 1):
            opt = self.optimum(srf, aim)
            x = opt["natural"]
            if rounds and all(math.isclose(x[f], rounds[-1]["natural"][f], rel_tol=1e-7) for f in FACTORS):
                rounds[-1]["notes"].append("the corrected optimum did not move; refinement stopped")
                final = rounds[-1]
                break
            self.log(f"[4/5] correction round {j + 1}: optimum "
                     + ", ".join(f"{f} = {x[f]:.5g}" for f in FACTORS) + f" on correction seeds {seeds}")
            recs = self.evaluate([x] * len(seeds), seeds, "correction", f"4/5 correction {j + 1}")
            self._require_ok(recs, "correction round")
            table = self._table([x] * len(seeds), recs, seeds)
            stats = self._stats(table, opt)
            err = combined_error(stats["F_R"]["mean"], stats["L"]["mean"], T)
            rounds.append(dict(round=j + 1, kind="round", aim=dict(aim), natural=x, optimum=opt,
                               table=table, stats=stats, error=err, keys=[r["key"] for r in recs],
                               bias={r: stats[r]["mean"] - stats[r]["predicted"] for r in RESPONSES},
                               notes=[]))
            if all(abs(stats[r]["error_percent"]) <= cfg.tol_percent[r] for r in RESPONSES):
                rounds[-1]["notes"].append("within the tolerance: the correction ends here")
                final = rounds[-1]
                break
            # pooled bias correction: aim the surface at T - (mean bias of the rounds so far)
            aim = {r: T[r] - float(np.mean([rd["bias"][r] for rd in rounds])) for r in RESPONSES}
        pooled = {r: float(np.mean([rd["bias"][r] for rd in rounds])) for r in RESPONSES}
        if final is None:
            opt = self.optimum(srf, aim)
            final = dict(round=len(rounds) + 1, kind="pooled", aim=dict(aim), natural=opt["natural"],
                         optimum=opt, table=None, stats=None, error=None, keys=[], bias=None,
                         notes=[f"the optimum at target - the mean bias of the {len(rounds)} rounds "
                                "(not run on the correction seeds; the verification runs it)"])
        return dict(seeds=seeds, rule=rule, rounds=rounds, final=final, pooled_bias=pooled)

    def verification(self, cor: dict) -> dict:
        """The calibrated parameters on the verification seeds, once, at the end: the reported
        result (mean and confidence interval). Nothing is decided from these runs."""
        cfg = self.cfg
        seeds = self.verification_seed_list()
        x = cor["final"]["natural"]
        self.log(f"[5/5] verification on {len(seeds)} unseen packing seeds {seeds}")
        recs = self.evaluate([x] * len(seeds), seeds, "verification", "5/5 verification")
        self._require_ok(recs, "verification")
        table = self._table([x] * len(seeds), recs, seeds)
        stats = self._stats(table, cor["final"]["optimum"])
        holds = {}
        for r in RESPONSES:
            s = stats[r]
            contains = bool(s["ci_low"] <= self.targets[r] <= s["ci_high"])
            within = bool(abs(s["error_percent"]) <= cfg.goal_percent[r])
            holds[r] = dict(ci_contains_target=contains, mean_within_goal=within, holds=contains and within)
        return dict(seeds=seeds, natural=x, table=table, stats=stats, keys=[r["key"] for r in recs],
                    holds=holds, accepted=all(h["holds"] for h in holds.values()))

    # ---------------------------------------------------------------- all
    def seed_sets(self, cor: dict, ver: dict) -> dict:
        """Which packing seeds did what (the report's and the parameter file's seed table)."""
        design = sorted({int(x) for stage in ("screening", "ascent", "surface")
                         for x in self._stage_seeds(stage)})
        return {"design": design, "correction": list(cor["seeds"]), "verification": list(ver["seeds"])}

    def _stage_seeds(self, stage):
        return [self._seed_of[k] for k in self.used.get(stage, [])]

    def run(self) -> dict:
        t0 = time.time()
        self.check_seed_sets()
        pb = self.screening()
        asc = self.ascent(pb)
        srf = self.surface(pb, asc)
        cor = self.correction(srf)
        ver = self.verification(cor)
        used = list(dict.fromkeys(k for v in self.used.values() for k in v))
        return dict(config=self.cfg, targets=self.targets, levels=self.levels, base=self.base,
                    code_tag=self.code_tag, settings=self.settings(), pb=pb, ascent=asc, surface=srf,
                    correction=cor, verification=ver, seed_sets=self.seed_sets(cor, ver), used=dict(self.used), n_runs=len(used),
                    wall_time_s=time.time() - t0)


# --------------------------------------------------------------------------------------
# outputs
# --------------------------------------------------------------------------------------
def _records(df: pd.DataFrame) -> list:
    return json.loads(df.drop(columns=[c for c in ("key",) if c in df]).to_json(orient="records", double_precision=15))


def summary_dict(res: dict) -> dict:
    """The deterministic, JSON-able summary of a campaign (campaign.json)."""
    cfg = res["config"]
    cor, ver = res["correction"], res["verification"]
    fin = cor["final"]
    return {
        "targets_reference": cfg.targets, "targets_simulated": res["targets"],
        "specimen": {"diameter_m": cfg.diameter_m, "length_m": cfg.length_m,
                     "particle_radius_m": cfg.particle_radius_m, "speed_m_s": cfg.speed_m_s},
        "runner": cfg.runner, "code_tag": res["code_tag"], "base_model": cfg.base_model,
        "levels": {f: [res["levels"]["factors"][f]["low"], res["levels"]["factors"][f]["high"]] for f in FACTORS},
        "screening": {"runs": _records(res["pb"]["table"]),
                      "p_values": json.loads(res["pb"]["p"].to_json(double_precision=15)),
                      "significant": res["pb"]["significant"], "chosen": res["pb"]["chosen"],
                      "fixed": res["pb"]["fixed"], "notes": res["pb"]["notes"],
                      "centre_point": {k: v for k, v in res["pb"]["centre"].items() if k != "key"},
                      "analyses": {r: a.to_dict() for r, a in res["pb"]["analyses"].items()}},
        "ascent": {"direction_coded": res["ascent"]["direction"], "step_coded": res["ascent"]["step_coded"],
                   "step_natural": res["ascent"]["step_natural"], "steps": _records(res["ascent"]["table"]),
                   "best_step": res["ascent"]["best"], "stop_reason": res["ascent"]["stop_reason"]},
        "box_behnken": {"factors": {f.name: [f.low, f.high] for f in res["surface"]["factors"]},
                        "runs": _records(res["surface"]["table"]),
                        "fits": {r: f.to_dict() for r, f in res["surface"]["fits"].items()},
                        "centre_scatter": res["surface"]["scatter"], "notes": res["surface"]["notes"]},
        "seed_sets": res["seed_sets"],
        "correction": {"seeds": cor["seeds"], "rule": cor["rule"], "rounds": [
            {"round": r["round"], "aim": r["aim"], "natural": r["natural"], "stats": r["stats"],
             "error": r["error"], "runs": _records(r["table"]),
             "optimum": r["optimum"]["solution"].to_dict(),
             "extrapolated": r["optimum"]["extrapolated"]} for r in cor["rounds"]],
            "final_round": fin["round"], "final_kind": fin["kind"], "final_natural": fin["natural"],
            "final_aim": fin["aim"], "pooled_bias": cor["pooled_bias"],
            "final_predicted": {r: float(fin["optimum"]["solution"].predicted[r]) for r in RESPONSES}},
        "verification": {"seeds": ver["seeds"], "natural": ver["natural"], "stats": ver["stats"],
                         "runs": _records(ver["table"]), "holds": ver["holds"], "accepted": ver["accepted"],
                         "goal_percent": cfg.goal_percent, "ci_level": cfg.ci_level},
        "calibrated_bond": {k: v for k, v in _bond_of(res, fin["natural"]).items()},
        "n_runs": res["n_runs"], "runs_per_stage": {k: len(v) for k, v in res["used"].items()},
    }


def _bond_of(res, natural):
    lv = res["levels"]["factors"]
    return {lv[f]["key"]: float(natural[f]) * float(lv[f]["to_si"]) for f in FACTORS}


def write_parameters(res: dict, path, provenance: dict) -> Path:
    """The calibrated root model (base model + calibrated bond) with its provenance."""
    from model.parameters import save_root_model
    cfg = res["config"]
    fin = res["correction"]["final"]
    ver = res["verification"]
    bond = _bond_of(res, fin["natural"])
    summ = summary_dict(res)
    meta = dict(res["base"].meta)
    meta.update({
        "name": "astragalus_root_calibrated",
        "description": ("Dried Astragalus root, bond model calibrated with our engine by the study's "
                        "procedure (Plackett-Burman -> steepest ascent -> Box-Behnken -> desirability "
                        "optimum -> bias correction -> verification on unseen packings) against the "
                        "measured compression test."),
        "calibrated_from": cfg.base_model,
        "calibration": {
            "command": provenance.get("command"), "git": provenance.get("git"),
            "date_utc": provenance.get("date_utc"), "report": str(Path(cfg.out) / "report.md"),
            "targets_measured": cfg.targets, "targets_simulated": res["targets"],
            "specimen": summ["specimen"], "settings": res["settings"], "code_tag": res["code_tag"],
            "seed_sets": res["seed_sets"],
            "design_seeds": res["seed_sets"]["design"],
            "correction_seeds": res["seed_sets"]["correction"],
            "correction_rule": res["correction"]["rule"],
            "correction_rounds": [{r: rd["stats"][r] for r in RESPONSES} for rd in res["correction"]["rounds"]],
            "correction_pooled_bias": res["correction"]["pooled_bias"], "correction_final": fin["kind"],
            "verification_seeds": ver["seeds"],
            "verification": {r: ver["stats"][r] for r in RESPONSES},
            "verification_holds": ver["holds"], "goal_percent": cfg.goal_percent,
            "accepted": ver["accepted"],
            "levels": summ["levels"], "screening": summ["screening"]["runs"],
            "screening_p_values": summ["screening"]["p_values"],
            "fixed_after_screening": res["pb"]["fixed"], "ascent": summ["ascent"]["steps"],
            "best_ascent_step": res["ascent"]["best"],
            "box_behnken_factors": summ["box_behnken"]["factors"], "box_behnken": summ["box_behnken"]["runs"],
            "optimum": fin["optimum"]["solution"].to_dict(), "n_runs": res["n_runs"],
        },
    })
    model = replace(res["base"], name="astragalus_root_calibrated", bond=bond, meta=meta)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    save_root_model(model, tmp)
    os.replace(tmp, path)
    return path


# --------------------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------------------
def _parse_pairs(text: str, opt: str, names=RESPONSES) -> dict:
    out = {}
    for item in [s for s in text.split(",") if s.strip()]:
        if "=" not in item:
            raise argparse.ArgumentTypeError(f"{opt}: expected NAME=value[,NAME=value], got {item!r}")
        k, v = item.split("=", 1)
        k = k.strip()
        if k not in names:
            raise argparse.ArgumentTypeError(f"{opt}: unknown name {k!r}; use {', '.join(names)}")
        try:
            out[k] = float(v)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{opt}: {v!r} is not a number") from None
    missing = [n for n in names if n not in out]
    if missing:
        raise argparse.ArgumentTypeError(f"{opt}: missing {', '.join(missing)}")
    return out


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m cosim.calibration.campaign",
        description="Calibrate the root's bond model with our engine: Plackett-Burman screening -> "
                    "steepest ascent -> Box-Behnken surface -> desirability optimum -> verification. "
                    "Rerun the same command to resume an interrupted campaign.")
    ap.add_argument("--targets", default="F_R=1451.8,L=4.43",
                    help="measured F_R (N) and L (mm) of the 14 x 37.5 mm segment (default %(default)s)")
    ap.add_argument("--out", default="runs/calibration", help="output folder: run store, report (default %(default)s)")
    ap.add_argument("--preset", choices=sorted(PRESETS), default="paper",
                    help="specimen and resolution: paper 14 x 37.5 mm (6505 spheres), quick 7 x 15 mm "
                         "(~650), tiny 5 x 10 mm (~220); all r = 0.5 mm (default paper)")
    ap.add_argument("--quick", action="store_const", const="quick", dest="preset",
                    help="same as --preset quick")
    ap.add_argument("--diameter", type=float, help="specimen diameter, m (overrides the preset)")
    ap.add_argument("--length", type=float, help="specimen length, m (overrides the preset)")
    ap.add_argument("--radius", "--resolution", type=float, dest="radius",
                    help="particle radius, m (overrides the preset)")
    ap.add_argument("--speed", type=float, default=1.0, help="platen speed, m/s (default %(default)s)")
    ap.add_argument("--seed", type=int, default=0, help="first packing seed (default %(default)s)")
    ap.add_argument("--no-scale-targets", action="store_true",
                    help="use the targets as given for a specimen other than 14 x 37.5 mm")
    ap.add_argument("--workers", type=int, default=None,
                    help="local worker processes (default: the number of cores; 1: in this process)")
    ap.add_argument("--threads", type=int, default=1, help="numba threads per worker (default %(default)s)")
    ap.add_argument("--scheduler", help="dask.distributed scheduler address (tcp://host:8786); "
                                        "default: a local process pool")
    ap.add_argument("--write-params", help="where to write the calibrated root model (default: "
                                           "model/parameters/astragalus_root_calibrated.json for the paper "
                                           "preset with the real engine, else OUT/astragalus_root_calibrated.json)")
    ap.add_argument("--no-write-params", action="store_true", help="do not write a parameter file")
    ap.add_argument("--base-model", default="astragalus_root_base",
                    help="root model whose materials/contacts are kept (default %(default)s)")
    ap.add_argument("--levels", default=str(LEVELS_FILE), help="PB levels file (default: cosim/calibration/levels.json)")
    ap.add_argument("--alpha", type=float, default=0.05, help="significance level of the screening (default %(default)s)")
    ap.add_argument("--max-bbd-factors", type=int, default=4, help="at most this many factors go on (default %(default)s)")
    ap.add_argument("--steps-to-target", type=int, default=4,
                    help="ascent steps in which the PB models reach the targets (default %(default)s)")
    ap.add_argument("--max-ascent-steps", type=int, default=12, help="default %(default)s")
    ap.add_argument("--ascent-patience", type=int, default=2,
                    help="stop the ascent when this many steps in a row are worse than the best (default %(default)s)")
    ap.add_argument("--ascent-seeds", type=int, default=1,
                    help="run each ascent step (and the screening centre) on this many packing seeds and "
                         "follow the mean (default %(default)s; more is robust against a jittery specimen)")
    ap.add_argument("--centre-points", type=int, default=5, help="Box-Behnken centre replicates (seeds) (default %(default)s)")
    ap.add_argument("--bbd-seeds", choices=("cycle", "common"), default="cycle",
                    help="packing seeds of the Box-Behnken edge runs: cycle through the centre-point seeds "
                         "(default) or all on --seed")
    ap.add_argument("--verify-seeds", type=int, default=6,
                    help="verification packings, used for nothing else (default %(default)s, at least 2)")
    ap.add_argument("--verification-seed0", type=int, default=None,
                    help="first verification seed (default: --seed + 100)")
    ap.add_argument("--correction-seeds", type=int, default=0,
                    help="packings of the bias-correction rounds (default 0: chosen from the Box-Behnken "
                         "centre points' scatter so that the goal is reachable, see the report)")
    ap.add_argument("--max-correction-seeds", type=int, default=12, help="default %(default)s")
    ap.add_argument("--goal", default="F_R=1.5,L=1.5",
                    help="percent: the verified mean must lie this close to the target, and its confidence "
                         "interval contain it (default %(default)s)")
    ap.add_argument("--refine", type=int, default=2, help="bias-corrected rounds at most (default %(default)s)")
    ap.add_argument("--tol", default="F_R=0.5,L=0.5", help="percent errors that end the refinement (default %(default)s)")
    ap.add_argument("--runner", choices=("compression", "synthetic"), default="compression",
                    help="compression: the engine; synthetic: an analytic stand-in for tests and demos")
    ap.add_argument("--synthetic-delay", type=float, default=0.0, help=argparse.SUPPRESS)
    ap.add_argument("--no-figures", action="store_true", help="report without figures (faster)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    return ap


def config_from_args(a) -> CampaignConfig:
    spec = dict(PRESETS[a.preset])
    if a.diameter:
        spec["diameter_m"] = a.diameter
    if a.length:
        spec["length_m"] = a.length
    if a.radius:
        spec["particle_radius_m"] = a.radius
    return CampaignConfig(
        out=a.out, targets=_parse_pairs(a.targets, "--targets"), scale_targets=not a.no_scale_targets,
        preset=a.preset, speed_m_s=a.speed, seed=a.seed, runner=a.runner, base_model=a.base_model,
        levels_file=a.levels, alpha=a.alpha, max_bbd_factors=a.max_bbd_factors,
        steps_to_target=a.steps_to_target, max_ascent_steps=a.max_ascent_steps,
        ascent_patience=a.ascent_patience, ascent_seeds=a.ascent_seeds,
        centre_points=a.centre_points, bbd_seeds=a.bbd_seeds, verify_seeds=a.verify_seeds, refine=a.refine,
        verification_seed0=a.verification_seed0, correction_seeds=a.correction_seeds,
        max_correction_seeds=a.max_correction_seeds, goal_percent=_parse_pairs(a.goal, "--goal"),
        tol_percent=_parse_pairs(a.tol, "--tol"),
        write_params="" if a.no_write_params else a.write_params, figures=not a.no_figures, **spec)


def run_campaign(cfg: CampaignConfig, executor=None, command: str | None = None, log=None) -> dict:
    """Run (or resume) a campaign, write report, summary and parameter file; returns the result."""
    from cosim.calibration.report import write_report
    if cfg.verify_seeds < 2 or cfg.centre_points < 2:
        raise CampaignError(f"--verify-seeds ({cfg.verify_seeds}) and --centre-points ({cfg.centre_points}) "
                            "must be at least 2 (a confidence interval and a scatter need two packings)")
    if not 0 <= cfg.correction_seeds <= 95 or not 1 <= cfg.max_correction_seeds <= 95:
        raise CampaignError(f"--correction-seeds ({cfg.correction_seeds}) must be in [0, 95] and "
                            f"--max-correction-seeds ({cfg.max_correction_seeds}) in [1, 95]")
    t0 = time.time()
    started = datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    own = executor is None
    ex = executor or make_executor()
    store = RunStore(cfg.out)
    n_before = len(store.keys())
    try:
        camp = Campaign(cfg, ex, store, log=log)
        res = camp.run()
    finally:
        if own:
            ex.close()
    prov = {"command": command, "git": git_state(), "date_utc": started,
            "campaign_wall_time_s": round(time.time() - t0, 1), "executor": ex.describe(),
            "runs_executed_now": ex.executed, "runs_reused": ex.reused,
            "run_time_executed_s": round(ex.run_time_s, 1), "store_runs_before": n_before,
            "store_runs_after": len(store.keys()), "python": sys.version.split()[0]}
    res["provenance"] = prov
    pp = cfg.params_path()
    res["params_path"] = str(pp) if pp else None
    out = Path(cfg.out)
    (out / "campaign.json").write_text(json.dumps(summary_dict(res), indent=1, sort_keys=True) + "\n")
    if pp:
        write_parameters(res, pp, prov)
    report = write_report(res, out, figures=cfg.figures)
    (out / "provenance.json").write_text(json.dumps(prov, indent=1, sort_keys=True) + "\n")
    res["report"] = str(report)
    return res


def main(argv=None) -> int:
    ap = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        a = ap.parse_args(argv)
        cfg = config_from_args(a)
    except argparse.ArgumentTypeError as e:
        ap.error(str(e))
    workers = a.workers if a.workers is not None else (os.cpu_count() or 1)
    try:
        ex = make_executor(workers=workers, scheduler=a.scheduler, threads=a.threads,
                           progress=not a.no_progress, synthetic_delay_s=a.synthetic_delay)
    except OSError as e:
        print(f"error: cannot reach the Dask scheduler {a.scheduler}: {e}", file=sys.stderr)
        return 2
    cmd = "python -m cosim.calibration.campaign " + " ".join(argv)
    got = {}

    def on_term(signum, frame):  # `kill PID`: stop like Ctrl-C (workers stopped, runs kept)
        got["signal"] = signum
        raise KeyboardInterrupt

    old_term = signal.signal(signal.SIGTERM, on_term)
    try:
        with ex:
            res = run_campaign(cfg, ex, command=cmd)
    except KeyboardInterrupt:
        print(f"\ninterrupted: {ex.executed} run(s) finished and stored in {Path(cfg.out) / 'runs'}; "
              f"run the same command again to resume", file=sys.stderr)
        return 128 + got.get("signal", signal.SIGINT)
    except (CampaignError, FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    finally:
        signal.signal(signal.SIGTERM, old_term)
    fin = res["verification"]["stats"]
    print(f"calibrated in {res['n_runs']} runs ({res['provenance']['runs_executed_now']} executed now, "
          f"{res['provenance']['campaign_wall_time_s']:.0f} s)")
    for r in RESPONSES:
        s = fin[r]
        print(f"  {r}: verification mean {s['mean']:.4g} {UNITS[r]} ({100 * s['ci_level']:g} % CI "
              f"{s['ci_low']:.4g}-{s['ci_high']:.4g}, sd {s['sd']:.3g}, {s['n']} unseen packings) vs target "
              f"{res['targets'][r]:.4g}: error {s['error_percent']:+.2f} % -> "
              f"{'holds' if res['verification']['holds'][r]['holds'] else 'DOES NOT HOLD'}")
    print(f"report: {res['report']}")
    if res["params_path"]:
        print(f"parameters: {res['params_path']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
