# Two commands do everything on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
PIP    := $(PY) -m pip
OUT    ?= results/paper

.PHONY: demo test install install-test bench clean

$(VENV)/created:
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip
	touch $@

$(VENV)/installed: $(VENV)/created pyproject.toml setup.py src/dualarm/control/_cdmc.c
	$(PIP) install --quiet -e .
	touch $@

$(VENV)/installed-test: $(VENV)/installed pyproject.toml
	$(PIP) install --quiet -e '.[test]'
	touch $@

install: $(VENV)/installed

install-test: $(VENV)/installed-test

demo: install
	$(VENV)/bin/dualarm run paper --out $(OUT)

test: install-test
	$(PY) -m pytest -q -n 2 tests

bench: install-test
	$(PIP) install --quiet -e '.[test,bench]'
	$(PY) bench/run.py

clean:
	rm -rf $(VENV) results build src/*.egg-info src/dualarm/control/*.so
