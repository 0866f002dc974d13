"""Optimisation of the hammer mill's speed and design on surrogates of noisy simulation runs.

    python -m cosim.studies.mill_optimise --out runs/mill_optimise [--fmu FILE | --direct |
        --synthetic] [--eta-required 0.6] [--power-limit 1200] [--at-time 0.2]
        [--problems speed,fastest,design,pareto] [--param segment_pool=5] [--feed-mass KG]
        [--seeds-fit 0,1] [--seeds-verify 100,101] [--n-initial 5] [--workers 2]

By default every simulation run is the mill FMU in fmpy (``cosim.studies.mill_sweep.
make_evaluator``: each (point, seed) is one run of ``--at-time`` seconds, kept in the sweep's
run store under ``--out/runs``, so an interrupted or repeated optimisation reuses finished
runs); ``--synthetic`` uses the analytic stand-in below.

Each run of the mill (the FMU, 1-2 minutes) returns time series whose end values scatter
from seed to seed and are not smooth in the factors, so the optimiser never sees the
simulation directly. The loop is:

1. an initial design (speeds over the box; for the design problem a Box-Behnken set) is run
   with the fit seeds ``seeds_fit``;
2. every feature (breakage rate, mean shaft power, specific energy, time to reach the target)
   gets a smooth surrogate: a full quadratic response surface in coded factors fitted by
   least squares to all runs so far (linear when there are too few distinct points, with a
   note), with its residual sd and the pooled seed-to-seed sd;
3. casadi ``Opti`` + IPOPT (exact derivatives of the surrogates) solves the problem from
   several starts, the best feasible solution is kept; an integer factor (hammer_count) is
   relaxed, then fixed at the neighbouring integers and re-solved;
4. the optimum is run with fresh verification seeds ``seeds_verify``; surrogate and
   simulation agree when, for the objective and each constraint quantity,
   ``|simulation mean - prediction| <= 2 sd / sqrt(n_verify)``, the sd being the
   verification runs' own sd floored by the pooled seed sd of the fit (and by 0.5 % of
   the prediction, so that a nearly deterministic simulation can agree at all);
5. if they disagree and rounds remain, the verification runs join the data, points at the
   optimum +- 10 % of each factor's range are run with the fit seeds, and 2-4 repeat, the
   refit now weighting the runs near the last optimum (a global quadratic never becomes
   exact near the optimum however many runs are added there; see ``_run_problem``).

"Agree" says the surrogate is right at the point it chose, not that the point is the true
optimum: on a flat objective the verification (2 seeds, 5-8 % scatter) cannot tell
optima a few per cent apart. At an active constraint the simulation's mean falls on
either side of the limit about equally often; ``constraint_backoff`` tightens the
surrogate constraints by that many standard errors when the simulation must meet them.
When a back-off is set, a round agrees but the verification mean still breaks a
constraint, and rounds remain, the next round re-solves with the back-off raised by the
excess in standard errors (at least one); the result is the last round that agreed and met the constraints (else the last that
agreed, else the last), so a later round that disagrees never undoes a verified one.

The single seam to the simulation is the callable ``evaluate(points, seeds) -> records``
(see ``Study``); ``synthetic_evaluator`` is an analytic stand-in with the mill's physics
shape, used by the tests and by ``--synthetic``. Infeasible requests raise ``Infeasible``
(its ``details`` is the JSON-able result with ``status = "infeasible"``), declared when the
surrogate has no feasible point, no run meets the constraints on its seed mean and the
simulation confirms the surrogate at its best point under the power limit (or the rounds
run out, which the message says); the command line exits with status 3 when any problem
is infeasible.

Outputs with ``out_dir``: ``<problem>.json`` (the result), ``<problem>_evaluations.csv``
(every run: factors, seed, features, round, role fit|verify), ``<problem>.png`` and a
section of ``report.md``; ``pareto_front`` writes ``pareto.csv`` and ``pareto.png``.

The package, one file per concern: ``features`` (constants, run-record features),
``synthetic`` (the analytic stand-in), ``surrogate`` (response surfaces), ``study`` (the
runs so far), ``solve`` (casadi/IPOPT, trust boxes, initial designs), ``problems`` (the
verify-and-refine loop of each problem), ``outputs`` (JSON, CSV, PNG, report);
``cosim.studies.mill_optimise`` is its command line.
"""
from cosim.studies.optimise.features import (DEFAULT_DESIGN_BOUNDS, FEATURES, FED_MASS_KG,
                                             eta_at, mean_power_W, record_features,
                                             specific_energy_kWh_t, time_to_reach_s)
from cosim.studies.optimise.problems import (Infeasible, fastest_speed, optimise_design,
                                             optimise_speed, pareto_front)
from cosim.studies.optimise.solve import initial_design
from cosim.studies.optimise.study import Study
from cosim.studies.optimise.surrogate import Surrogate, fit_surrogate
from cosim.studies.optimise.synthetic import SyntheticMill, synthetic_evaluator

__all__ = ["DEFAULT_DESIGN_BOUNDS", "FEATURES", "FED_MASS_KG", "Infeasible", "Study",
           "Surrogate", "SyntheticMill", "eta_at", "fastest_speed", "fit_surrogate",
           "initial_design", "mean_power_W", "optimise_design", "optimise_speed", "pareto_front",
           "record_features", "specific_energy_kWh_t", "synthetic_evaluator", "time_to_reach_s"]
