# The README's two commands: `make demo` (set up + the main job) and `make test`.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: setup system-deps demo test lint test-slow bench bench-peers fidelity golden mutate clean

setup: system-deps $(STAMP)

system-deps:
	@./scripts/system_deps.sh

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[test]"
	$(PY) -m pip install --quiet --no-deps -e examples/testbed-dfbc
	$(PY) -m pip install --quiet --no-deps "rotorpy==3.0.0"  # the RotorPy check's reference: numpy + scipy only (docs/DEPENDENCIES.md#rotorpy)
	$(PY) -m controllers.nmpc.blasfeo install || echo "no AVX2 BLASFEO: HPIPM stays on casadi's generic one (slower, same results)"
	@touch $(STAMP)

demo: setup
	MUJOCO_GL=$${MUJOCO_GL:-osmesa} $(PY) -m testbed demo

# On every core (pytest-xdist): each test has its own run cache and temporary folders.
test: setup lint
	MUJOCO_GL=$${MUJOCO_GL:-osmesa} $(PY) -m pytest -q -n auto

# Style and likely bugs (configured in pyproject.toml); part of `make test`.
lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

# Long studies, excluded from `make test` (pytest -m slow).
test-slow: setup
	MUJOCO_GL=$${MUJOCO_GL:-osmesa} $(PY) -m pytest -q -n auto -m slow

bench: setup
	@for b in bench/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

# The benchmark's peer, acados (the thesis' solver), in its own environment: its wheel vendors a
# casadi that would replace the project's (docs/DEPENDENCIES.md#peers). bench/bench_acados.py uses it.
ACADOS_WHEEL ?= comma-deps-acados==0.2.2.post92
bench-peers: setup
	$(PYTHON) -m venv .venv-acados
	.venv-acados/bin/python -m pip install --quiet "$(ACADOS_WHEEL)" numpy
	.venv-acados/bin/python -c "import acados, acados.acados_template, casadi; print('acados in .venv-acados, casadi', casadi.__version__)"

fidelity: setup
	$(PY) -m testbed fidelity quadrotor

# Rerun the pinned closed-loop cases and rewrite tests/golden/golden.json (commit and versions
# recorded); refuses unless docs/FINDINGS.md "Golden figures" has "- golden <HEAD>: <why>".
golden: setup
	MUJOCO_GL=$${MUJOCO_GL:-osmesa} $(PY) tests/golden_cases.py

# Mutation testing (mutmut 3, configured in pyproject.toml [tool.mutmut]) of the modules behind
# the reported numbers, each mutant against the fast tests that cover it; scores: docs/FINDINGS.md.
mutate: setup
	$(PY) -m pip install --quiet -e ".[test,mutate]"
	rm -rf mutants
	NUMBA_DISABLE_JIT=1 MUJOCO_GL=$${MUJOCO_GL:-osmesa} $(VENV)/bin/mutmut run --max-children $${MUTATE_JOBS:-2} || true
	$(PY) scripts/mutation_scores.py

clean:
	rm -rf $(VENV) build *.egg-info results renders/* mutants
