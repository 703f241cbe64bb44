# ddfho: `make setup` builds everything on a fresh Debian machine, `make test` runs the tests.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
# Shared libraries the bpy wheel loads (X11/GL stubs it links against even headless).
BPY_DEBS := libx11-6 libxrender1 libxfixes3 libxi6 libxkbcommon0 libsm6 libice6 libgl1 libxext6 libegl1

.PHONY: setup system-deps venv test test-slow test-all bench extension clean

setup: system-deps venv

system-deps:
	@missing=""; for p in $(BPY_DEBS); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages bpy needs:$$missing"; \
	  SUDO=""; [ "$$(id -u)" -ne 0 ] && SUDO=sudo; \
	  $$SUDO apt-get update -qq && $$SUDO apt-get install -y -qq --no-install-recommends $$missing; \
	fi

venv:
	@command -v $(PYTHON) >/dev/null || { echo "make setup: $(PYTHON) not found; bpy 5.0 needs Python 3.11 (set PYTHON=/path/to/python3.11)"; exit 1; }
	@[ -x $(PY) ] || $(PYTHON) -m venv $(VENV)
	$(PIP) install -q --upgrade pip
	$(PIP) install -q -c constraints.txt -e '.[test]'
	$(PY) -c "import ddfho, torch, bpy, trimesh, embreex; print('ddfho', ddfho.__version__, '| torch', torch.__version__, '| bpy', bpy.app.version_string)"
	@# Tell the Blender add-on where its worker interpreter is (~/.config/ddfho/worker.json).
	$(VENV)/bin/ddfho worker --register

test:
	@# the 15 slowest tests are listed at the end: the suite must stay well under 15 minutes on 2 cores
	$(VENV)/bin/pytest -q --durations=15

test-slow:
	$(VENV)/bin/pytest -q -m slow

test-all:
	$(VENV)/bin/pytest -q -m ''

bench:
	$(PY) bench/hand_fk.py
	$(PY) bench/ray_gt.py
	$(PY) bench/render.py --n 4
	$(PY) bench/synth.py --num 8

# The Blender extension zip, dist/ddfho-<version>.zip (see .ci/build_extension.py).
extension:
	@[ -x $(PY) ] || { echo "make extension: $(PY) not found; run 'make setup' first"; exit 1; }
	$(PY) .ci/build_extension.py

clean:
	rm -rf $(VENV) build dist core/*.egg-info .pytest_cache
