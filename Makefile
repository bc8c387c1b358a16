# Two commands on a fresh clone: `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test test-vcan lint venv clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/gimbal-hil compare --out out/demo

test: $(STAMP)
	$(PY) -m pytest -q

# the SocketCAN tier: boots a small qemu VM with a CAN-enabled kernel and vcan0 (the host
# kernel has no CAN); slow (software emulation), not part of `make test`
test-vcan: $(STAMP)
	tools/run-in-vcan-vm.sh --setup
	tools/run-in-vcan-vm.sh -- $(PY) -m pytest -q -m vcan -p no:cacheprovider

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean:
	rm -rf $(VENV) out .pytest_cache
