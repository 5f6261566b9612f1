# Every target creates its own virtual environment on a fresh clone.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
THREADS ?= 2

.PHONY: venv demo test bench clean

$(BIN)/redsdf: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	# the CPU wheel first; otherwise pip resolves torch to a multi-GB CUDA build
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $@

venv: $(BIN)/redsdf

## demo: generate data for the builtin table, train a field, evaluate it and plot a slice
demo: venv
	mkdir -p demo_out
	$(BIN)/redsdf generate builtin:table -o demo_out/table.h5
	$(BIN)/redsdf train demo_out/table.h5 -o demo_out/table_field.pt --max-minutes 10
	$(BIN)/redsdf eval demo_out/table_field.pt --mesh builtin:table --plot demo_out/table_slice.png --slice-at 0.325

## test: the default test suite (slow tests excluded)
test: venv
	$(BIN)/python -m pytest -q

clean:
	rm -rf $(VENV) demo_out
