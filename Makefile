# Two commands on a fresh clone: `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test test-vcan lint venv clean bench bench-campaign bench-inertial bench-quick wheel wheel-check wheelhouse mutation

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/gimbal-hil compare --out out/demo

# the suite on TEST_WORKERS processes (pytest-xdist), then the tests marked `wallclock`
# alone: their verdict needs this host to meet the loop's 1 ms deadlines, which a second
# busy worker on a 2-core machine can take from them
TEST_WORKERS ?= 2
test: $(STAMP)
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist worksteal -m "not wallclock"
	$(PY) -m pytest -q -m wallclock

# the SocketCAN tier: boots a small qemu VM with a CAN-enabled kernel and vcan0 (the host
# kernel has no CAN); slow (software emulation), not part of `make test` (.ci/run runs
# both). One VM boot for the whole tier; only its files are collected (collecting the
# whole suite costs minutes in the guest); GIMBAL_VCAN_TIER=1: a missing vcan0 or tool
# fails its tests instead of skipping them, and neither hypothesis nor the pytest plugins
# are loaded (none is used; each import costs 20-40 times the host's). can-utils
# (canplayer) and iproute2 (ip, tc) are the host's: the guest runs the host's / read-only.
VCAN_TESTS := tests/test_vcan_kernel.py tests/test_vcan.py
test-vcan: $(STAMP)
	tools/run-in-vcan-vm.sh --setup
	tools/run-in-vcan-vm.sh -- env GIMBAL_VCAN_TIER=1 PYTEST_DISABLE_PLUGIN_AUTOLOAD=1 \
	    $(PY) -m pytest -v --durations=0 -m vcan -p no:cacheprovider -rs $(VCAN_TESTS)

# the hot path's figures, this tree beside each commit of BENCH_BASE (ee1c46a: main when the
# fast-path issue was filed, wire v1; 6c09464: main on wire v2 before the lean runtime;
# BENCH_BASE= measures this tree alone): one table; tools/bench.py --json for machines
BENCH_BASE ?= ee1c46a 6c09464
bench: $(STAMP)
	$(PY) tools/bench.py $(foreach rev,$(BENCH_BASE),--base $(rev)) --profile --out out/bench/bench.json
	$(PY) tools/bench_campaign.py
	$(PY) tools/inertial_targets.py --out out/bench/inertial.json
	$(PY) tools/inertial_budget.py
	$(PY) tools/inertial_sketch.py --prediction-scan 1.5,2,3,4,6

# a campaign's figures against issue 18's targets: one 10 s relative UDE run's real-time
# factor on one core beside a bare solve_ivp of the same closed loop (wall ratio), the
# inertial and fd profiles' runs, smoke.toml's throughput on 1 and 2 workers and the
# scheduling overhead per run, robustness.toml's first runs and its 1000 runs projected
bench-campaign: $(STAMP)
	$(PY) tools/bench_campaign.py

# the inertial stabilization's figures against issue 16's targets (scenarios/rocking.toml
# over the bus, seeds 1-5) and where they come from (the loop's own error, the gyro's
# walk, the rate prediction's filter): tools/inertial_targets.py, tools/inertial_budget.py
# and tools/inertial_sketch.py --prediction-scan, also run by `make bench`
bench-inertial: $(STAMP)
	$(PY) tools/inertial_targets.py --out out/bench/inertial.json
	$(PY) tools/inertial_budget.py
	$(PY) tools/inertial_sketch.py --prediction-scan 1.5,2,3,4,6

bench-quick: $(STAMP)
	$(PY) tools/bench.py --quick $(foreach rev,$(BENCH_BASE),--base $(rev)) --out out/bench/quick.json

# the clean install: dist/gimbal_hil-*.whl; the same wheel checked in a fresh venv outside
# the tree (.ci/run does it); a hash-pinned offline wheelhouse for the vehicle
wheel: $(STAMP)
	$(PY) -m pip wheel --quiet --no-deps -w dist .

wheel-check: $(STAMP)
	bash .ci/wheel-check

wheelhouse: $(STAMP)
	packaging/make-wheelhouse.sh wheelhouse $(PY)

# mutation testing of the safety files and the gyro's rate prediction (tools/mutation.py,
# [tool.mutmut] in pyproject.toml): not part of `make test`; 5-6 min for its 1353 mutants on
# 2 cores at load ~4 (24 min for 1019 at load ~14),
# stopped at MUTATION_BUDGET_S; prints the
# kill ratio (target >= 95 %) and every survivor not in tests/data/equivalent_mutants.txt
MUTATION_BUDGET_S ?= 3600
mutation: $(STAMP)
	$(PY) tools/mutation.py --budget-s $(MUTATION_BUDGET_S)

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean:
	rm -rf $(VENV) out .pytest_cache dist wheelhouse
