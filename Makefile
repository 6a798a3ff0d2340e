# One-command set-up: every target creates the venv if missing and installs pinned versions.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

# DDS discovery never leaves this machine; each invocation gets a domain of its own.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
# ... and the nodes' transports too: the package's loopback-only Fast DDS profile (the
# users' default is `system`: README, "DDS: one host or several").
export TVSL_DDS_PROFILE ?= loopback
export ROS_DOMAIN_ID ?= $(shell echo $$(( ($$$$ % 90) + 5 )))
export PYTHONPATH := $(CURDIR)$(if $(PYTHONPATH),:$(PYTHONPATH))
export MPLBACKEND := Agg
# Byte code is cached in the venv, not beside the sources: the tree stays clean, and a node
# process the suite starts does not compile the package again. An environment's
# PYTHONDONTWRITEBYTECODE (this machine's shells set it) would keep the standard library and
# the package out of that cache (pip compiles only what it installs): a node's imports then
# took 1.5-1.8 s instead of 0.55-0.75 s here, for each of the suite's few hundred starts.
export PYTHONPYCACHEPREFIX := $(CURDIR)/$(VENV)/pycache
unexport PYTHONDONTWRITEBYTECODE

.PHONY: all venv demo test bench soak clean FORCE

all: test

venv: $(STAMP)

# The package itself goes into the venv too (editable: .venv/bin/arm_sim, itae_report, ... run
# this checkout's code from any directory; README "Without a ROS install"). PYTHONPATH above
# names the same directory, so the two never disagree; a venv copied from another checkout
# (the stamp holds the checkout it was installed for) is re-pointed here.
ifneq ($(shell cat $(STAMP) 2>/dev/null),$(CURDIR))
$(STAMP): FORCE
endif
FORCE:

$(STAMP): requirements.txt constraints.txt setup.py setup.cfg
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --disable-pip-version-check -q -r requirements.txt -c constraints.txt
	$(PY) -m pip install --disable-pip-version-check -q --no-deps --no-build-isolation \
		--use-pep517 -e .
	echo $(CURDIR) > $@

# Paper 000's example through the three real nodes (lockstep), once with law (5) as printed and
# once with the discrete-time TVSL, then the in-process table of both.
demo: $(STAMP)
	$(PY) -m tvsl_control.cli.tvsl_demo paper000 --output out/demo/tvsl --overwrite
	$(PY) -m tvsl_control.cli.tvsl_demo paper000 --law tvsl_discrete --output out/demo/tvsl_discrete --overwrite
	$(PY) -m tvsl_control.cli.reproduce paper000

# Two groups (test/conftest.py): the tests that reach no DDS domain on both cores (pytest-xdist,
# each module on one worker), then the DDS tests one at a time, so no real-time test shares the
# machine with a neighbour. Both run whether or not the first fails; `pytest test` runs all.
test: $(STAMP)
	@rc=0; \
	$(PY) -m pytest -q --durations=10 --group inproc -n 2 --dist loadgroup test || rc=$$?; \
	$(PY) -m pytest -q --durations=25 --group dds test || rc=$$?; \
	exit $$rc

bench: $(STAMP)
	$(PY) -m benchmarks.run

# 10 minutes of simulated time through the three nodes (lockstep, paper 000 with a new target
# every 5 s), memory and sockets of every node watched; not part of `make test` (README RELIABILITY).
soak: $(STAMP)
	$(PY) -m tools.soak --duration 600 --retarget 5 --output out/soak --overwrite \
		--json out/soak.json --max-growth 8

clean:
	rm -rf build install log out .pytest_cache
