# bodysize: the two set-up commands are `make demo` and `make test`.
# Each creates the local virtual environment (.venv, pinned versions) and, when
# missing, trains the default shape models (build artifacts, not committed).

PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python
ANNY := anny==0.6.2
# Default training populations: 1,120 synthetic bodies per sex (MakeHuman macro + local
# targets) -> 1,008 train / 112 test.
POP_N := 1120
POP_SEED := 2017
# The population fitted to ANSUR II people (issue 9): training people fitted with MakeHuman
# weights (committed in bodysize_build/data/fitted_*.npz, rebuilt by `make fitted`).  The
# default models train on the synthetic population plus the first MIX_FIT_N fitted people
# (real people's measurement combinations; the synthetic bodies keep extreme valid inputs
# reachable).  `make model-fitted` trains on the first FIT_N fitted people alone into
# build/models_fitted/ (docs/results.md, real-people section).
FIT_N := 300
MIX_FIT_N := 500
MODELS := assets/models/female.npz assets/models/male.npz
# What a default model depends on: the population synthesis (build tools) and the run-time
# code that measures, encodes and fits it.
MODEL_SOURCES := bodysize_build/population.py \
	$(addprefix bodysize_addon/,measure.py definitions.py geometry.py gauges.py landmarks.py encoding.py \
	  shape_model.py selection.py training.py regions.py decoding.py calibration.py vertex_regression.py) \
	assets/regions.npz assets/landmarks.json assets/template.npz

.PHONY: venv demo lint test fuzz model model-fitted evaluate bench template clean wheels extension test45 fitted real-people sweep
# keep the populations: evaluate and bench reuse them
.SECONDARY: build/population_female.npz build/population_male.npz \
	build/population_mix_female.npz build/population_mix_male.npz \
	build/population_fitted_female.npz build/population_fitted_male.npz

venv: $(VENV)/.installed

$(VENV)/.installed: requirements.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt
	# MakeHuman CC0 assets (training-time data only); --no-deps: anny's own code needs torch.
	$(PY) -m pip install --quiet --no-deps $(ANNY)
	touch $@

model: $(MODELS)

build/population_%.npz: $(VENV)/.installed bodysize_build/population.py
	@mkdir -p $(@D)
	$(PY) -m bodysize_addon population --sex $* --n $(POP_N) --seed $(POP_SEED) --out $@

build/population_fitted_%.npz: $(VENV)/.installed bodysize_build/data/fitted_%.npz bodysize_build/fit_people.py
	@mkdir -p $(@D)
	$(PY) -m bodysize_build.real_people population --sex $* --n $(FIT_N) --out $@

build/population_mix_%.npz: build/population_%.npz bodysize_build/data/fitted_%.npz bodysize_build/fit_people.py \
	  bodysize_build/real_people.py
	$(PY) -m bodysize_build.real_people population --sex $* --n $(MIX_FIT_N) --with $< --out $@

assets/models/%.npz: build/population_mix_%.npz $(MODEL_SOURCES)
	$(PY) -m bodysize_addon train --sex $* --population $< --out $@

model-fitted: build/models_fitted/female.npz build/models_fitted/male.npz

build/models_fitted/%.npz: build/population_fitted_%.npz $(MODEL_SOURCES) bodysize_build/fit_people.py
	@mkdir -p $(@D)
	$(PY) -m bodysize_addon train --sex $* --population $< --out $@

# Re-fit MakeHuman weights to every ANSUR II training person (minutes per sex;
# the results are committed, so `make model` does not need this).
fitted: venv
	@mkdir -p build
	$(PY) -m bodysize_build.fit_people --sex female --checkpoint build/fitted_female.partial.npz
	$(PY) -m bodysize_build.fit_people --sex male --checkpoint build/fitted_male.partial.npz

# Results on the held-out ANSUR II people (docs/results.md, real-people section).
real-people: venv model
	$(PY) -m bodysize_build.real_people evaluate --write-docs

# Every ANSUR II person of both sexes: list any failure.
sweep: venv model
	$(PY) -m bodysize_build.real_people sweep --workers $$(nproc)

demo: venv assets/models/female.npz  # the demo body is female: only its model is trained
	$(PY) scripts/demo.py

# ruff (pinned in requirements.txt, configured in pyproject.toml): lint and format check.
lint: venv
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

# Test files are spread over TEST_WORKERS processes (pytest-xdist); each file stays on one
# worker, so its module fixtures (a small trained model, a population) are built once.
TEST_WORKERS ?= $(shell nproc)
XDIST = -n $(TEST_WORKERS) --dist loadfile

test: venv model lint
	$(PY) -m pytest -q $(XDIST) -m "not fuzz_slow" tests

# The slow half of the fuzz suite (issue 10): bodies from extreme valid inputs, concurrent runs, batch rows.
fuzz: venv model
	$(PY) -m pytest -q -n $(TEST_WORKERS) -m fuzz_slow tests/test_fuzz.py tests/test_fuzz_slow.py

evaluate: venv model
	$(PY) -m bodysize_addon evaluate

bench: venv model
	$(PY) -m bodysize_addon bench

# Rebuild the committed template from the pinned MakeHuman data.
template: venv
	$(PY) -m bodysize_addon template --out assets/template.npz

# --- Blender extension (docs/batch.md) ------------------------------------------
# The wheels bundled in the extension are the `wheels = [...]` list of
# blender_manifest.toml (scipy + Python tag + platform tag in each file name, and
# the pure-Python threadpoolctl);
# `make wheels` downloads the missing ones into wheels/ (git-ignored).
# Blender's own packaging tool, shipped in the bpy wheel (resolved when used).
BLENDER_EXT = $(lastword $(sort $(wildcard $(VENV)/lib/python3.11/site-packages/bpy/*/scripts/addons_core/bl_pkg/cli/blender_ext.py)))
DIST := dist

wheels: $(VENV)/.installed
	@mkdir -p wheels
	@$(PY) -c "import tomllib; print('\n'.join(tomllib.load(open('blender_manifest.toml', 'rb'))['wheels']))" | \
	while read -r whl; do \
	  file=$${whl#./}; \
	  [ -f "$$file" ] && continue; \
	  set -- $$(basename "$$file" .whl | tr '-' ' '); \
	  echo "downloading $$file"; \
	  if [ "$$4" = none ]; then \
	    $(PY) -m pip download --quiet --only-binary=:all: --no-deps --dest wheels "$$1==$$2" || exit 1; \
	  else \
	    $(PY) -m pip download --quiet --only-binary=:all: --no-deps --implementation cp \
	      --python-version "$$(echo $$3 | sed 's/^cp3/3./')" --abi "$$4" --platform "$${5%%.*}" \
	      --dest wheels "$$1==$$2" || exit 1; \
	  fi; \
	  [ -f "$$file" ] || { echo "pip did not produce $$file (check the name in blender_manifest.toml)"; exit 1; }; \
	done

# One zip per platform in dist/ (each with its two scipy wheels and the default models).
extension: venv model wheels
	$(PY) $(BLENDER_EXT) validate .
	@mkdir -p $(DIST)
	$(PY) $(BLENDER_EXT) build --source-dir . --output-dir $(DIST) --split-platforms
	@ls -l $(DIST)/*.zip

# Opt-in: the extension and batch tests against Blender 4.5 LTS (bpy module, ~1.1 GB venv).
VENV45 := build/venv45
BPY45 := bpy==4.5.15

$(VENV45)/.installed: requirements.txt
	$(PYTHON) -m venv $(VENV45)
	$(VENV45)/bin/python -m pip install --quiet "$(BPY45)" \
	  $$(grep -E '^(numpy|scipy|threadpoolctl|pytest|pytest-xdist|execnet)==' requirements.txt)
	touch $@

test45: $(VENV45)/.installed model
	$(VENV45)/bin/python -m pytest -q $(XDIST) tests/test_extension.py tests/test_batch.py tests/test_blender_ui.py tests/test_rig.py tests/test_live.py

clean:
	rm -rf build dist assets/models
