# sensorless: the two set-up commands are `make run` and `make test`; everything else is
# reachable from them. Python comes from .venv, created on first use.
PY      ?= python3
VENV    := .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
TARGET  ?= host
PRECISION ?= double
SCENARIO ?= paper
# ROBOT: one robot of codegen/robots (or a robot file); empty means every bundled robot.
ROBOT   ?=
ROBOT_ARGS := $(if $(ROBOT),--robot $(ROBOT),)
# ENGINE: the plant FMU's physics, native (the generated model, planar arms) or mujoco (any robot).
ENGINE  ?= native

.PHONY: all run test codegen generate controller fmu fmus bench sanitize valgrind test-embedded lint clean check-generated gallery

all: codegen fmu

$(STAMP): pyproject.toml
	test -x $(VPY) || $(PY) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q -e '.[test,lint]'
	touch $(STAMP)

venv: $(STAMP)

generate: $(STAMP)
	$(VPY) -m codegen.generate $(ROBOT_ARGS)

controller: generate
	$(VPY) -m codegen.build $(ROBOT_ARGS)

# `make codegen` regenerates generated/ and builds the controller for TARGET.
codegen: controller
ifneq ($(TARGET),host)
	$(VPY) -m codegen.cross --target $(TARGET) --precision $(PRECISION) $(ROBOT_ARGS)
endif

check-generated: $(STAMP)
	$(VPY) -m codegen.generate --check

fmu: generate
	$(VPY) -m cosim.plant.build $(ROBOT_ARGS) --engine $(ENGINE)

# Both engines' plant FMUs of every robot: what the tests and the benchmark co-simulate.
fmus: generate
	$(VPY) -m cosim.plant.build $(ROBOT_ARGS) --engine native
	$(VPY) -m cosim.plant.build $(ROBOT_ARGS) --engine mujoco

run: codegen fmu
	$(VENV)/bin/cosim run $(SCENARIO)

test: codegen fmus
	$(VPY) -m pytest

bench: codegen fmus
	$(VENV)/bin/cosim bench

# ASan/UBSan builds of the controller library and the plant FMUs (MuJoCo's: our code instrumented,
# libmujoco as shipped), then the C-facing tests
# against them (SENSORLESS_SANITIZE=1 makes them the default paths): the library and FMU
# tests, the fuzzers, the C closed loop with LeakSanitizer, and the paper run through the
# Python master. Python gets the ASan runtime preloaded (libstdc++ too, for C++ exceptions
# of casadi) and PYTHONMALLOC=malloc so ctypes buffers are checked too; leaks are checked
# in the C closed loop, not in the interpreter (whose own would drown them).
SANITIZE_TESTS := tests/test_controller_library.py tests/test_plant_fmu.py tests/test_fuzz_controller.py \
                  tests/test_fuzz_fmu.py tests/test_memcheck.py tests/test_controller_recovery.py \
                  tests/test_plant_fmu_instances.py tests/test_mujoco_fmu.py
SANITIZE_ENV = SENSORLESS_SANITIZE=1 PYTHONMALLOC=malloc ASAN_OPTIONS=detect_leaks=0 \
               UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
               LD_PRELOAD="$$($(CC) -print-file-name=libasan.so) $$($(CC) -print-file-name=libstdc++.so)"
sanitize: generate
	$(VPY) -m codegen.build --sanitize
	$(VPY) -m cosim.plant.build --sanitize
	$(VPY) -m cosim.plant.build --sanitize --engine mujoco --robot arm2r --robot panda
	$(SANITIZE_ENV) $(VPY) -m pytest -p no:cacheprovider $(SANITIZE_TESTS)
	rm -rf build/sanitize/paper-run
	$(SANITIZE_ENV) $(VENV)/bin/cosim run paper --plant build/sanitize/fmus/arm2r_plant.fmu --out build/sanitize/paper-run

# valgrind memcheck on the paper's 40 s closed loop in C (tests/c/closed_loop.c): zero errors, zero leaks.
valgrind: codegen fmu
	SENSORLESS_VALGRIND=1 $(VPY) -m pytest -p no:cacheprovider tests/test_memcheck.py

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
	rm -rf runs/gallery-campaign
	$(VENV)/bin/cosim campaign cosim/campaigns/example.toml --workers 2 --out runs/gallery-campaign
	cp runs/gallery-campaign/roc.png runs/gallery-campaign/cross.png cosim/gallery/

clean:
	rm -rf build
