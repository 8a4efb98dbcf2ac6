# sensorless: the two set-up commands are `make run` and `make test`; everything else is
# reachable from them. Python comes from .venv, created on first use.
PY      ?= python3
VENV    := .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
TARGET  ?= host
PRECISION ?= double
SCENARIO ?= paper

.PHONY: all run test codegen generate controller fmu bench sanitize test-embedded lint clean check-generated gallery

all: codegen fmu

$(STAMP): pyproject.toml
	test -x $(VPY) || $(PY) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q -e '.[test,lint]'
	touch $(STAMP)

venv: $(STAMP)

generate: $(STAMP)
	$(VPY) -m codegen.generate

controller: generate
	$(VPY) -m codegen.build

# `make codegen` regenerates generated/ and builds the controller for TARGET.
codegen: controller
ifneq ($(TARGET),host)
	$(VPY) -m codegen.cross --target $(TARGET) --precision $(PRECISION)
endif

check-generated: $(STAMP)
	$(VPY) -m codegen.generate --check

fmu: generate
	$(VPY) -m cosim.plant.build

run: codegen fmu
	$(VENV)/bin/cosim run $(SCENARIO)

test: codegen fmu
	$(VPY) -m pytest

bench: codegen fmu
	$(VENV)/bin/cosim bench

sanitize: generate
	$(VPY) -m codegen.build --sanitize
	$(VPY) -m cosim.plant.build --sanitize

test-embedded: controller fmu
	$(VPY) -m pytest -m embedded

lint: $(STAMP)
	$(VENV)/bin/ruff check symbolic codegen cosim tests

# The README's pictures, from a fresh paper run.
gallery: codegen fmu
	rm -rf runs/gallery
	$(VENV)/bin/cosim run paper --out runs/gallery
	mkdir -p cosim/gallery
	cp runs/gallery/figures/fig2_stroboscopic.png runs/gallery/figures/fig3_residuals.png \
	   runs/gallery/figures/fig5_force_norm.png runs/gallery/figures/fig6_s.png \
	   runs/gallery/figures/fig8_contact_angle.png cosim/gallery/
	$(VENV)/bin/cosim analyze paper --out runs/gallery-analysis
	cp runs/gallery-analysis/residual_bode.png runs/gallery-analysis/sweep_K.png cosim/gallery/

clean:
	rm -rf build
