# Two commands on a fresh clone: `make demo` and `make test`. Both create .venv themselves.
PYTHON ?= python3
VENV   := .venv
ROS_VENV := .venv-ros2
PY     := $(VENV)/bin/python
FMRC   := $(VENV)/bin/fmrc

.PHONY: install browser ros2 ros2-or-skip demo test report bench clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,sim,viz,gym]'
	touch $@

install: $(VENV)/.installed

# a whole integrator-chains session: router, runner and controller over Zenoh, then the trial table
demo: install
	$(FMRC) run integrator-chains --trials 4 --seed 2016 --clock lockstep

# headless Chromium for the report's browser test; where it cannot be installed (not root, no apt-get,
# no network) the test skips and says why, and the build goes on
browser:
	@command -v chromium >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 && \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium fonts-liberation \
	  >/dev/null; } || echo "chromium is not installed: tests/test_report.py's browser test will skip"

# ROS 2 (Kilted wheels) and the dynamaestro interfaces in .venv-ros2, for the ROS 2 bridge; the stamp is
# remade only when what it is built from changes, so a second run costs nothing
$(ROS_VENV)/.installed: pyproject.toml tools/ros2/setup.sh tools/ros2/build-requirements.txt \
		tools/ros2/build_interfaces.py $(wildcard ros2/dynamaestro/*.* ros2/dynamaestro/*/*)
	tools/ros2/setup.sh $(ROS_VENV) $(PYTHON)
	touch $@

ros2: $(ROS_VENV)/.installed

# make test sets ROS 2 up, but a machine where that fails (no cmake, no network) still runs the main
# suite: tests/ros2 then skip and say why
ros2-or-skip:
	@$(MAKE) --no-print-directory ros2 || echo "make ros2 failed: the ROS 2 tests (tests/ros2) will skip"

# most tests wait (leases, grace periods, step budgets, real-time trials): TEST_WORKERS xdist workers run
# them side by side beyond the core count; loadgroup keeps each module-scoped session on one worker.
# The ROS 2 set-up (downloads, a C++ build) runs meanwhile at low priority; tests/ros2 run after it.
TEST_WORKERS ?= 3

test: install browser
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy
	@{ nice -n 19 $(MAKE) --no-print-directory ros2-or-skip > $(VENV)/ros2-setup.log 2>&1; } & ros=$$!; \
	$(PY) -m pytest -q --durations=15 -n $(TEST_WORKERS) --dist loadgroup --ignore=tests/ros2; code=$$?; \
	wait $$ros; tail -n 3 $(VENV)/ros2-setup.log; \
	$(PY) -m pytest -q --durations=5 -n 2 tests/ros2 || code=1; exit $$code

# the README's report and its screenshot: sessions of both domains, the 2016 reference's results
report: install browser
	rm -rf results/report/*.json results/report/*.logs
	$(FMRC) run integrator-chains --trials 3 --seed 1 --clock lockstep --results results/report/ic-seed1.json
	$(FMRC) run integrator-chains --trials 3 --seed 2 --clock lockstep --results results/report/ic-seed2.json
	$(FMRC) run dubins-traffic --trials 3 --seed 7 --clock lockstep --results results/report/dubins.json
	$(FMRC) report alpha/reference=results/report/ic-seed1.json alpha/seed2=results/report/ic-seed2.json \
	    fmrbenchmark/2016=tests/samples/integrator_chains-results-reference-run.json \
	    drivers/reference=results/report/dubins.json \
	    -o results/report/site --screenshot docs/img/report-index.png

# benchmarks are run by hand and print their figures (see README, "Performance")
bench: install
	$(PY) tools/bench/roundtrip.py
	$(PY) tools/bench/decode.py
	$(PY) tools/bench/lockstep.py
	$(PY) tools/bench/realtime.py --seconds 60
	$(PY) tools/bench/ic_checker.py
	$(PY) tools/bench/ic_controller.py
	$(PY) tools/bench/dubins_sim.py

clean:
	rm -rf $(VENV) $(ROS_VENV) results .pytest_cache
