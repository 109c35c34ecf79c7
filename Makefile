# Everything starts from a machine with python3, make and gcc. The FMU's FMI face is C,
# compiled against the venv's Python: it needs that Python's headers and shared library
# (Debian/Ubuntu: sudo apt-get install gcc python3-dev, which brings both); where one is
# missing, fmu_build/build.py stops and says what to install.
PY      ?= python3
VENV    := .venv
PYBIN   := $(VENV)/bin/python
STAMP   := $(VENV)/.installed-$(shell cat pyproject.toml | cksum | cut -d' ' -f1)

.PHONY: demo test fmu cross-check bench clean

$(PYBIN):
	@echo "creating $(VENV) (a few seconds)"
	$(PY) -m venv $(VENV)
	$(PYBIN) -m pip install -q --upgrade pip

$(STAMP): pyproject.toml | $(PYBIN)
	@echo "installing rodfmu and its test extras into $(VENV) (about a minute the first time)"
	$(PYBIN) -m pip install -q -e '.[test]'
	rm -f $(VENV)/.installed-* && touch $@

demo: $(STAMP)
	$(PYBIN) fmu_build/build.py --if-stale --warm
	$(PYBIN) examples/fmu_flapping.py
	$(PYBIN) examples/demo.py

test: $(STAMP)
	$(PYBIN) -m pytest -q

# the FMU's FMI face is C (fmu_build/native), compiled here with gcc for the venv's Python;
# --warm runs the new FMU once so numba compiles its kernels now, not in a user's first run
fmu: $(STAMP)
	$(PYBIN) fmu_build/build.py --dest build/RodFMU.fmu --warm

# the FMI cross-check submission folder of the FMU's default experiment, checked with
# fmpy's validate_vendor_repo: build/cross-check/fmus/2.0/cs/linux64/rodfmu/<version>/RodFMU/
cross-check: $(STAMP)
	$(PYBIN) fmu_build/build.py --dest build/RodFMU.fmu --if-stale --warm
	$(PYBIN) fmu_build/cross_check.py --fmu build/RodFMU.fmu --dest build/cross-check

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
