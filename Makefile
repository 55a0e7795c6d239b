# One command each, from a fresh clone: `make demo`, `make test`.
# The virtual environment lives in .venv/ (git-ignored); it is rebuilt when the requirements,
# the constraints or the packaging change.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
DEPS := $(VENV)/.deps-installed
STAMP := $(VENV)/.installed
SOURCES := $(wildcard rms_rate_governor/*.py rms_rate_governor/*/*.py config/*.yaml urdf/*.urdf security/*.xml launch/*.py test/bags/*/* test/bags/*/*/*)
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST

.PHONY: venv demo test bench soak lint clean mutation

venv: $(STAMP)

$(DEPS): requirements.txt constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements.txt -c constraints.txt
	touch $(DEPS)

# The package itself is installed (not editable) so that .venv/bin/ has its executables and
# .venv/share/rms_rate_governor/ its data, as a pip user gets them; any source change reinstalls.
$(STAMP): $(DEPS) setup.py setup.cfg package.xml $(SOURCES)
	$(PY) -m pip install --quiet --disable-pip-version-check --no-build-isolation --no-deps \
		--force-reinstall .
	rm -rf build *.egg-info
	# compile the numba kernels into the installed package's cache (-P: not the source tree),
	# which the executables use, and at once, on the other core, into the source tree's, which
	# the tests' own imports use (pytest puts the checkout first on sys.path)
	$(PY) -P -m rms_rate_governor.core.warm & installed=$$!; \
		$(PY) -m rms_rate_governor.core.warm; tree=$$?; \
		wait $$installed && test $$tree -eq 0
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/rms_governor_demo

test: $(STAMP)
	$(PY) -m pytest -q test

# Benchmarks: minutes of machine time; prints tables and writes bench/results.json.
bench: $(STAMP)
	$(PY) bench/run_all.py --out bench/results.json

# The governor for 20 minutes at 100 Hz with faults injected; writes bench/soak/soak.{json,png}.
soak: $(STAMP)
	$(PY) bench/soak.py --minutes 20 --out bench/soak

# The mutation run of the law (docs/testing.md): cosmic-ray, pinned, in a venv of its own (its
# dependencies are no business of the package's); an hour or more; writes bench/mutation.json.
MUTVENV := .venv-mutation
$(MUTVENV)/.installed: bench/mutation-requirements.txt
	$(PYTHON) -m venv $(MUTVENV)
	$(MUTVENV)/bin/pip install --quiet --disable-pip-version-check -r bench/mutation-requirements.txt
	touch $@

mutation: $(STAMP) $(MUTVENV)/.installed
	rm -f $(MUTVENV)/session.sqlite
	$(MUTVENV)/bin/python bench/mutation.py --python $(PY) --session $(MUTVENV)/session.sqlite

lint: $(STAMP)
	$(VENV)/bin/lint-imports
	$(VENV)/bin/ament_flake8 rms_rate_governor test launch bench setup.py
	$(VENV)/bin/ament_pep257 rms_rate_governor test launch bench

clean:
	rm -rf $(VENV) $(MUTVENV) build install log demo_output *.egg-info
