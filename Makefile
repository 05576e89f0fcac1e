# The two commands of the README: `make demo` (main job on sample_data/) and `make test`.
# Both run the set-up first; it is skipped while environment.txt and pyproject.toml are unchanged.
# `make test-fast` runs the unit tests only (no browser, wheel, docs or whole-pipeline tests).
# `make docs` builds the documentation site (mkdocs.yml) into site/, failing on any warning.
PYTHON ?= python3
STAMP := .setup.stamp
export VTK_DEFAULT_OPENGL_WINDOW := vtkEGLRenderWindow
export PYVISTA_OFF_SCREEN := true
export MPLBACKEND := Agg

.PHONY: setup demo test test-fast bench docs lint clean

$(STAMP): environment.txt pyproject.toml scripts/setup.sh
	PYTHON=$(PYTHON) bash scripts/setup.sh
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	bash scripts/demo.sh

test: $(STAMP)
	$(PYTHON) -m pytest

test-fast: $(STAMP)
	$(PYTHON) -m pytest -m "not slow"

bench: $(STAMP)
	$(PYTHON) benchmarks/run_all.py

docs: $(STAMP)
	$(PYTHON) -m mkdocs build --strict

lint: $(STAMP)
	PYTHON=$(PYTHON) bash scripts/lint.sh

clean:
	rm -rf demo_output site $(STAMP)
