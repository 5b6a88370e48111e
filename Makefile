# Two commands on a fresh clone: `make demo` and `make test`. Both create .venv themselves.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
FMRC   := $(VENV)/bin/fmrc

.PHONY: install demo test bench clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,sim,viz]'
	touch $@

install: $(VENV)/.installed

# a whole integrator-chains session: router, runner and controller over Zenoh, then the trial table
demo: install
	$(FMRC) run integrator-chains --trials 4 --seed 2016 --clock lockstep

test: install
	$(PY) -m pytest -q

# benchmarks are run by hand and print their figures (see README, "Performance")
bench: install
	$(PY) tools/bench/roundtrip.py
	$(PY) tools/bench/lockstep.py
	$(PY) tools/bench/realtime.py --seconds 60
	$(PY) tools/bench/ic_checker.py
	$(PY) tools/bench/ic_controller.py
	$(PY) tools/bench/dubins_sim.py

clean:
	rm -rf $(VENV) results .pytest_cache
