# Two commands do everything on a fresh machine:  make run   and   make test
# Each target creates .venv and installs the pinned requirements when they are missing.
PY      ?= python3
VENV    := .venv
PYTHON  := $(VENV)/bin/python
STAMP   := $(VENV)/.installed-requirements
FRONTEND := fmu_common/fmu_frontend.c fmu_common/fmu_fastpath.h fmu_common/fmu_frontend.py
# what every FMU ships under its own name (the slave base, what the models share)
SHARED  := $(wildcard fmu_common/*.py)
PYTEST_ARGS ?=

.PHONY: all venv fmus test test-fast run readme bench sweep clean

all: fmus

$(STAMP): requirements.txt pyproject.toml
	@test -x $(PYTHON) || $(PY) -m venv $(VENV)
	$(PYTHON) -m pip install --disable-pip-version-check -q -r requirements.txt
	$(PYTHON) -m pip install --disable-pip-version-check -q --no-deps -e .
	@touch $(STAMP)

venv: $(STAMP)

fmus/HumanMotion.fmu: $(STAMP) tools/build_fmus.py $(FRONTEND) $(SHARED) $(wildcard human_fmu/*.py)
	$(PYTHON) tools/build_fmus.py HumanMotion

fmus/ExoPlant.fmu: $(STAMP) tools/build_fmus.py $(FRONTEND) $(SHARED) $(wildcard plant_fmu/*.py plant_fmu/*.c)
	$(PYTHON) tools/build_fmus.py ExoPlant

fmus/FuzzyPDController.fmu: $(STAMP) tools/build_fmus.py $(FRONTEND) $(SHARED) $(wildcard controller_fmu/*.py controller_fmu/*.c controller_fmu/*.toml)
	$(PYTHON) tools/build_fmus.py FuzzyPDController

fmus/SafetySupervisor.fmu: $(STAMP) tools/build_fmus.py $(FRONTEND) $(SHARED) $(wildcard supervisor_fmu/*.py supervisor_fmu/*.c)
	$(PYTHON) tools/build_fmus.py SafetySupervisor

fmus/UdpBridge.fmu: $(STAMP) tools/build_fmus.py $(FRONTEND) $(SHARED) $(wildcard hil/bridge_fmu/*.py)
	$(PYTHON) tools/build_fmus.py UdpBridge

fmus/VoltageReplay.fmu: $(STAMP) tools/build_fmus.py $(FRONTEND) $(SHARED) $(wildcard hil/replay_fmu/*.py)
	$(PYTHON) tools/build_fmus.py VoltageReplay

cosim/core/libexoexchange.so: $(STAMP) cosim/core/exchange.c cosim/core/exchange.py
	$(PYTHON) -m cosim.core.exchange build --force

fmus/ExoSystem.ssp: fmus/HumanMotion.fmu fmus/ExoPlant.fmu fmus/FuzzyPDController.fmu \
                   fmus/SafetySupervisor.fmu cosim/core/ssp.py cosim/exo/system.py
	$(PYTHON) -m cosim.exo.system build

FMUS := fmus/HumanMotion.fmu fmus/ExoPlant.fmu fmus/FuzzyPDController.fmu \
        fmus/SafetySupervisor.fmu fmus/UdpBridge.fmu fmus/VoltageReplay.fmu fmus/ExoSystem.ssp \
        cosim/core/libexoexchange.so

fmus: $(FMUS)

test: fmus
	$(PYTHON) -m pytest $(PYTEST_ARGS) tests

# the pure and in-process tiers only (no built FMU driven, nothing slow): seconds, for editing
test-fast: fmus
	$(PYTHON) -m pytest -m "not fmu and not slow" $(PYTEST_ARGS) tests

run: fmus
	$(PYTHON) tools/run_main.py

# README.md's computed blocks (paper verdicts, short fault campaign) from what make run wrote
readme: venv
	$(PYTHON) tools/update_readme.py

bench: fmus
	$(PYTHON) benchmarks/run_all.py

sweep: fmus
	$(PYTHON) cosim/sweep.py robustness --out out/sweeps/robustness

clean:
	rm -rf fmus/*.fmu fmus/*.ssp plant_fmu/libexoplant_core.so supervisor_fmu/libsafetysupervisor_core.so \
	       controller_fmu/libfuzzypd_core.so cosim/core/libexoexchange.so out \
	       .pytest_cache
