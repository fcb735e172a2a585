# `make demo` and `make test` each set up .venv when it is missing, then run.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test check reproduce benchmark lab docs clean

$(STAMP): pyproject.toml
	test -d $(VENV) || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e ".[test]"
	$(BIN)/python -m ipykernel install --sys-prefix --name python3 >/dev/null
	touch $(STAMP)

# Rewrites results/demo/ each time (--overwrite replaces only the files its run before wrote).
demo: $(STAMP)
	$(BIN)/drake-avic run diagrams/multi_collision.yaml --trials 3 --out results/demo --overwrite --record-html

# JupyterLab on notebooks/, from .venv (installs the notebooks extra first).
# JupyterLab on this machine only (127.0.0.1), and as root too (it refuses root without --allow-root).
lab: $(STAMP) $(VENV)/.lab
	$(BIN)/jupyter lab --notebook-dir=notebooks --ServerApp.ip=127.0.0.1 $(if $(filter 0,$(shell id -u)),--allow-root)

$(VENV)/.lab: pyproject.toml
	$(BIN)/pip install --quiet -e ".[test,notebooks]"
	touch $@

# Every tier (unit, systems, sim, repro) on all cores.
test: $(STAMP)
	$(BIN)/python -m pytest -q -n auto --dist loadgroup

# The fast unit tier: numpy cores and scenario checks, no simulation.
check: $(STAMP)
	$(BIN)/python -m pytest -q -n auto tests/unit

# The API reference (Sphinx autodoc) and docs/*.md, warnings as errors, into build/docs.
docs: $(STAMP)
	$(BIN)/python -m sphinx -W --keep-going -b html docs build/docs

reproduce: $(STAMP)
	$(BIN)/drake-avic reproduce all --out results

benchmark: $(STAMP)
	$(BIN)/python benchmarks/bench_station.py
	$(BIN)/python benchmarks/bench_contact_handling.py

clean:
	rm -rf $(VENV) results build *.egg-info
