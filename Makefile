# astramill: every target bootstraps .venv from requirements.txt when it is missing.
PY      := .venv/bin/python
VENV_OK := .venv/.installed
THREADS ?= 2

.PHONY: run test test-slow bench fmu venv clean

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

clean:
	rm -rf runs build .pytest_cache .numba_cache
