# Two commands do everything on a fresh machine:
#   make run    set up what is missing, then fly the adaptive mission on the embedded default field
#               (the field-gain rule from a 2 cm/px survey, scored on weed IoU: the README's
#               experiment says why)
#   make test   set up what is missing, then run the test suite
# Set-up: Mesa's EGL libraries (apt, when missing and apt-get is available), a virtual
# environment in .venv, the CPU build of PyTorch and this package in editable mode.

PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
APT_PACKAGES := libegl1 libegl-mesa0 libgl1-mesa-dri
RUN_OUT ?= runs/default
# the survey at 2 cm/px (sim.mission.offline_init ships its initialisation for these levels)
RUN_LEVELS ?= 1,1.5,2
# what the default mission maximises (miou, interest or weed)
RUN_OBJECTIVE ?= weed
# generated fields, textures and initialisations stay in the checkout (git-ignored)
export UAVSIM_CACHE ?= $(CURDIR)/cache

.PHONY: setup run test bench clean-cache

setup: $(STAMP)

$(STAMP): pyproject.toml
	@missing=""; for p in $(APT_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  if command -v apt-get >/dev/null 2>&1; then \
	    SUDO=""; [ "$$(id -u)" = 0 ] || SUDO=sudo; \
	    echo "installing$$missing (Mesa EGL for PyBullet's EGL renderer)"; \
	    $$SUDO apt-get update -qq && $$SUDO apt-get install -y -qq $$missing || \
	      echo "warning: could not install$$missing; rendering falls back to TinyRenderer"; \
	  else echo "warning: no apt-get; without$$missing rendering falls back to TinyRenderer"; fi; \
	fi
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q "torch==2.13.0"
	$(PY) -m pip install -q -e ".[test]"
	touch $(STAMP)

run: setup
	$(PY) -m sim.run --strategy adaptive-field --gsd-levels $(RUN_LEVELS) --objective $(RUN_OBJECTIVE) --out $(RUN_OUT) --video $(RUN_OUT)/mission.mp4

test: setup
	$(PY) -m pytest

bench: setup
	$(PY) -m sim.bench

clean-cache:
	rm -rf cache
