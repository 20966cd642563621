# Everything a fresh machine needs (Python, pip, gcc) is installed from here.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
OUT ?= out/demo
# The matrices here are at most ~20 x 20: BLAS threads only add overhead (13 ms instead of 20 us per
# expm when the other core is busy), and pytest -n 2 already uses both cores.
export OPENBLAS_NUM_THREADS ?= 1
export OMP_NUM_THREADS ?= 1

.PHONY: demo test test-slow lint bench docs readme-figures clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/flexsym demo --out $(OUT)

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/pytest -n 2 -q

test-slow: $(STAMP)
	$(BIN)/pytest -q -m slow

lint: $(STAMP)
	$(BIN)/ruff check .

# The manual (Sphinx, docs/conf.py): out/docs/index.html. Warnings are errors; --keep-going lists them all.
docs: $(STAMP)
	$(BIN)/python -m sphinx -W --keep-going -q -b html docs out/docs

bench: $(STAMP)
	for b in benchmarks/*.py; do $(BIN)/python $$b || exit 1; done

# Every figure the README shows, from the commands the README names.
FIG := benchmarks/results
readme-figures: $(STAMP)
	mkdir -p $(FIG) out
	$(BIN)/flexsym plan --preset dma-identified --degree 19 --plot $(FIG)/plan.png
	$(BIN)/flexsym figures --preset dma-identified --degree 19 --torque-max 1.2 --out $(FIG)/paper
	$(BIN)/flexsym experiment sweep --preset dma --f0 1 --f1 120 --duration 30 --amplitude 0.15 --out out/sweep.csv
	$(BIN)/flexsym identify out/sweep.csv --modes 3 --plot $(FIG)/fig3_identification.png
	$(BIN)/python tests/foreign_arm.py out/arm.csv sweep
	$(BIN)/flexsym identify out/arm.csv --output tip_acc --modes 3 --plot $(FIG)/identify_own_arm.png
	$(BIN)/python tests/foreign_arm.py out/arm_periodic.csv multisine
	$(BIN)/flexsym identify out/arm_periodic.csv --output tip_acc --modes 3 --plot $(FIG)/identify_own_arm_periodic.png
	$(BIN)/flexsym arm show --preset dma > out/dma.toml
	$(BIN)/flexsym simulate --arm out/dma.toml --controller ff+fc --from 90 --angle 180 --time 2.5 \
	    --effect position_dependent_friction:a=0.5,phase=1.57 --out out/rec1.csv
	$(BIN)/flexsym simulate --arm out/dma.toml --controller ff+fc --from 270 --angle -120 --time 2 --seed 1 \
	    --effect position_dependent_friction:a=0.5,phase=1.57 --out out/rec2.csv
	$(BIN)/flexsym diagnose out/rec1.csv out/rec2.csv --arm out/dma.toml --out out/augmented.toml \
	    --report out/report.md --plot $(FIG)/diagnose
	$(BIN)/flexsym robustness --preset dma --angle 180 --time 2.2 --planners polynomial,zvd --freq 0.8:1.2:41 \
	    --payload 0:0.09:21 --plot $(FIG)/robustness_map.png --out out/robustness_map.nc

clean:
	rm -rf $(VENV) out .pytest_cache
