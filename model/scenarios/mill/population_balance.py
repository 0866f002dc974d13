"""The mill as a reduced-order model: Austin's batch grinding equation over the size classes
of the sub-grid fines law, with its rates taken from the DEM's own breakage kinetics.

Why. The DEM resolves about 0.2 s of milling in minutes; the study samples the breakage
rate at 5, 10, ..., 30 s, and a system simulation runs for minutes. The population balance
of a batch mill (Austin 1971; Austin, Klimpel & Luckie 1984) carries the DEM's kinetics to
those horizons: with m_k the chamber's mass in class k (coarse to fine, the classes of
``model.laws.fines``), P the mass passed through the screen and F the feed rate,

    dm_0/dt = F - S_0 m_0
    dm_k/dt = -S_k m_k + sum_{j<k} b_kj S_j m_j              (0 < k < K-1)
    dm_K-1/dt = sum_{j<K-1} b_K-1,j S_j m_j - D m_K-1        (the fines)
    dP/dt    = D m_K-1

mass is conserved exactly (the columns of b sum to 1). The shaft power is the material's
share c (W per kg in the chamber) times the chamber's mass, plus the root model's no-load
loss (its effects, ``model.effects``). The system is linear with constant coefficients
over a step of constant inputs if the rates are constant: then it is advanced exactly by a
matrix exponential (no time step limit).

Where the rates come from (``model.scenarios.mill.kinetics``: not fitted to the breakage
rate): the DEM mill in ``screen_model="fines"`` logs per millisecond every impact on an
element with its specific energy W, and what the fines law broke out of each class on it.
The model's rates are the DEM's *realised* ones, as functions of the chamber's state (the
``hold_up_table``, since session 21): the kinetics bins of each speed's runs grouped by
their hold-up M for

    S_k(M) = mass broken out of class k / integral of class k's mass dt
    D(M)   = mass passed / integral of the fines held dt

and by their coarse share f = m_0 / M (the share still in the coarsest class) for

    c(f)   = shaft work on the material / integral of M dt

The progeny b_kj is the fines law's own matrix. With rates that depend on the state the
system is non-linear; it is advanced in sub-steps over which M changes by at most 2 % and
f by at most 0.02, each exact (a matrix exponential) at the rates of its midpoint state, so
mass is still conserved to round-off. Why realised and why the hold-up: in the DEM the coarse material is not where
the blows are hardest (the coarsest class loses 17 /s at 2840 r/min where the impact
spectrum averaged over the chamber predicts 21 /s), and the rates per kg change as the
chamber empties (S_1 7.4 /s at 10 g, 10.9 /s at 1.6 g; D 27 /s at 10 g, 8-17 /s below
0.3 g); the work goes into the material still at the element scale (c ~45 kW/kg with
f < 0.2, 90-180 kW/kg with f > 0.6, at any hold-up: a continuously fed mill, with a small
hold-up of fresh segments, draws what its coarse share says). A file without the table
(``--pooled-only``) uses the window's pooled spectrum rates, constant over a batch: S_k = sum over impacts of m_i s_k(W_i) / integral of the
chamber mass dt, with s_k(W) = 1 - exp(-f_mat x_k max(0, W - W_min,k)), D and c as above
over the window. Each is measured at a few rotor speeds (``model/parameters/
mill_reduced.json``, with the runs and the commit) and interpolated linearly in speed; at
rest (0 r/min) nothing breaks, passes or draws power. Hold-ups (coarse shares) a speed's
runs did not reach carry the shape of the speed that reached the most (an assumption, in
the file's provenance); beyond the table's ends the rates stay at the end values.

What it leaves out, by construction: the DEM's unresolved remainder (an element taken out
at ``fines_mass_floor`` of its mass keeps its material as "retained", which never passes;
here that material is still ground), the transient of a segment falling through the chute
(fed mass enters class 0 at once), and any state beyond the class masses (how the
material is distributed over the chamber, the bonds still intact): at a given hold-up the
selection and screen rates are those the DEM's batch had at that hold-up, also under a
continuous feed (where the DEM, given one fresh segment at a time, grinds faster).
"""
from __future__ import annotations

import bisect
import json
import math
import pickle
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.linalg import expm

from model.parameters import HERE as PARAMS_DIR
from model.validation import ParameterError, check_range

REDUCED_FILE = PARAMS_DIR / "mill_reduced.json"


@dataclass(frozen=True)
class HoldUpTable:
    """The rates as functions of the chamber's state at each tabulated speed, measured in the
    DEM's kinetics bins (``model.scenarios.mill.kinetics.hold_up_table``): S and D of the
    hold-up M (bins grouped by M; the nodes are the groups' geometric centres, linear in log
    M between them), the specific power c of the coarse share f = m_0 / M (the share of the
    hold-up still in the coarsest class; bins grouped by f, linear in f). Outside the nodes
    the values stay at the end node's."""
    hold_up_kg: np.ndarray             # (m,) ascending
    selection_per_s: np.ndarray        # (n, m, K), the first speed 0 (all zero)
    screen_rate_per_s: np.ndarray      # (n, m)
    measured: np.ndarray               # (n, m) bool: the group had enough DEM bins at that speed
    coarse_share: np.ndarray           # (p,) ascending, in [0, 1]
    specific_power_W_kg: np.ndarray    # (n, p)
    power_measured: np.ndarray         # (n, p) bool

    def to_dict(self):
        return dict(hold_up_kg=self.hold_up_kg.tolist(), selection_per_s=self.selection_per_s.tolist(),
                    screen_rate_per_s=self.screen_rate_per_s.tolist(),
                    measured=self.measured.astype(bool).tolist(),
                    coarse_share=self.coarse_share.tolist(),
                    specific_power_W_kg=self.specific_power_W_kg.tolist(),
                    power_measured=self.power_measured.astype(bool).tolist())

    @staticmethod
    def from_dict(d, n_speeds, K):
        try:
            t = HoldUpTable(*(np.asarray(d[k], bool if k.endswith("measured") else float)
                              for k in ("hold_up_kg", "selection_per_s", "screen_rate_per_s",
                                        "measured", "coarse_share", "specific_power_W_kg",
                                        "power_measured")))
        except KeyError as e:
            raise ParameterError(f"reduced mill model: hold_up_table has no {e.args[0]}") from None
        m, p = t.hold_up_kg.size, t.coarse_share.size
        if (m < 1 or p < 1 or t.selection_per_s.shape != (n_speeds, m, K)
                or t.screen_rate_per_s.shape != (n_speeds, m) or t.measured.shape != (n_speeds, m)
                or t.specific_power_W_kg.shape != (n_speeds, p)
                or t.power_measured.shape != (n_speeds, p)):
            raise ParameterError("reduced mill model: the shapes of hold_up_table do not match "
                                 "speeds_rpm, class_names, its hold_up_kg and its coarse_share")
        if np.any(t.hold_up_kg <= 0) or np.any(np.diff(t.hold_up_kg) <= 0):
            raise ParameterError("reduced mill model: hold_up_table.hold_up_kg must be > 0 and increase")
        if np.any(t.coarse_share < 0) or np.any(t.coarse_share > 1) or np.any(np.diff(t.coarse_share) <= 0):
            raise ParameterError("reduced mill model: hold_up_table.coarse_share must increase "
                                 "within [0, 1]")
        if (np.any(t.selection_per_s < 0) or np.any(t.screen_rate_per_s < 0)
                or np.any(t.specific_power_W_kg < 0)):
            raise ParameterError("reduced mill model: hold_up_table rates must be >= 0")
        return t

    def rows(self, S, D, c):
        """Node rows S (m, K), D (m,), c (p,) in the form ``_at_hold_up`` and ``_power_at``
        read (plain data)."""
        return ([math.log(x) for x in self.hold_up_kg], np.asarray(S, float),
                [float(x) for x in D], [float(x) for x in self.coarse_share], [float(x) for x in c])


def _weights(nodes, v):
    """(j, j1, w): v between nodes[j] and nodes[j1] at weight w, held at the ends."""
    v = min(max(v, nodes[0]), nodes[-1])
    j = min(max(bisect.bisect_left(nodes, v) - 1, 0), max(len(nodes) - 2, 0))
    j1 = min(j + 1, len(nodes) - 1)
    return j, j1, (0.0 if j1 == j else (v - nodes[j]) / (nodes[j1] - nodes[j]))


def _at_hold_up(rows, hold_up_kg):
    """(S, D) from ``HoldUpTable.rows`` at this hold-up: linear in log M, held at the ends."""
    lm, S, D = rows[:3]
    j, j1, w = _weights(lm, math.log(max(hold_up_kg, 1e-300)))
    return (1.0 - w) * S[j] + w * S[j1], (1.0 - w) * D[j] + w * D[j1]


def _power_at(rows, coarse_share):
    """c from ``HoldUpTable.rows`` at this coarse share: linear in it, held at the ends."""
    f, c = rows[3:]
    j, j1, w = _weights(f, coarse_share)
    return (1.0 - w) * c[j] + w * c[j1]


#: the state-dependent model's sub-steps: the hold-up changes by at most this share and the
#: coarse share by at most this much within one (the rates are taken at its midpoint); a
#: sub-step is MIN_SUBSTEP_S to MAX_SUBSTEP_S long
HOLD_UP_CHANGE_PER_SUBSTEP = 0.02
COARSE_SHARE_CHANGE_PER_SUBSTEP = 0.02
MIN_SUBSTEP_S = 1e-5
MAX_SUBSTEP_S = 0.05


@dataclass(frozen=True)
class BatchGrinding:
    """Rates of the batch grinding equation at tabulated rotor speeds (ascending, r/min).
    With a ``hold_up`` table the rates also depend on the chamber's hold-up (the model is then
    non-linear in the masses and advanced in sub-steps); without one they are the window's
    pooled rates, constant over a batch."""
    class_names: tuple
    progeny: np.ndarray            # b[j, k] (K x K), columns of the breaking classes sum to 1
    speeds_rpm: np.ndarray         # (n,), the first 0
    selection_per_s: np.ndarray    # (n, K): S_k at each speed (the finest class 0)
    screen_rate_per_s: np.ndarray  # (n,): D
    specific_power_W_kg: np.ndarray  # (n,): c
    meta: dict = field(default_factory=dict)
    hold_up: HoldUpTable | None = None

    @property
    def n_classes(self):
        return len(self.class_names)

    @property
    def max_speed_rpm(self):
        return float(self.speeds_rpm[-1])

    def rates(self, rotor_speed_rpm, hold_up_kg=None, coarse_share=None):
        """(S (K,), D, c) at this speed, linear in speed between the tabulated ones. With a
        hold-up table: S and D at ``hold_up_kg`` and c at ``coarse_share`` (m_0 / M) where
        given; the window's pooled rates for what is not given or without a table."""
        n = check_range("rotor_speed_rpm", rotor_speed_rpm, 0.0, self.max_speed_rpm, unit="r/min")
        sp = self.speeds_rpm
        if self.hold_up is not None and (hold_up_kg is not None or coarse_share is not None):
            S, D, c = self.rates(n)
            rows = self._hold_up_rows_at(n)
            if hold_up_kg is not None:
                S, D = _at_hold_up(rows, hold_up_kg)
            if coarse_share is not None:
                c = _power_at(rows, coarse_share)
            return S, D, c
        S = np.array([np.interp(n, sp, self.selection_per_s[:, k]) for k in range(self.n_classes)])
        return (S, float(np.interp(n, sp, self.screen_rate_per_s)),
                float(np.interp(n, sp, self.specific_power_W_kg)))

    def _hold_up_rows_at(self, n):
        """The table's rows interpolated to speed n (kept for the last few speeds)."""
        cache = self.__dict__.setdefault("_hold_up_rows", {})
        f = cache.get(n)
        if f is None:
            sp, t = self.speeds_rpm, self.hold_up
            i = int(np.clip(np.searchsorted(sp, n) - 1, 0, sp.size - 2))
            w = (n - sp[i]) / (sp[i + 1] - sp[i])
            mix = lambda a: (1.0 - w) * a[i] + w * a[i + 1]
            if len(cache) >= 64:
                cache.clear()
            f = cache[n] = t.rows(mix(t.selection_per_s), mix(t.screen_rate_per_s),
                                  mix(t.specific_power_W_kg))
        return f

    def generator(self, rotor_speed_rpm, feed_kg_s=0.0, hold_up_kg=None, coarse_share=None):
        """The matrix of the augmented linear system x' = G x, x = (m_0..m_K-1, P, E, 1):
        class masses (kg), mass passed (kg), material work (J), and a constant 1 carrying
        the feed into class 0 (the rates at ``hold_up_kg`` and ``coarse_share``, see ``rates``)."""
        return self._generator(*self.rates(rotor_speed_rpm, hold_up_kg, coarse_share), feed_kg_s)

    def _generator(self, S, D, c, feed_kg_s):
        K = self.n_classes
        G = np.zeros((K + 3, K + 3))
        for k in range(K - 1):
            G[k, k] -= S[k]
            for j in range(k + 1, K):
                G[j, k] += self.progeny[j, k] * S[k]
        G[K - 1, K - 1] -= D
        G[K, K - 1] += D
        G[K + 1, :K] = c
        G[0, K + 2] = feed_kg_s
        return G

    def propagator(self, dt_s, rotor_speed_rpm, feed_kg_s=0.0):
        """exp(G dt) of the pooled rates: kept for the last few input combinations (a
        co-simulation repeats the same step size and inputs)."""
        dt = float(f"{float(dt_s):.12g}")           # t_k+1 - t_k of a regular grid, as one
        key = (dt, float(rotor_speed_rpm), float(feed_kg_s))
        cache = self.__dict__.setdefault("_propagators", {})
        P = cache.get(key)
        if P is None:
            if len(cache) >= 64:
                cache.clear()
            P = cache[key] = expm(self.generator(rotor_speed_rpm, feed_kg_s) * dt)
        return P

    def advance(self, state, dt_s, rotor_speed_rpm, feed_kg_s=0.0):
        """The state (class masses, passed, work) after ``dt_s`` at constant inputs: exact
        with the pooled rates; with a hold-up table in sub-steps over which the hold-up and
        the coarse share change little, each exact at the rates of its midpoint state (mass
        is conserved to round-off either way)."""
        x = np.append(np.asarray(state, float), 1.0)
        if self.hold_up is None:
            return (self.propagator(dt_s, rotor_speed_rpm, feed_kg_s) @ x)[:-1]
        K = self.n_classes
        n = check_range("rotor_speed_rpm", rotor_speed_rpm, 0.0, self.max_speed_rpm, unit="r/min")
        rows = self._hold_up_rows_at(n)
        lo = float(self.hold_up.hold_up_kg[0])
        left = float(dt_s)
        h_prev = MAX_SUBSTEP_S
        while left > 1e-15:
            M = float(x[:K].sum())
            S, D = _at_hold_up(rows, M)
            if feed_kg_s == 0.0 and (M <= lo or D == 0.0):
                # without feed, below the lowest node (the hold-up only falls) or with
                # nothing passing (it stays), S and D are constant: one exact step, c at
                # the coarse share of its start
                c = _power_at(rows, float(x[0]) / M if M > 0 else 0.0)
                x = expm(self._generator(S, D, c, 0.0) * left) @ x
                break
            # a trial step at the start's rates gives the sub-step's end state; the step is
            # halved until the hold-up and the coarse share change little over it, then
            # taken at the rates of the mean of its start and the trial's end
            f0 = float(x[0]) / M if M > 0 else 0.0
            h = min(left, MAX_SUBSTEP_S, 2.0 * h_prev)
            while True:
                x1 = expm(self._generator(S, D, _power_at(rows, f0), feed_kg_s) * h) @ x
                M1 = float(x1[:K].sum())
                f1 = float(x1[0]) / M1 if M1 > 0 else 0.0
                if h <= MIN_SUBSTEP_S or (abs(M1 - M) <= HOLD_UP_CHANGE_PER_SUBSTEP * max(M, lo)
                                          and abs(f1 - f0) <= COARSE_SHARE_CHANGE_PER_SUBSTEP):
                    break
                h *= 0.5
            Sm, Dm = _at_hold_up(rows, 0.5 * (M + M1))
            x = expm(self._generator(Sm, Dm, _power_at(rows, 0.5 * (f0 + f1)), feed_kg_s) * h) @ x
            left -= h
            h_prev = h
        return x[:-1]

    def to_dict(self):
        d = dict(class_names=list(self.class_names), progeny=self.progeny.tolist(),
                 speeds_rpm=self.speeds_rpm.tolist(),
                 selection_per_s=self.selection_per_s.tolist(),
                 screen_rate_per_s=self.screen_rate_per_s.tolist(),
                 specific_power_W_kg=self.specific_power_W_kg.tolist())
        if self.hold_up is not None:
            d["hold_up_table"] = self.hold_up.to_dict()
        d["meta"] = self.meta
        return d

    @staticmethod
    def from_dict(d):
        b = np.asarray(d["progeny"], float)
        sp = np.asarray(d["speeds_rpm"], float)
        S = np.asarray(d["selection_per_s"], float)
        D = np.asarray(d["screen_rate_per_s"], float)
        c = np.asarray(d["specific_power_W_kg"], float)
        K = len(d["class_names"])
        if b.shape != (K, K) or S.shape != (len(sp), K) or D.shape != sp.shape or c.shape != sp.shape:
            raise ParameterError("reduced mill model: the shapes of progeny, selection_per_s, "
                                 "screen_rate_per_s and specific_power_W_kg do not match "
                                 "class_names and speeds_rpm")
        if sp[0] != 0.0 or np.any(np.diff(sp) <= 0):
            raise ParameterError("reduced mill model: speeds_rpm must start at 0 and increase")
        if np.any(S < 0) or np.any(D < 0) or np.any(c < 0):
            raise ParameterError("reduced mill model: rates must be >= 0")
        cols = b[:, :K - 1].sum(axis=0)
        if np.any(np.abs(cols - 1.0) > 1e-9):
            raise ParameterError("reduced mill model: the progeny columns must sum to 1")
        hu = d.get("hold_up_table")
        hu = HoldUpTable.from_dict(hu, len(sp), K) if hu is not None else None
        return BatchGrinding(tuple(d["class_names"]), b, sp, S, D, c, dict(d.get("meta", {})), hu)


def load_reduced(path=None) -> BatchGrinding:
    p = Path(path) if path else REDUCED_FILE
    try:
        d = json.loads(p.read_text())
    except FileNotFoundError:
        raise ParameterError(f"reduced mill model {p} not found: run python -m "
                             f"model.scenarios.mill.kinetics") from None
    return BatchGrinding.from_dict(d)


def batch_curve(model: BatchGrinding, fed_kg, times_s, rotor_speed_rpm, loss_W=0.0):
    """A batch of ``fed_kg`` at constant speed: eta (passed / fed), the mean shaft power
    since the start (W) and the specific energy (kWh per tonne passed) at ``times_s``."""
    times = np.asarray(times_s, float)
    if np.any(np.diff(times) < 0) or np.any(times < 0):
        raise ParameterError("times_s must be >= 0 and increasing")
    x = np.zeros(model.n_classes + 2)
    x[0] = check_range("fed_kg", fed_kg, 0.0, 1e3, lo_open=True, unit="kg")
    t, out = 0.0, []
    for te in times:
        if te > t:
            x = model.advance(x, te - t, rotor_speed_rpm)
            t = te
        K = model.n_classes
        passed, work = x[K], x[K + 1]
        E = work + loss_W * t
        out.append(dict(time_s=t, eta=passed / fed_kg,
                        mean_power_W=E / t if t > 0 else math.nan,
                        specific_energy_kWh_t=(E / 3.6e6) / (passed / 1e3) if passed > 0 else math.nan,
                        chamber_mass_kg=float(x[:K].sum()), class_mass_kg=x[:K].copy()))
    return out


class ReducedMill:
    """The reduced-order mill behind the FMU's ``fidelity = "reduced"``: the run-time API of
    ``HammerMill`` in ``feed_mode="controlled"`` (``set_inputs``, ``step_to``, ``observe``,
    ``get_state`` / ``from_state``) and rows with the same keys the FMU reads.

    The feed, as the DEM's controlled feed (``feed="segments"``, the default): the feed rate
    adds to a mass credit, and a whole segment enters the chamber (class 0) the moment the
    credit reaches half a segment's mass, so the fed mass follows the integral of the feed
    rate to within half a segment; once the pool's ``segment_pool`` segments are in, the
    feed stops (``pool_exhausted_s``: when the credit asks for more). The DEM's segment also
    falls down the chute first (~0.05 s), which this model leaves out. With
    ``feed="continuous"`` the feed rate enters class 0 as a rate (the pool as a mass)."""

    FEEDS = ("segments", "continuous")

    def __init__(self, model: BatchGrinding, segment_mass_kg, segment_pool, max_rotor_speed_rpm,
                 loss=None, log=None, feed="segments"):
        if feed not in self.FEEDS:
            raise ParameterError(f"feed = {feed!r}; allowed: {', '.join(self.FEEDS)}")
        self.feed = feed
        self.feed_credit_kg = 0.0
        self.n_released = 0
        self.model = model
        self.segment_mass_kg = float(segment_mass_kg)
        self.segment_pool = int(segment_pool)
        if max_rotor_speed_rpm > model.max_speed_rpm:
            raise ParameterError(
                f"max_rotor_speed_rpm = {max_rotor_speed_rpm:g} r/min is above the highest speed "
                f"of the reduced model's calibration ({model.max_speed_rpm:g} r/min); allowed: "
                f"[0, {model.max_speed_rpm:g}] r/min")
        self.rpm_max = float(max_rotor_speed_rpm)
        self.loss = loss or (lambda omega: 0.0)
        self.x = np.zeros(model.n_classes + 2)
        self.time_s = 0.0
        self.energy_J = 0.0
        self.fed_kg = 0.0
        self.rpm_now = 0.0
        self.feed_rate_kg_s = 0.0
        self.pool_exhausted_s = None
        self.dt = 0.0                # no time step: exact between communication points
        self._prev = (0.0, 0.0, 0.0)  # time, energy, passed at the previous observe
        self._row = None
        self.log = log or (lambda *a: None)

    def describe(self):
        return (f"reduced-order mill (batch grinding, {self.model.n_classes} classes, "
                f"calibrated at {', '.join(f'{s:g}' for s in self.model.speeds_rpm[1:])} r/min)")

    def set_inputs(self, rotor_speed_rpm=None, feed_rate_kg_s=None):
        if rotor_speed_rpm is not None:
            v = check_range("rotor_speed_rpm", rotor_speed_rpm, 0.0, self.rpm_max, unit="r/min")
        if feed_rate_kg_s is not None:
            f = check_range("feed_rate_kg_s", feed_rate_kg_s, 0.0, 1.0, unit="kg/s")
        if rotor_speed_rpm is not None:
            self.rpm_now = v
        if feed_rate_kg_s is not None:
            self.feed_rate_kg_s = f

    def step_to(self, t_s):
        if self.feed == "segments":
            self._step_segments(float(t_s))
            return self.observe()
        dt = float(t_s) - self.time_s
        if dt > 0:
            pool = self.segment_pool * self.segment_mass_kg
            feed = self.feed_rate_kg_s
            if feed > 0 and self.fed_kg + feed * dt > pool:      # the pool runs out
                t_left = max(0.0, (pool - self.fed_kg) / feed)
                if t_left > 0:
                    self._advance(t_left, feed)
                if self.pool_exhausted_s is None:
                    self.pool_exhausted_s = self.time_s
                dt = float(t_s) - self.time_s
                feed = 0.0
            if dt > 0:
                self._advance(dt, feed)
        return self.observe()

    def _step_segments(self, t_end):
        """Advance to ``t_end`` without feed into the chamber, releasing whole segments at the
        times the feed rate's credit reaches half a segment."""
        m = self.segment_mass_kg
        while self.time_s < t_end:
            rate = self.feed_rate_kg_s
            more = self.n_released < self.segment_pool
            counting = more or self.pool_exhausted_s is None
            t_ev = math.inf
            if rate > 0 and counting:
                need = (0.5 * m if more else 0.0) - self.feed_credit_kg
                t_ev = self.time_s + max(need, 0.0) / rate
            t_next = min(t_ev, t_end)
            if t_next > self.time_s:
                if counting:
                    self.feed_credit_kg += rate * (t_next - self.time_s)
                self._advance(t_next - self.time_s, 0.0)
                self.time_s = t_next                   # exactly (no drift from the sums)
            if t_ev > t_end:
                break
            if more:                                   # a segment enters the chamber
                self.x[0] += m
                self.fed_kg += m
                self.feed_credit_kg -= m
                self.n_released += 1
            else:                                      # the feed asks for more than the pool
                self.pool_exhausted_s = self.time_s
                self.log(f"t = {self.time_s:.4f} s: all {self.segment_pool} segments of the "
                         f"pool are fed; the feed stops")

    def _advance(self, dt, feed):
        w0 = self.x[-1]
        self.x = self.model.advance(self.x, dt, self.rpm_now, feed)
        omega = self.rpm_now * 2 * math.pi / 60
        self.energy_J += (self.x[-1] - w0) + self.loss(omega) * dt
        self.fed_kg += feed * dt
        self.time_s += dt

    def observe(self):
        K = self.model.n_classes
        t0, e0, p0 = self._prev
        if self._row is not None and self.time_s <= t0:
            return dict(self._row)
        passed = float(self.x[K])
        chamber = float(self.x[:K].sum())
        dtau = self.time_s - t0
        power = (self.energy_J - e0) / dtau if dtau > 0 else 0.0
        omega = self.rpm_now * 2 * math.pi / 60
        eta = passed / self.fed_kg if self.fed_kg > 0 else 0.0
        row = dict(time_s=self.time_s, rotor_speed_rpm=self.rpm_now, eta=eta, eta_fed=eta,
                   eta_fragments=math.nan, power_W=power,
                   torque_Nm=power / omega if omega > 0 else 0.0,
                   powder_flow_kg_s=(passed - p0) / dtau if dtau > 0 else 0.0,
                   discharged_mass_kg=passed, powder_mass_kg=passed + float(self.x[K - 1]),
                   chamber_mass_kg=chamber, fed_mass_kg=self.fed_kg,
                   specific_energy_kWh_t=(self.energy_J / 3.6e6) / (passed / 1e3) if passed > 0 else 0.0,
                   energy_J=self.energy_J, intact_bond_fraction=math.nan,
                   stage=0,                       # not modelled: the DEM's alone
                   n_fed_segments=int(math.floor(self.fed_kg / self.segment_mass_kg + 0.5)),
                   feed_rate_kg_s=self.feed_rate_kg_s)
        self._prev = (self.time_s, self.energy_J, passed)
        self._row = dict(row)
        return row

    def get_state(self) -> bytes:
        d = dict(self.__dict__)
        d.pop("log", None)
        d.pop("loss", None)
        return pickle.dumps(d, protocol=pickle.HIGHEST_PROTOCOL)

    def restore(self, data: bytes):
        """Go back to a ``get_state`` of this mill (the same model and loss)."""
        d = pickle.loads(data)
        d.pop("model", None)
        self.__dict__.update(d)
        return self


def arrivals_from_record(rec):
    """(bin end times, mass that has entered the grinding chamber by then) of a DEM kinetics
    record: the chamber's hold-up + passed + taken out below the mass floor."""
    from model.scenarios.mill.fines import KINETICS_BIN_S
    bins = rec["bins"]
    t = np.array([b["t0_s"] + KINETICS_BIN_S for b in bins])
    hold = np.array([np.sum(b["class_kg_s"]) / b["duration_s"] if b["duration_s"] > 0 else 0.0
                     for b in bins])
    entered = hold + _bin_mean_cumulative(bins, "passed_kg") + _bin_mean_cumulative(bins, "removed_kg")
    # never more than the batch: an element passes its fines at once when it reaches the
    # screen, so a bin's passage is bursty and the bin means still scatter by +-0.3 % of
    # the batch around it once all of it has entered
    return t, np.minimum(np.maximum.accumulate(entered), float(rec["fed_mass_kg"]))


def _bin_mean_cumulative(bins, key):
    """The cumulative ``key`` (mass passed, or taken out) as a mean over each bin, the time
    base of the bins' hold-up (a mean too): the sum of the earlier bins and half of this
    one's. The sum at each bin's end would count what leaves within the bin twice, once in
    the hold-up's mean and once as gone (0.6-0.7 % of the batch at the 1 s check's peak
    passage, 2840 r/min, where the check's reduced model passed 100.1 % of the batch; what
    the bursts leave is capped in ``arrivals_from_record``)."""
    v = np.array([b[key] for b in bins], float)
    return np.cumsum(v) - 0.5 * v


def state_from_record(model: BatchGrinding, rec, t_s, outside_to_coarsest=True):
    """The reduced model's state (class masses, passed, work) from a DEM kinetics record
    (``model.scenarios.mill.kinetics``) at ``t_s``: the chamber's mean class masses over the
    kinetics bin ending at ``t_s``, the mass passed by then; fed material not (yet) in the
    chamber goes to the coarsest class unless ``outside_to_coarsest`` is False (then it is
    left out: feed it as the chamber receives it, ``arrivals_from_record``). Returns (state,
    fed mass)."""
    from model.scenarios.mill.fines import KINETICS_BIN_S
    K = model.n_classes
    # the bin that ends at t_s (its mean hold-up is the state just before t_s): the same time
    # base as arrivals_from_record, whose entered mass is counted at the bins' ends (the bin
    # starting at t_s would count the mass entering within it twice: 0.8 g of the batch of
    # 26.3 g at 0.06 s and 2840 r/min, while the feed is still arriving)
    bins = [b for b in rec["bins"] if b["t0_s"] + KINETICS_BIN_S <= t_s + 1e-12]
    if not bins or bins[-1]["duration_s"] <= 0:
        raise ParameterError(f"the DEM run has no material in the chamber at {t_s:g} s")
    b = bins[-1]
    cls = np.asarray(b["class_kg_s"], float) / b["duration_s"]
    fed = float(rec["fed_mass_kg"])
    passed = float(_bin_mean_cumulative(bins, "passed_kg")[-1])   # on the hold-up's time base
    x = np.zeros(K + 2)
    x[:K] = cls
    if outside_to_coarsest:
        x[0] += max(0.0, fed - passed - cls.sum())
    x[K] = passed
    return x, fed


def removals_from_record(rec):
    """(bin end times, cumulative mass the DEM took out below its mass floor)."""
    from model.scenarios.mill.fines import KINETICS_BIN_S
    bins = rec["bins"]
    return (np.array([b["t0_s"] + KINETICS_BIN_S for b in bins]),
            np.cumsum([b["removed_kg"] for b in bins]))


def predict_eta(model: BatchGrinding, x, t0_s, times_s, rotor_speed_rpm, fed_kg, arrivals=None,
                removals=None, with_work=False):
    """eta at ``times_s`` (>= t0_s) from the state ``x`` at ``t0_s``, constant speed;
    ``arrivals`` (times, cumulative mass entered) feeds the chamber between the times;
    ``removals`` (times, cumulative mass) takes that much out of the chamber after each
    interval, from every class in proportion (to follow a DEM that stops resolving some
    of its material). ``with_work``: also the material work since ``t0_s`` (J) at the times."""
    out, work, t = [], [], float(t0_s)
    x = np.asarray(x, float)
    K = model.n_classes
    w0 = float(x[K + 1])
    for te in times_s:
        if te > t:
            f = 0.0
            if arrivals is not None:
                ta, ea = arrivals
                f = max(0.0, float(np.interp(te, ta, ea) - np.interp(t, ta, ea))) / (te - t)
            x = model.advance(x, te - t, rotor_speed_rpm, f)
            if removals is not None:
                tr, er = removals
                dm = max(0.0, float(np.interp(te, tr, er) - np.interp(t, tr, er)))
                held = float(x[:K].sum())
                if held > 0:
                    x = x.copy()
                    x[:K] *= max(0.0, 1.0 - dm / held)
            t = te
        out.append(float(x[K]) / fed_kg)
        work.append(float(x[K + 1]) - w0)
    return (np.array(out), np.array(work)) if with_work else np.array(out)


def work_from_record(rec, t0_s, times_s):
    """The DEM's shaft work on the material (J) from ``t0_s`` to each of ``times_s``: its
    kinetics bins' work, summed over the bins from ``t0_s`` and linear within a bin."""
    from model.scenarios.mill.fines import KINETICS_BIN_S
    bins = [b for b in rec["bins"] if b["t0_s"] >= t0_s - 1e-12]
    tb = np.array([t0_s] + [b["t0_s"] + KINETICS_BIN_S for b in bins])
    cum = np.concatenate([[0.0], np.cumsum([b["energy_J"] for b in bins])])
    return np.interp(np.asarray(times_s, float), tb, cum)
