# Two commands do all the set-up on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
READY := $(VENV)/.ready-$(shell cat pyproject.toml requirements-dev.txt 2>/dev/null | sha1sum | cut -c1-8)

.PHONY: demo test test-fast bench lint clean extension eval eval-model

$(READY): pyproject.toml requirements-dev.txt
	@command -v $(PYTHON) >/dev/null || { echo "need $(PYTHON) (bpy 5.0 needs Python 3.11)"; exit 1; }
	rm -rf $(VENV)
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements-dev.txt
	$(PY) -m pip install -q --no-deps --no-build-isolation -e .
	touch $@

# the suite runs on every core (pytest-xdist; tests/conftest.py keeps each module, and the modules that share
# the MakeHuman fit, on one worker); one worker per core, so each does its linear algebra on one thread (with
# OpenBLAS's default of a thread per core the workers' threads fight over the cores: the correctives' build ran
# 30% slower that way on two cores)
ONE_THREAD := OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
test: $(READY)
	$(PY) -m ruff check .
	$(ONE_THREAD) $(PY) -m pytest -q -n auto --dist loadgroup tests

# the quick tier while working (under 2 minutes): no fits, no Blender, no extension build
test-fast: $(READY)
	$(PY) -m ruff check .
	$(ONE_THREAD) $(PY) -m pytest -q -n auto --dist loadgroup -m "not slow and not blender" tests

demo: $(READY)
	$(PY) -m anatomic_hand.cli demo --out demo

bench: $(READY)
	$(PY) tools/bench.py

lint: $(READY)
	$(PY) -m ruff check .

clean:
	rm -rf $(VENV) demo .pytest_cache

extension: $(READY)
	$(PY) tools/extension.py --output-dir dist

eval: $(READY)
	$(PY) tools/eval_registration.py --count 20 --workers 2 --out eval
	$(PY) tools/eval_foreign.py --count 6 --workers 2 --out eval/foreign

eval-model: $(READY)
	$(PY) tools/eval_model.py --poses 5 --workers 2 --out eval_model
