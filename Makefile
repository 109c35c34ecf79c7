# Everything starts from a machine with python3, make and gcc. The FMU carries its own
# runtime (PyInstaller) and its C face is compiled with gcc; the frozen runtime is kept in
# ~/.cache/rodfmu/fmu-runtime/ between builds (a new one only when rodfmu's sources change).
PY      ?= python3
VENV    := .venv
PYBIN   := $(VENV)/bin/python
SUM     := $(shell cat pyproject.toml | cksum | cut -d' ' -f1)
STAMP   := $(VENV)/.installed-test-$(SUM)
DEMO_STAMP := $(VENV)/.installed-fmu-$(SUM)

.PHONY: demo test fmu cross-check bench clean

$(PYBIN):
	@echo "creating $(VENV) (a few seconds)"
	$(PY) -m venv $(VENV)
	$(PYBIN) -m pip install -q --upgrade pip

$(STAMP): pyproject.toml | $(PYBIN)
	@echo "installing rodfmu and its test extras into $(VENV) (about a minute the first time)"
	$(PYBIN) -m pip install -q -e '.[test]'
	rm -f $(VENV)/.installed-* && touch $@ $(DEMO_STAMP)

# the demo needs the FMU build and fmpy only (rodfmu[fmu]), not the test extras
$(DEMO_STAMP): pyproject.toml | $(PYBIN)
	@echo "installing rodfmu with its fmu extra into $(VENV) (about a minute the first time)"
	$(PYBIN) -m pip install -q -e '.[fmu]'
	rm -f $(VENV)/.installed-fmu-* && touch $@

FMU_BUILD := $(PYBIN) -m rodfmu.fmu.build -o build/RodFMU.fmu

demo: $(DEMO_STAMP)
	$(FMU_BUILD) --if-stale
	$(PYBIN) examples/fmu_flapping.py --out build/demo
	$(PYBIN) examples/demo.py -o build/demo

test: $(STAMP)
	$(PYBIN) -m pytest -q

# build/RodFMU.fmu: the C face (rodfmu/fmu/native), the frozen runtime and its kernels
fmu: $(DEMO_STAMP)
	$(FMU_BUILD)

# the FMI cross-check submission folder of the FMU's default experiment, checked with
# fmpy's validate_vendor_repo: build/cross-check/fmus/2.0/cs/linux64/rodfmu/<version>/RodFMU/
cross-check: $(DEMO_STAMP)
	$(FMU_BUILD) --if-stale
	$(PYBIN) -m rodfmu.fmu.crosscheck --fmu build/RodFMU.fmu --dest build/cross-check

bench: $(STAMP)
	$(PYBIN) benchmarks/bench_core.py

# only what the build made: build/ (the FMU, the demo's outputs), pytest's cache, the
# editable install's metadata and numba's compiled kernels (rodfmu.io.numba_cache_files: next
# to the sources and next to the FMU's unpacked copies in the cache folder); a user's results/
# and the base states in the cache folder are kept
clean:
	rm -rf build .pytest_cache rodfmu.egg-info
	find rodfmu -path '*/__pycache__/*' \( -name '*.nbi' -o -name '*.nbc' \) -delete
	if [ -x $(PYBIN) ]; then $(PYBIN) -c "from rodfmu.io import numba_cache_files; \
		[p.unlink(missing_ok=True) for p in numba_cache_files()]"; fi
