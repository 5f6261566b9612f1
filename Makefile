# Every target creates its own virtual environment on a fresh clone.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
THREADS ?= 2
BENCH_OUT ?= bench_out

.PHONY: venv demo test lint bench clean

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

## bench: the quick benchmarks into $(BENCH_OUT)/, never benchmarks/results (about 11 min on 2 cores, THREADS=1)
bench: venv
	mkdir -p $(BENCH_OUT)
	$(BIN)/python -m benchmarks.kinematics --quick --threads $(THREADS) --output $(BENCH_OUT)/kinematics.json
	$(BIN)/python -m benchmarks.atacom --quick --threads $(THREADS) --output $(BENCH_OUT)/atacom.json
	$(BIN)/python -m benchmarks.collision_coverage --threads $(THREADS) --output $(BENCH_OUT)/collision_coverage.json
	$(BIN)/python -m benchmarks.safety_random --steps 2000 --threads $(THREADS) --output $(BENCH_OUT)/safety_random.json
	$(BIN)/python -m benchmarks.atacom_overhead --steps 300 --threads $(THREADS) --output $(BENCH_OUT)/atacom_overhead.json
	$(BIN)/python -m benchmarks.shield_cost --steps 300 --threads $(THREADS) --output $(BENCH_OUT)/shield_cost.json
	$(BIN)/redsdf bench extrapolation --quick --threads $(THREADS) --output-dir $(BENCH_OUT)
	$(BIN)/redsdf bench safe-rl --task navigation,table --algo sac,atacom-sac --seeds 1 --quick --fields analytic \
		--threads $(THREADS) --output-dir $(BENCH_OUT)

## lint: ruff (pycodestyle, pyflakes, import order; line length 120, see pyproject.toml)
lint: venv
	$(BIN)/ruff check .

## test: the default test suite (slow tests excluded), one worker per core, each test on one torch thread
test: venv
	$(BIN)/python -m pytest -q -n auto

clean:
	rm -rf $(VENV) demo_out $(BENCH_OUT)
