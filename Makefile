# Everything starts from a machine with python3, make and gcc. The FMU carries its own
# runtime (PyInstaller) and its C face is compiled with gcc; the frozen runtime is kept in
# build/fmu-runtime/ between builds (a new one only when rodfmu's sources change).
PY      ?= python3
VENV    := .venv
PYBIN   := $(VENV)/bin/python
STAMP   := $(VENV)/.installed-$(shell cat pyproject.toml | cksum | cut -d' ' -f1)

.PHONY: demo test fmu cross-check bench clean

$(PYBIN):
	$(PY) -m venv $(VENV)
	$(PYBIN) -m pip install -q --upgrade pip

$(STAMP): pyproject.toml | $(PYBIN)
	$(PYBIN) -m pip install -q -e '.[test]'
	rm -f $(VENV)/.installed-* && touch $@

FMU_BUILD := $(PYBIN) -m rodfmu.fmu.build -o build/RodFMU.fmu

demo: $(STAMP)
	$(FMU_BUILD) --if-stale
	$(PYBIN) examples/fmu_flapping.py
	$(PYBIN) examples/demo.py

test: $(STAMP)
	$(PYBIN) -m pytest -q

# build/RodFMU.fmu: the C face (rodfmu/fmu/native), the frozen runtime and its kernels
fmu: $(STAMP)
	$(FMU_BUILD)

# the FMI cross-check submission folder of the FMU's default experiment, checked with
# fmpy's validate_vendor_repo: build/cross-check/fmus/2.0/cs/linux64/rodfmu/<version>/RodFMU/
cross-check: $(STAMP)
	$(FMU_BUILD) --if-stale
	$(PYBIN) -m rodfmu.fmu.crosscheck --fmu build/RodFMU.fmu --dest build/cross-check

bench: $(STAMP)
	$(PYBIN) benchmarks/bench_core.py

# also numba's compiled kernels (rodfmu.io.numba_cache_files: next to the sources and next to
# the FMU's unpacked copies in the cache folder); base states in the cache folder are kept
clean:
	rm -rf build results .pytest_cache
	find rodfmu -path '*/__pycache__/*' \( -name '*.nbi' -o -name '*.nbc' \) -delete
	if [ -x $(PYBIN) ]; then $(PYBIN) -c "from rodfmu.io import numba_cache_files; \
		[p.unlink(missing_ok=True) for p in numba_cache_files()]"; fi
