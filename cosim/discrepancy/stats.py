"""Noise model, the located disagreements, the candidates' fits and scores, the verdict.

Noise model (per observation i, a feature of a condition):

    sigma_i^2 = s_meas^2 / n_i + s_model^2 / n_seeds + floor^2

* s_meas: the replicates' scatter, pooled over the conditions of the same feature (as a
  coefficient of variation for compression features, as a standard deviation for mill
  features); where no condition of that feature has replicates, the model's seed scatter
  stands in for it (assumption: specimens scatter as much as the model's packings);
* s_model: the model's scatter over packing seeds, pooled the same way; where the model has
  a single seed, the measured scatter stands in;
* floor: the instrument's resolution (``FLOOR``).
A feature with neither replicates nor several model seeds has no scatter estimate at all: it
is left out of the comparison (and reported), never compared against the floor alone.
Scatter: the pooled replicate variance against the model's seed variance, an F test per
feature (where both are estimated), shown as a signed z.
A disagreement is flagged where |z| is significant at the family-wise level of |z| > 3
(alpha = 0.0027, two-sided) after Holm's step-down correction over all comparisons.

Candidates are nested extensions of the base model: the base re-fit (the strength scale s
of both critical stresses) plus the effect's 1-2 parameters, fitted by weighted least
squares on the fitted conditions (chi^2 = -2 log L + const with the fixed sigmas above).
Scores: BIC = chi^2 + k ln n; the likelihood-ratio test against the base re-fit with the
boundary correction of Self & Liang (1987) (the effect's parameters sit on the boundary, 0,
under the null: a 50:50 mixture of chi^2_0 and chi^2_1 for one parameter, 1/4:1/2:1/4 of
chi^2_0,1,2 for two); and the RMS z on the held-out conditions.

Verdict (thresholds in ``THRESHOLDS``): a candidate *passes* when its BIC is lower than
the base re-fit's by more than 10, its LRT p-value is below 0.001 and its held-out
predictions are not worse than the base re-fit's: a held-out RMS z at most 1.1 x the base
re-fit's, or held-out residuals consistent with the noise model (chi^2 of the held-out z
with p > 0.01; a held-out set an effect does not touch is noise for both, and at the noise
level the ratio of two RMS z's is noise too). No candidate passes: ``no_disagreement`` when nothing is
flagged, else ``unexplained``. The best passing candidate is ``named`` when its BIC is lower
than every other candidate's by more than 6 ("strong" on Kass & Raftery's scale); otherwise
``ambiguous`` between it and the runner-up.
"""
import math

import numpy as np
from scipy import optimize, stats

from model import effects as effects_lib

Z_FLAG = 3.0
ALPHA = 2 * stats.norm.sf(Z_FLAG)
THRESHOLDS = dict(bic_vs_base=10.0, bic_vs_runner_up=6.0, lrt_p=1e-3, held_out_ratio=1.1,
                  held_out_noise_p=0.01, z_flag=Z_FLAG, family_alpha=ALPHA)
FLOOR = {"initial_stiffness_N_mm": (0.0, 0.01), "F_R_N": (1.0, 0.0), "L_mm": (0.01, 0.0),
         "post_peak_slope_N_mm": (0.0, 0.02), "breakage_rate": (0.002, 0.0),
         "shaft_power_W": (1.0, 0.01), "no_load_power_W": (1.0, 0.01)}
RELATIVE = {"initial_stiffness_N_mm", "F_R_N", "L_mm", "post_peak_slope_N_mm"}


def _pooled(groups, relative):
    """Pooled scatter and degrees of freedom from [(values)] (CV when relative)."""
    num = 0.0
    df = 0
    for v in groups:
        v = np.asarray(v, float)
        if v.size < 2:
            continue
        var = v.var(ddof=1)
        if relative:
            m = abs(v.mean())
            if m == 0:
                continue
            var /= m * m
        num += var * (v.size - 1)
        df += v.size - 1
    return (math.sqrt(num / df), df) if df else (math.nan, 0)


def noise_model(obs, sur):
    """sigma per observation and the pooled scatters (with their sources)."""
    feats = sorted({o["feature"] for o in obs})
    pooled = {}
    for f in feats:
        idx = [i for i, o in enumerate(obs) if o["feature"] == f]
        rel = f in RELATIVE
        s_meas, df_m = _pooled([obs[i]["values"] for i in idx], rel)
        # model scatter: pooled from the per-seed SDs
        num, df_s = 0.0, 0
        for i in idx:
            n = sur.n_seeds[i]
            sd = sur.model_sd[i]
            if n > 1 and math.isfinite(sd):
                v = (sd / abs(sur.base[i])) ** 2 if rel and sur.base[i] != 0 else sd ** 2
                num += v * (n - 1)
                df_s += n - 1
        s_model = math.sqrt(num / df_s) if df_s else math.nan
        src_m, src_s = "replicates", "packing seeds"
        if f == "no_load_power_W":
            s_model, src_s = 0.0, "analytic (no DEM)"
        usable = math.isfinite(s_meas) or math.isfinite(s_model)
        if not math.isfinite(s_meas):
            s_meas, src_m = s_model, "assumed equal to the model's seed scatter (no replicates)"
        if not math.isfinite(s_model):
            s_model, src_s = s_meas, "assumed equal to the replicates' scatter (one seed)"
        pooled[f] = dict(measured=s_meas, measured_df=df_m, measured_source=src_m,
                         model=s_model, model_df=df_s, model_source=src_s,
                         relative=rel, usable=usable)
    sigma = np.zeros(len(obs))
    for i, o in enumerate(obs):
        f = o["feature"]
        P = pooled[f]
        m = float(np.mean(o["values"]))
        sm = P["measured"] if math.isfinite(P["measured"]) else 0.0
        ss = P["model"] if math.isfinite(P["model"]) else 0.0
        if P["relative"]:
            sm *= abs(m)
            ss *= abs(sur.base[i])
        a, r = FLOOR.get(f, (0.0, 0.01))
        floor = a + r * abs(m)
        sigma[i] = math.sqrt(sm ** 2 / len(o["values"]) + ss ** 2 / max(sur.n_seeds[i], 1)
                             + floor ** 2)
    return sigma, pooled


def holm(p, alpha=ALPHA):
    """Holm's step-down: which of the p-values are significant at family-wise ``alpha``."""
    p = np.asarray(p, float)
    order = np.argsort(p)
    m = len(p)
    out = np.zeros(m, bool)
    for rank, i in enumerate(order):
        if p[i] <= alpha / (m - rank):
            out[i] = True
        else:
            break
    return out


def locate(obs, pred, sigma, pooled):
    """Every comparison with its z and p, flagged after Holm; scatter comparisons too."""
    rows = []
    for i, o in enumerate(obs):
        m = float(np.mean(o["values"]))
        z = (m - pred[i]) / sigma[i]
        rows.append(dict(experiment=o["experiment"], label=o["label"], feature=o["feature"],
                         measured=m, model=float(pred[i]), sigma=float(sigma[i]), z=float(z),
                         n_measured=int(len(o["values"])), p=float(2 * stats.norm.sf(abs(z)))))
    for f, P in pooled.items():
        if P["measured_df"] >= 2 and P["model_df"] >= 2 and P["model"] > 0 and P["measured"] > 0 \
                and P["measured_source"] == "replicates" and P["model_source"] == "packing seeds":
            # F test of the pooled variances (exact for normal scatter), shown as a signed z
            F = P["measured"] ** 2 / P["model"] ** 2
            dist = stats.f(P["measured_df"], P["model_df"])
            p = float(min(1.0, 2 * min(dist.cdf(F), dist.sf(F))))
            z = math.copysign(float(stats.norm.isf(p / 2)), math.log(F))
            exp = next(o["experiment"] for o in obs if o["feature"] == f)
            rows.append(dict(experiment=exp, label="all conditions (scatter)",
                             feature=f"scatter of {f}", measured=P["measured"], model=P["model"],
                             sigma=math.nan, z=z, n_measured=P["measured_df"], p=p))
    flags = holm([r["p"] for r in rows])
    for r, fl in zip(rows, flags):
        r["flagged"] = bool(fl)
    return rows


# ------------------------------------------------------------------ candidates
BASE_REFIT = "base_refit"
LOG_S_RANGE = (math.log(0.5), math.log(2.0))


def candidate_parameters(name):
    """[(effect or None, parameter, lo, hi, x0s)] of a candidate; the base re-fit first."""
    out = [(None, "log_strength_scale", *LOG_S_RANGE, (0.0,))]
    if name == BASE_REFIT:
        return out
    eff = effects_lib.get_effect(name)
    for p in eff.parameters:
        hi = p.hi
        if eff.surrogate == "dem":      # the surrogate was built on [0, 2 x typical]
            hi = min(p.hi, p.off + 2 * (p.typical - p.off))
        out.append((eff.name, p.name, min(p.lo, p.off), hi,
                    (p.off + 0.3 * (p.typical - p.off), p.typical)))
    return out


def _unpack(spec, x):
    log_s = x[0]
    eff = {}
    for (e, pname, *_), v in zip(spec[1:], x[1:]):
        eff.setdefault(e, {})[pname] = float(v)
    return float(log_s), eff


def fit_candidate(name, sur, measured_mean, sigma, fit_mask):
    spec = candidate_parameters(name)
    lo = np.array([s[2] for s in spec])
    hi = np.array([s[3] for s in spec])
    scale = np.array([max(abs(s[3] - s[2]), 1e-30) for s in spec])

    def resid(x):
        log_s, eff = _unpack(spec, x)
        return ((measured_mean - sur.predict(log_s, eff)) / sigma)[fit_mask]

    starts = [[0.0]]
    for s in spec[1:]:
        starts = [st + [v] for st in starts for v in s[4]]
    best = None
    for x0 in starts:
        x0 = np.clip(np.array(x0, float), lo, hi)
        r = optimize.least_squares(resid, x0, bounds=(lo, hi), x_scale=scale / 10, method="trf")
        if best is None or r.cost < best.cost:
            best = r
    log_s, eff = _unpack(spec, best.x)
    pred = sur.predict(log_s, eff)
    z = (measured_mean - pred) / sigma
    return dict(name=name, log_strength_scale=log_s, strength_scale=math.exp(log_s),
                effects=eff, k=len(spec), chi2=float(np.sum(z[fit_mask] ** 2)),
                n=int(fit_mask.sum()), z=z, pred=pred)


def lrt_p(delta, df):
    """p-value of the LRT statistic ``delta`` (scalar or array) for ``df`` parameters on the
    boundary (Self & Liang's chi-square mixtures)."""
    d = np.maximum(np.asarray(delta, float), 0.0)
    if df == 1:
        p = 0.5 * stats.chi2.sf(d, 1)
    elif df == 2:
        p = 0.5 * stats.chi2.sf(d, 1) + 0.25 * stats.chi2.sf(d, 2)
    else:
        p = stats.chi2.sf(d, df)
    p = np.where(d > 0, p, 1.0)
    return float(p) if p.ndim == 0 else p


def held_out_noise_p(z):
    """p-value of the held-out z's under the noise model (chi^2 with one degree per z)."""
    z = np.asarray(z, float)
    return float(stats.chi2.sf(float(np.sum(z ** 2)), z.size)) if z.size else math.nan


def held_out_not_worse(rms_z, base_rms_z, p):
    """The held-out gate: predictions at most 1.1 x the base re-fit's RMS z, or consistent
    with the noise model (p > 0.01); no held-out conditions: passes."""
    if not math.isfinite(rms_z):
        return True
    return bool(rms_z <= THRESHOLDS["held_out_ratio"] * base_rms_z
                or (math.isfinite(p) and p > THRESHOLDS["held_out_noise_p"]))


def score(fits, held_mask):
    """BIC, LRT against the base re-fit and held-out RMS z for every fit (in place)."""
    base = fits[BASE_REFIT]
    for f in fits.values():
        f["bic"] = f["chi2"] + f["k"] * math.log(max(f["n"], 1))
        f["held_out_rms_z"] = float(np.sqrt(np.mean(f["z"][held_mask] ** 2))) if held_mask.any() \
            else math.nan
        f["fitted_rms_z"] = float(np.sqrt(f["chi2"] / max(f["n"], 1)))
        f["held_out_p"] = held_out_noise_p(f["z"][held_mask]) if held_mask.any() else math.nan
    for name, f in fits.items():
        if name == BASE_REFIT:
            f.update(delta_bic_vs_base=0.0, lrt_stat=0.0, lrt_p=1.0)
            continue
        d = base["chi2"] - f["chi2"]
        f.update(delta_bic_vs_base=base["bic"] - f["bic"], lrt_stat=d,
                 lrt_p=lrt_p(d, f["k"] - base["k"]))
        f["passes"] = bool(f["delta_bic_vs_base"] > THRESHOLDS["bic_vs_base"]
                           and f["lrt_p"] < THRESHOLDS["lrt_p"]
                           and held_out_not_worse(f["held_out_rms_z"], base["held_out_rms_z"],
                                                  f["held_out_p"]))
    base["passes"] = False
    return fits


def decide(fits, flagged_any):
    cands = sorted((f for n, f in fits.items() if n != BASE_REFIT), key=lambda f: f["bic"])
    passing = [f for f in cands if f["passes"]]
    if not passing:
        return dict(status="unexplained" if flagged_any else "no_disagreement", effect=None,
                    runner_up=None)
    best = passing[0]
    others = [f for f in cands if f is not best]
    runner = others[0] if others else None
    if runner is None or runner["bic"] - best["bic"] > THRESHOLDS["bic_vs_runner_up"]:
        return dict(status="named", effect=best["name"],
                    runner_up=runner["name"] if runner else None)
    return dict(status="ambiguous", effect=None, candidates=[best["name"], runner["name"]],
                runner_up=runner["name"])
