# Everything starts from a machine with only python3 and make.
PY      ?= python3
VENV    := .venv
PYBIN   := $(VENV)/bin/python
STAMP   := $(VENV)/.installed-$(shell cat pyproject.toml | cksum | cut -d' ' -f1)

.PHONY: demo test fmu bench clean

$(PYBIN):
	$(PY) -m venv $(VENV)
	$(PYBIN) -m pip install -q --upgrade pip

$(STAMP): pyproject.toml | $(PYBIN)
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

bench: $(STAMP)
	$(PYBIN) benchmarks/bench_core.py

clean:
	rm -rf build results .pytest_cache
