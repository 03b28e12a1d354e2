# ninebyte — two commands set everything up: `make demo` and `make test`.
# Each target installs what it needs; a second run reuses what is there.

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
# mediapipe's pin lives in requirements.lock, on its "# no-deps:" line (see $(STAMP) for why).
MEDIAPIPE := $(shell sed -n 's/^\# no-deps: //p' requirements.lock)
# The venv is rebuilt when the lock changes (the stamp's name carries the lock's hash).
LOCK_HASH := $(shell sha256sum requirements.lock | cut -c1-12)
STAMP  := $(VENV)/.installed-$(LOCK_HASH)
# The browser viewer's npm packages (three.js, nats.ws; the glTF validator for the tests), from their lockfile.
WEB    := synthesizer/web
WEB_STAMP := $(WEB)/node_modules/.installed-$(shell sha256sum $(WEB)/package-lock.json | cut -c1-12)
DEBS   := libegl1 libgl1 libgles2 libgl1-mesa-dri chromium nats-server

.PHONY: setup system-deps venv runtime-venv assets web-deps test demo live bench experiments reliability clean

setup: system-deps venv assets web-deps

# Debian packages for headless GL (EGL on Mesa llvmpipe), mediapipe (GLES), browser tests and the
# NATS broker the broker tests start on loopback ports (nats-server 2.9: it has a WebSocket listener).
system-deps:
	@missing=""; for p in $(DEBS); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ]; then echo "installing Debian packages:$$missing"; \
	    apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q $$missing; \
	  else echo "missing Debian packages:$$missing (run as root, or: sudo apt-get install$$missing)"; fi; \
	fi

venv: $(STAMP)

$(STAMP): requirements.lock
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements.lock
	@# mediapipe declares the non-headless opencv-contrib-python; two OpenCV builds in one
	@# environment overwrite each other's cv2/, so mediapipe goes in without its requirements
	@# (requirements.lock carries the rest of them).
	$(PY) -m pip install -q --no-deps $(MEDIAPIPE)
	$(PY) -m pip install -q --no-deps -e .
	rm -f $(VENV)/.installed-*
	touch $@

# The Docker image: pyproject's runtime dependencies only, at the lock's versions, and mediapipe as above.
runtime-venv:
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -c requirements.lock -e .
	$(PY) -m pip install -q --no-deps $(MEDIAPIPE)

# npm ci checks every package against the lockfile's sha512 integrity; no npm: the viewer is left out, said once.
web-deps:
	@if command -v npm >/dev/null 2>&1; then $(MAKE) --no-print-directory $(WEB_STAMP); \
	else echo "npm not found: serve --web and its browser tests need node and npm (apt-get install nodejs npm)"; fi

$(WEB_STAMP): $(WEB)/package-lock.json
	cd $(WEB) && npm ci --ignore-scripts --no-audit --no-fund --loglevel=error
	touch $@

assets: venv
	$(PY) -m lab.assets fetch

test: setup
	$(PY) -m pytest -q

demo: setup
	$(PY) -m lab.demo --out out

live: setup
	$(PY) -m lab.demo --out out --source /dev/video0

bench: setup
	$(PY) -m lab.bench.model
	$(PY) -m lab.bench.analyzer
	$(PY) -m lab.bench.landmarker
	$(PY) -m lab.bench.measure
	$(PY) -m lab.bench.synthesizer
	$(PY) -m lab.bench.web_viewers --tabs 8
	$(PY) -m lab.bench.broker

experiments: setup
	$(PY) -m lab.evaluation --out out/experiments

# issue 12: fuzzing, a hostile flood, slow clients, hard stops, bad inputs (about ten minutes)
reliability: setup
	$(PY) -m lab.evaluation.reliability --out out/reliability

clean:
	rm -rf out .pytest_cache .cache
