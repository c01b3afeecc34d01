# Rehap: the two commands are `make run` and `make test` (see README.md).
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
REHAP := $(VENV)/bin/rehap
PACKAGES := routines gateway webapp
DEVICE_BUILD := build/device
INSTALLED := $(VENV)/.installed

.PHONY: run test install sim device console test-python test-device firmware-check bench clean

run: sim console
	@$(REHAP) up

test: device console
	@ctest --test-dir $(DEVICE_BUILD) --output-on-failure --timeout 300
	@tools/loopback-only $(PY) -m pytest

install: $(INSTALLED)

# The venv is rebuilt when a package's dependencies or the pins change.
$(INSTALLED): constraints.txt requirements-dev.txt $(foreach p,$(PACKAGES),$(p)/pyproject.toml) tools/system-deps.sh
	@bash tools/system-deps.sh
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	@$(PY) -m pip install --quiet --disable-pip-version-check -c constraints.txt -r requirements-dev.txt $(foreach p,$(PACKAGES),-e ./$(p))
	@touch $@

# The simulator alone (what `make run` needs), then everything with the tests.
sim: install
	@cmake -S device -B $(DEVICE_BUILD) -G Ninja -Wno-dev >/dev/null
	@cmake --build $(DEVICE_BUILD) --target rehap-sim
	@ln -sf ../../$(DEVICE_BUILD)/rehap-sim $(VENV)/bin/rehap-sim

device: sim
	@cmake --build $(DEVICE_BUILD)

# The therapist console: npm ci from the lockfile (exact versions; no install
# scripts), then esbuild bundles webapp/console/src into the webapp's static/console/.
CONSOLE := webapp/console
CONSOLE_BUNDLE := webapp/src/rehap_webapp/static/console/console.js
console: $(CONSOLE_BUNDLE)

$(CONSOLE)/node_modules/.installed: $(CONSOLE)/package.json $(CONSOLE)/package-lock.json
	@command -v npm >/dev/null || { echo "console: npm (Node.js 20) is needed to build the console" >&2; exit 1; }
	@cd $(CONSOLE) && npm ci --ignore-scripts --no-audit --no-fund --loglevel=error
	@touch $@

$(CONSOLE_BUNDLE): $(CONSOLE)/node_modules/.installed $(CONSOLE)/build.mjs $(shell find $(CONSOLE)/src -type f 2>/dev/null)
	@cd $(CONSOLE) && node build.mjs

firmware-check:
	@bash device/tools/firmware-check.sh

# Benchmarks print their figures; they are not tests and gate nothing.
bench: install device console
	@echo "== routine check (10,000 lines) =="; $(PY) bench/routine_check.py
	@echo "== plant model =="; $(DEVICE_BUILD)/bench_plant device/sim/plant_default.json
	@echo "== firmware cost on the Cortex-M3 (qemu) =="; bash bench/firmware_cycles/run.sh
	@echo "== webapp API latency, 20 WebSocket clients at 10 Hz =="; $(PY) bench/webapp/bench_api.py
	@echo "== console: main thread's longest task during a run's live plot (20 Hz) =="; tools/loopback-only $(PY) bench/console/bench_live_plot.py

clean:
	rm -rf build $(VENV) $(CONSOLE)/node_modules webapp/src/rehap_webapp/static/console
