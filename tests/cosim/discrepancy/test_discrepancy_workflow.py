"""The whole discrepancy workflow with full DEM runs, all slow (``make test-slow``): on the
small design a hidden loading-speed effect is found, named and added (the gap shrinks) and
data without a hidden effect give no disagreement (191 s of a 1,090 s ``make test`` in
session 17, moved to keep the suite within its budget; the workflow's parts are tested in
the other test_discrepancy_* modules); on the default design every effect at typical
strength."""
import csv
import json
import os
from pathlib import Path

import numpy as np
import pytest

from cosim.discrepancy.stats import held_out_noise_p, held_out_not_worse
from cosim.discrepancy.synthesize import synthesize
from cosim.discrepancy.workflow import run_workflow
from model import effects
from model.parameters import load_root_model

SEEDS = (0, 1, 2)


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    return tmp_path_factory.mktemp("discrepancy_store")


def _run(tmp, store, effect, strength, seed, design="small", seeds=SEEDS, mill_seeds=(0, 1),
         workers=2):
    data = tmp / f"data_{effect}_{strength}_{seed}"
    synthesize(effect, strength, seed, data, design=design, workers=workers, store_dir=store,
               progress=False)
    assert not any("effect" in p.read_text() or (effect != "none" and effect in p.read_text())
                   for p in data.glob("*.csv"))
    out = tmp / f"out_{effect}_{strength}_{seed}"
    res = run_workflow(data, out, seeds=seeds, mill_seeds=mill_seeds, workers=workers,
                       store_dir=store, progress=False, log=lambda *a: None)
    return res, json.loads((out / "verdict.json").read_text()), out


@pytest.mark.slow
def test_hidden_rate_effect_is_named_and_added(tmp_path, store):
    res, v, out = _run(tmp_path, store, "rate_dependent_strength", 3.0, 0)
    assert v["status"] == "named", v["candidates"]
    assert v["effect"] == "rate_dependent_strength"
    truth = 3.0 * effects.get_effect("rate_dependent_strength").parameters[0].typical
    assert 0.5 * truth < v["parameters"]["rate_sensitivity"] < 1.5 * truth
    assert any(r["label"].endswith("at 10 mm/s") for r in v["located"])
    gap = v["gap"]["rate_dependent_strength"]["compression"]["fitted"]
    assert gap["rms_z_after"] < gap["rms_z_before"]
    rows = list(csv.DictReader(open(out / "comparisons.csv")))
    for r in rows:
        if r["flagged"] == "1":          # every located disagreement at least halved
            assert abs(float(r["z_after_rate_dependent_strength"])) < 0.5 * abs(float(r["z"]))
    new = load_root_model(v["root_model_files"]["rate_dependent_strength"])
    assert new.effects["rate_dependent_strength"]["rate_sensitivity"] == pytest.approx(
        v["parameters"]["rate_sensitivity"])
    for f in ("report.md", "comparisons.csv", "candidates.csv", "residuals_compression.png",
              "residuals_mill.png"):
        assert (out / f).stat().st_size > 0
    assert set(v["candidates"]) == {"base_refit", *effects.EFFECTS}


@pytest.mark.slow
def test_no_hidden_effect_gives_no_disagreement(tmp_path, store):
    res, v, out = _run(tmp_path, store, "none", 1.0, 1)
    assert v["status"] == "no_disagreement", v["candidates"]
    assert v["effect"] is None and v["located"] == []


@pytest.fixture(scope="module")
def default_store(tmp_path_factory):
    """One run store for the default design's checks: the model's runs are shared."""
    return Path(os.environ.get("ASTRAMILL_DISCREPANCY_STORE",
                               tmp_path_factory.mktemp("default_store")))


@pytest.mark.slow
@pytest.mark.timeout(3600)     # the first builds the shared store: ~20 min on 2 cores
@pytest.mark.parametrize("effect", list(effects.EFFECTS))
def test_default_design_typical_strength_named_and_held_out_gap_halves(tmp_path_factory,
                                                                       default_store, effect):
    """The issue's check on the default design (the first about 20 minutes on 2 cores, the
    next about 5-7: the model's runs are shared). On the held-out conditions of the
    experiment the hidden effect acts in, the design opens a gap (RMS z > 2: above the noise
    level, where a halving means something) and the added effect at least halves it; in
    an experiment it does not act in (the compression test for the mill's loss) the data are
    the base model's, and the added effect (with its re-fitted strength scale, re-run in
    full) must not make the held-out conditions worse than the workflow's own held-out gate
    allows."""
    store = default_store
    res, v, out = _run(tmp_path_factory.mktemp(effect), store, effect, 1.0, 0, design="default",
                       seeds=tuple(range(8)), mill_seeds=(0, 1), workers=2)
    assert v["status"] == "named" and v["effect"] == effect, v["candidates"]
    acts_in = set(effects.get_effect(effect).scenarios)
    for exp, parts in v["gap"][effect].items():
        if "held_out" not in parts:
            continue
        before, after = parts["held_out"]["rms_z_before"], parts["held_out"]["rms_z_after"]
        if exp in acts_in:     # the design opens a held-out gap, the added effect halves it
            assert before > 2 and after <= 0.5 * before, (exp, before, after)
        else:       # the workflow's held-out gate: not worse by 1.1 x, or at the noise level
            n = parts["held_out"]["n"]
            assert held_out_not_worse(after, before, held_out_noise_p(np.full(n, after))), \
                (exp, before, after)


@pytest.mark.slow
@pytest.mark.timeout(3600)     # run alone it builds the store itself
def test_default_design_null_data_no_disagreement(tmp_path_factory, default_store):
    store = default_store
    res, v, out = _run(tmp_path_factory.mktemp("none"), store, "none", 1.0, 0, design="default",
                       seeds=tuple(range(8)), mill_seeds=(0, 1), workers=2)
    assert v["status"] == "no_disagreement"
