# delta: build the Python 3.12 environment, run the suite, run the demo.
#   make venv   -- .venv/ with the pinned lock and the six packages (editable)
#   make test   -- lint, type-check, full test suite
#   make demo   -- the main job (see README)
SHELL := /bin/bash
.DEFAULT_GOAL := help

VENV     := .venv
VPY      := $(VENV)/bin/python
STAMP    := $(VENV)/.delta-installed
PKGS     := delta_description delta_kinematics delta_sim delta_control delta_bringup_scripts
PKG_META := $(foreach p,$(PKGS),$(p)/setup.py $(p)/setup.cfg $(p)/package.xml)
# One place for the ROS environment of every process: delta_bringup_scripts/ros_env.py
RUN      := $(VPY) -m delta_bringup_scripts.ros_env exec --

# A Python 3.12 interpreter: $PYTHON312, else the first that really runs 3.12 of: pyenv's
# installed versions (the python3.12 shim is not on pyenv's global path here), python3.12 on PATH.
PY312_CANDIDATES = $$(ls -d $${PYENV_ROOT:-$$HOME/.pyenv}/versions/3.12.*/bin/python3.12 2>/dev/null | sort -V -r) \
	$$(command -v python3.12 2>/dev/null)
PYTHON312 ?= $(shell for p in $(PY312_CANDIDATES); do \
	"$$p" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 12))' >/dev/null 2>&1 && { echo "$$p"; break; }; done)

.PHONY: help venv test lint typecheck pytest js demo lock clean
help:
	@echo "make venv | make test | make demo | make lint | make typecheck | make lock | make clean"

venv: $(STAMP)

$(STAMP): requirements.lock $(PKG_META)
	@if [ -z "$(PYTHON312)" ] || ! "$(PYTHON312)" -c 'import sys; assert sys.version_info[:2] == (3, 12)' 2>/dev/null; then \
	  echo "error: no Python 3.12 interpreter found (the ROS 2 Jazzy wheels are cp312 only)." >&2; \
	  echo "  Install one, e.g. 'pyenv install 3.12' (it is then found under \$$PYENV_ROOT/versions/3.12.*)," >&2; \
	  echo "  or point to it explicitly: make venv PYTHON312=/path/to/python3.12" >&2; \
	  exit 1; fi
	@test -x $(VPY) || { echo "creating $(VENV) with $(PYTHON312)"; "$(PYTHON312)" -m venv $(VENV); }
	$(VPY) -m pip install --disable-pip-version-check -q -r requirements.lock
	$(VPY) -m pip install --disable-pip-version-check -q --no-deps --no-build-isolation \
	  --config-settings editable_mode=compat \
	  $(foreach p,$(PKGS),-e ./$(p))
	@touch $(STAMP)
	@echo "$(VENV) is ready"

lint: $(STAMP)
	$(VENV)/bin/ruff check .

typecheck: $(STAMP)
	$(VENV)/bin/mypy

pytest: $(STAMP) js
	$(RUN) $(VENV)/bin/pytest

# The Foxglove client of the view tests (tests/js, pinned by its package-lock.json), when node is here.
js:
	@if command -v npm >/dev/null 2>&1; then cd tests/js && npm ci --no-audit --no-fund --loglevel=error; \
	else echo "node/npm not found: the Foxglove client tests will be skipped"; fi

test: lint typecheck pytest

demo: $(STAMP)
	$(RUN) $(VENV)/bin/delta demo

lock: $(STAMP)
	mkdir -p build
	$(VPY) -m pip install -q --dry-run --ignore-installed --report build/pip-report.json -r requirements.in
	$(VPY) -c "import json; r = json.load(open('build/pip-report.json')); \
	  print('# Full pinned lock of requirements.in (pip\'s resolution; regenerate with make lock).'); \
	  print('\n'.join(sorted(i['metadata']['name'] + '==' + i['metadata']['version'] for i in r['install'])))" \
	  > requirements.lock

clean:
	rm -rf $(VENV) build .mypy_cache .ruff_cache .pytest_cache
