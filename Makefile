# Two entry points for a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test bench lint clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# What the demo needs alone (the runtime, the simulator, matplotlib for its plots): a first
# `make demo` installs no torch, SB3 or RotorPy. After `make test` it finds them all there.
DEMO_STAMP := $(VENV)/.demo-installed
$(DEMO_STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[demo]'
	touch $(DEMO_STAMP)

# The flight page's browser test drives Debian's chromium through its chromedriver: installed
# once with apt when missing (make demo does not need it).
BROWSER_DRIVER := /usr/bin/chromedriver
$(BROWSER_DRIVER):
	$$( [ "$$(id -u)" -eq 0 ] || echo sudo ) sh -c 'apt-get update -qq && \
		DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver >/dev/null'

# The systemd unit's tests run systemd-analyze (verify, and the security exposure rating).
SYSTEMD_ANALYZE := /usr/bin/systemd-analyze
$(SYSTEMD_ANALYZE):
	$$( [ "$$(id -u)" -eq 0 ] || echo sudo ) sh -c 'apt-get update -qq && \
		DEBIAN_FRONTEND=noninteractive apt-get install -y -qq systemd >/dev/null'

# The main job on a bundled default: the flight runtime flies square_z against the simulator
# process (software in the loop, lockstep), and the report is printed.
demo: $(DEMO_STAMP)
	$(BIN)/quad sitl --scenario square_z --lockstep --out demo/sitl

test: $(STAMP) $(BROWSER_DRIVER) $(SYSTEMD_ANALYZE)
	$(BIN)/python -m pytest

bench: $(STAMP)
	for script in bench/*.py; do $(BIN)/python $$script || exit 1; done

lint: $(STAMP)
	$(BIN)/ruff check .

clean:
	rm -rf $(VENV) demo
