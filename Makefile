# make test: the .venv (made once, again when pyproject.toml changes), the project with its test
# extras, ruff, mypy and pytest.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export RERUN_ANALYTICS := false
export MPLBACKEND := Agg

.PHONY: test demo lint typecheck bench clean reference docs guest

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,ros]'
	$(BIN)/rerun analytics disable >/dev/null 2>&1 || true
	touch $(STAMP)

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck: $(STAMP)
	$(BIN)/mypy

test: lint typecheck
	$(BIN)/python -m pip check
	# Two workers: half the suite waits on real-time runs and processes, not on a core.
	$(BIN)/python -m pytest -q -n 2 --dist worksteal --durations=15; status=$$?; \
	if [ $$status -eq 5 ]; then echo "pytest collected no tests: failing"; exit 1; fi; \
	exit $$status

# The stack on the Linux kernel's SocketCAN, in a guest booted under QEMU (tests/guest/run.sh:
# it installs what it needs; the guest's files go to runs/guest/).
guest: $(STAMP)
	bash tests/guest/run.sh

# The HIL run of the paper's Simulation 1 with the paper's noise (lockstep, virtual bus).
demo: $(STAMP)
	$(BIN)/mecanum-hil run config/circle.yaml --out runs/demo --operator-port 0
	@echo "open runs/demo/figure.png; trace.csv, summary.json and can.log are beside it"

bench: $(STAMP)
	$(BIN)/mecanum-hil bench

# Regenerate the scenario and sweep file references (docs/scenario-reference.md) from the schemas.
reference: $(STAMP)
	$(BIN)/python docs/reference.py

# Regenerate the measured tables of README.md and docs/*.md, and docs/figures/, from the code and
# the shipped scenarios (docs/generate.py --list names the blocks; the campaigns take minutes).
docs: $(STAMP)
	$(BIN)/python docs/generate.py

clean:
	rm -rf $(VENV) runs .pytest_cache .mypy_cache .ruff_cache
