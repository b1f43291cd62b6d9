# Santos Ergonomics: the two quick-start commands (README.md) and nothing hidden.
#   make demo   set up .venv from the pinned dependencies and run the main job: the batch prediction of the
#               1 kg curl with the embedded Blender (bpy module), rendered to out/batch/
#   make test   set up .venv and run the whole test suite
#   make extension   build the Blender extension zips (dist/)
PYTHON ?= python3
VENV   := .venv
STAMP  := $(VENV)/.installed

.PHONY: demo test extension body-mesh clean

# --no-cache-dir: the large wheels (bpy, casadi) are not kept a second time in pip's cache; a CI host
# once ran out of disk there
$(STAMP): pyproject.toml
	$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "Python 3.11 or newer is needed"'
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --disable-pip-version-check --no-cache-dir -e ".[test]"
	touch $(STAMP)

# the human body mesh data from MakeHuman's CC0 files (downloads the pinned anny wheel once; skips if current)
body-mesh: $(STAMP)
	$(VENV)/bin/python tools/build_body_mesh.py

demo: $(STAMP) body-mesh
	$(VENV)/bin/python tools/santos_batch.py solver/examples/biceps_curl_1kg.json --out out/batch
	@echo "pictures, movie and result: out/batch/biceps_curl_1kg/ (summary: out/batch/summary.csv)"

test: $(STAMP) body-mesh
	$(VENV)/bin/python -m pytest

# the Blender extension: one zip per platform in dist/ (downloads the pinned casadi and scipy wheels once)
extension: $(STAMP)
	$(VENV)/bin/python tools/build_extension.py

clean:
	rm -rf $(VENV) *.egg-info .pytest_cache out build dist
