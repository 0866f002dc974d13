"""A cheap stand-in of the DEM between full runs, built from full runs only.

Per compression configuration (direction, diameter, length) and feature phi (seed means):

    log|phi| = log|phi_base| + beta log S + sum_e g_e(theta_e)

* S: the uniform strength scale of the condition, the base re-fit s times the factors of the
  ``strength_scale`` effects at the condition (e.g. the loading-speed law); beta from runs
  with both critical stresses x 1.15 (same packings: common random numbers);
* g_e: a quadratic in the effect's parameter through 0, from runs at 1 and 2 x its typical
  size (``dem`` effects: Weibull scatter, fibre anisotropy);
* then the ``features`` effects (machine compliance), exact on the features;
mill: breakage rate and loaded power linear in log s (runs at s = 1 and 1.15), plus the
``power`` effects (additive). Effects combine additively in log phi: an approximation the
full runs of the verdict check (report: "surrogate vs full run").
"""
import math

import numpy as np

from model import effects as effects_lib

STRENGTH_STEP = 1.15


def _mean_feats(per_seed, feat):
    v = np.array([f[feat] for f in per_seed if math.isfinite(f.get(feat, math.nan))])
    return float(np.mean(v)) if v.size else math.nan


class Surrogate:
    def __init__(self, obs, comp, mill, candidates):
        """``comp[point][cfg]`` = [features per seed]; ``mill[point][(rpm, fed)]`` =
        [{breakage_rate: [...], shaft_power_W: [...], time_s: [...]} per seed]; points:
        "base", "strength", "<effect>:1", "<effect>:2"."""
        self.obs = obs
        self.candidates = candidates
        n = len(obs)
        self.base = np.full(n, math.nan)       # the model's mean at the base point
        self.model_sd = np.full(n, math.nan)   # its seed scatter (SD of one seed)
        self.n_seeds = np.zeros(n, int)
        self.beta = np.zeros(n)
        self.dem = {}                           # effect -> (theta1, d1 array, d2 array)
        self.speed_m_s = np.full(n, math.nan)
        self.omega = np.zeros(n)
        self.kind = []
        lns = math.log(STRENGTH_STEP)
        for i, o in enumerate(obs):
            c = o["condition"]
            feat = o["feature"]
            if o["experiment"] == "compression":
                cfg = o["cfg"]
                per = comp["base"][cfg]
                vals = np.array([f[feat] for f in per if math.isfinite(f.get(feat, math.nan))])
                self.base[i] = vals.mean() if vals.size else math.nan
                self.model_sd[i] = vals.std(ddof=1) if vals.size > 1 else math.nan
                self.n_seeds[i] = vals.size
                st = _mean_feats(comp["strength"][cfg], feat)
                self.beta[i] = math.log(abs(st / self.base[i])) / lns if \
                    math.isfinite(st) and st * self.base[i] > 0 else 0.0
                self.speed_m_s[i] = c["loading_speed_mm_s"] * 1e-3
                self.kind.append("compression")
            elif feat == "no_load_power_W":
                self.base[i] = 0.0
                self.model_sd[i] = 0.0
                self.n_seeds[i] = 1
                self.omega[i] = c["rotor_speed_rpm"] * 2 * math.pi / 60
                self.kind.append("no_load")
            else:
                key = (c["rotor_speed_rpm"], c["fed_mass_kg"])
                vals = np.array([self._at(r, feat, c["time_s"]) for r in mill["base"][key]])
                self.base[i] = vals.mean()
                self.model_sd[i] = vals.std(ddof=1) if vals.size > 1 else math.nan
                self.n_seeds[i] = vals.size
                st = np.mean([self._at(r, feat, c["time_s"]) for r in mill["strength"][key]])
                self.beta[i] = (st - self.base[i]) / lns          # per unit of log s
                self.omega[i] = c["rotor_speed_rpm"] * 2 * math.pi / 60
                self.kind.append("mill_" + feat)
        self.kind = np.array(self.kind)
        self.comp = np.flatnonzero(self.kind == "compression")
        for name in candidates:
            eff = effects_lib.get_effect(name)
            if eff.surrogate != "dem":
                continue
            p = eff.parameters[0]
            th = p.typical - p.off
            d = []
            for k in (1, 2):
                pts = comp[f"{name}:{k}"]
                dk = np.zeros(n)
                for i in self.comp:
                    o = obs[i]
                    v = _mean_feats(pts[o["cfg"]], o["feature"])
                    dk[i] = math.log(abs(v / self.base[i])) if math.isfinite(v) and \
                        v * self.base[i] > 0 else 0.0
                d.append(dk)
            # quadratic through (0, 0), (th, d1), (2 th, d2): g = a x + b x^2 in x = theta / th
            b = (d[1] - 2 * d[0]) / 2.0
            a = d[0] - b
            self.dem[name] = (p.name, p.off, th, a, b)

    @staticmethod
    def _at(run, feat, t):
        times = np.asarray(run["time_s"])
        return float(np.asarray(run[feat])[int(np.argmin(abs(times - t)))])

    def predict(self, log_s=0.0, effects=None):
        """Predicted mean of every observation for the base re-fit ``log_s`` and ``effects``
        ({name: {parameter: value}})."""
        on = effects_lib.resolve(effects or {})
        n = len(self.obs)
        pred = np.array(self.base, float)
        # compression
        logS = np.full(n, log_s)
        for eff, p in on:
            if eff.surrogate == "strength_scale":
                for i in self.comp:
                    logS[i] += math.log(eff.strength_factor(p, self.speed_m_s[i]))
        g = np.zeros(n)
        for eff, p in on:
            if eff.surrogate == "dem":
                pname, off, th, a, b = self.dem[eff.name]
                x = (p[pname] - off) / th
                g += a * x + b * x * x
        ci = self.comp
        pred[ci] = self.base[ci] * np.exp(self.beta[ci] * logS[ci] + g[ci])
        feat_on = [(eff, p) for eff, p in on if eff.surrogate == "features"]
        if feat_on:
            groups = {}
            for i in ci:
                groups.setdefault(self.obs[i]["label"], {})[self.obs[i]["feature"]] = i
            for idx in groups.values():
                feats = {f: pred[i] for f, i in idx.items()}
                for eff, p in feat_on:
                    feats = eff.transform_features(p, feats)
                for f, i in idx.items():
                    pred[i] = feats[f]
        # mill
        mi = np.flatnonzero((self.kind == "mill_breakage_rate") | (self.kind == "mill_shaft_power_W"))
        pred[mi] = self.base[mi] + self.beta[mi] * log_s
        eta = np.flatnonzero(self.kind == "mill_breakage_rate")
        pred[eta] = np.clip(pred[eta], 0.0, 1.0)
        pw = np.flatnonzero((self.kind == "mill_shaft_power_W") | (self.kind == "no_load"))
        for eff, p in on:
            if eff.surrogate == "power":
                for i in pw:
                    pred[i] += eff.power_loss_W(p, self.omega[i])
        return pred
