# Set-up and the two everyday commands.  Everything lives in .venv at the repository root.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed

.PHONY: demo test bench clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test]'
	touch $(STAMP)

# Fit the bundled example: a synthetic 11-column row, written to out/.
demo: $(STAMP)
	$(BIN)/genfit sample stdlib:column_row --set count=11 --set first=-12.5,-7.5 --set last=12.5,-7.5 \
	    --set radius=0.4 --set base=0 --set height=8 -n 200000 --noise 0.01 --outliers 0.2 --seed 1 \
	    -o examples/column_row/row.ply
	$(BIN)/genfit fit stdlib:column_row examples/column_row/row.ply -o out --set base=0 --set height=8 --seed 0

test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadfile  # two workers, a test file each: 12 -> 7.5 min on 2 cores

bench: $(STAMP)
	$(BIN)/pip install -q -e '.[bench]' || for peer in open3d cgal pyransac3d; do \
	    $(BIN)/pip install -q $$peer || echo "peer $$peer not installed: its rows are skipped"; done
	$(BIN)/python benchmarks/run_all.py

clean:
	rm -rf $(VENV) out
