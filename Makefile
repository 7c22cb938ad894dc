# Two entry points do all the set-up on a fresh machine:
#   make demo   - create .venv, install, run the whole line on embedded defaults
#   make test   - same set-up plus the Debian tools the tests talk to, then `ruff check` and the whole suite
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
# pytest worker processes: one per core of CI's 2; a file's tests stay on one worker (module fixtures built once)
TEST_WORKERS ?= 2
STAMP  := $(VENV)/.installed
APT_PACKAGES := socat mbpoll libmodbus-dev pkg-config chromium chromium-driver

.PHONY: demo test lint venv system-deps clean bench

$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "error: $(PYTHON) not found (Python >= 3.11 is required; set PYTHON=...)" >&2; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# torch first and pinned: the CPU wheel (see README, 'Other platforms')
	$(PY) -m pip install --quiet "torch==2.13.0"
	$(PY) -m pip install --quiet -e ".[test]"
	@touch $(STAMP)

venv: $(STAMP)

# The tests use independent peers (mbpoll, libmodbus, socat) and a real browser (chromium).
system-deps:
	@missing=""; \
	for p in $(APT_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages:$$missing"; \
	  SUDO=""; [ "$$(id -u)" = 0 ] || SUDO=sudo; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing >/dev/null; \
	fi

demo: $(STAMP)
	$(VENV)/bin/cullreplant demo

# ruff's configuration is in pyproject.toml; a finding fails `make test` before the suite runs
lint: $(STAMP)
	$(VENV)/bin/ruff check .

test: lint system-deps
	$(PY) -m pytest -n $(TEST_WORKERS) --dist loadfile

bench: $(STAMP)
	$(PY) -m bench

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
