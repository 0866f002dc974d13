# astramill: every target bootstraps .venv from requirements.txt when it is missing.
PY      := .venv/bin/python
VENV_OK := .venv/.installed
THREADS ?= 2

.PHONY: run test test-slow bench bench-lammps fmu venv clean

venv: $(VENV_OK)
$(VENV_OK): requirements.txt
	python3.11 -m venv .venv 2>/dev/null || python3 -m venv .venv
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements.txt
	touch $(VENV_OK)

run: $(VENV_OK)
	$(PY) -m cosim.studies.main_job --out runs/main

test: $(VENV_OK)
	$(PY) -m pytest -q -m "not slow" tests

test-slow: $(VENV_OK)
	$(PY) -m pytest -q -m "slow" tests

bench: $(VENV_OK)
	$(PY) -m model.bench
	$(PY) -m cosim.fmu_bench --out build/bench

# the hammer mill as an FMI 2.0 co-simulation FMU: build/AstragalusHammerMill.fmu, validated
fmu: $(VENV_OK)
	$(PY) -m fmu.build --out build

# the same bonded_cylinder case in LAMMPS (bond bpm/rotational + pair granular), side by
# side: its own venv (.venv-peers, the PyPI lammps wheel + mpich), MPI ranks as "threads"
PEERS_PY := .venv-peers/bin/python
PEERS_OK := .venv-peers/.installed
PACKING  := .cache/bench_lammps/packing.txt

$(PEERS_OK): requirements-peers.txt
	python3.11 -m venv .venv-peers 2>/dev/null || python3 -m venv .venv-peers
	$(PEERS_PY) -m pip install -q --upgrade pip
	$(PEERS_PY) -m pip install -q -r requirements-peers.txt
	touch $(PEERS_OK)

bench-lammps: $(VENV_OK) $(PEERS_OK)
	$(PY) -m model.bench_lammps --write-packing $(PACKING)
	$(PEERS_PY) -m model.bench_lammps --packing $(PACKING) --threads 1,$(THREADS) --steps 2000

clean:
	# the calibration run store (runs/calibration) is kept: it is committed and resumable
	find runs -mindepth 1 -maxdepth 1 ! -name calibration -exec rm -rf {} + 2>/dev/null; true
	rm -rf build .pytest_cache .numba_cache .cache
