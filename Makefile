# Santos Ergonomics: the two quick-start commands (README.md) and nothing hidden.
#   make demo   set up .venv from the pinned dependencies and run the main job (predict the 1 kg curl)
#   make test   set up .venv and run the whole test suite
PYTHON ?= python3
VENV   := .venv
STAMP  := $(VENV)/.installed

.PHONY: demo test clean

$(STAMP): pyproject.toml
	$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "Python 3.11 or newer is needed"'
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --disable-pip-version-check -e ".[test]"
	touch $(STAMP)

demo: $(STAMP)
	mkdir -p out
	$(VENV)/bin/python -m solver predict solver/examples/biceps_curl_1kg.json --quiet \
		-o out/biceps_curl_1kg.json --csv out/biceps_curl_1kg.csv
	@echo "result: out/biceps_curl_1kg.json and out/biceps_curl_1kg.csv"

test: $(STAMP)
	$(VENV)/bin/python -m pytest

clean:
	rm -rf $(VENV) *.egg-info .pytest_cache out
