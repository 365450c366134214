# Two set-up commands on a fresh machine:  `make demo` (the main job)  and  `make test`.
# Each creates the virtual environment and installs everything it needs the first time.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
OUT ?= out/demo

$(STAMP): pyproject.toml
	@command -v $(PY) >/dev/null || { echo "need $(PY)"; exit 1; }
	@# Offscreen GL for rendering (EGL/Mesa); installed only when missing.
	@if ! ldconfig -p | grep -q libEGL_mesa; then \
	  (apt-get update -qq && apt-get install -y -qq libegl1 libegl-mesa0 libgl1-mesa-dri libgles2) >/dev/null; fi
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	@# The CPU wheel of torch, pinned (never a CUDA build).
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

TERRAINS := flat,slope:deg=10.2,rough,rough_slope,steps,discrete
demo: $(STAMP)
	$(BIN)/birodiff model-check
	$(BIN)/birodiff eval --controller diffusion --controller rl --controller mpc --controller bc \
	  --terrains $(TERRAINS) --speeds 0.3,1.0 --episodes 2 --duration 10 --out $(OUT)
	$(BIN)/birodiff eval --controller diffusion --terrains $(TERRAINS) --speeds 1.0 --episodes 1 \
	  --duration 10 --video gif --out $(OUT)/gifs

test: $(STAMP)
	$(BIN)/ruff check . && $(BIN)/ruff format --check .
	$(BIN)/pytest

.PHONY: install demo test
