# Fresh machine (Python 3.11, x86_64): `make train` and `make test` set everything up on first use.
# torch/torchvision are pinned here (they come from this machine's local wheel cache);
# pyproject.toml keeps ranges so GPU users get their CUDA build.
VENV ?= .venv
PY := $(VENV)/bin/python
TORCH_PINS ?= torch==2.14.1 torchvision==0.29.1
PYTEST_ARGS ?=
#: the development selection: everything but the tests marked slow (CLI runs end to end, trainings)
FAST_MARKERS ?= not slow

.PHONY: setup train test test-fast bench clean-venv

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q $(TORCH_PINS)
	$(PY) -m pip install -q -e '.[dev,app]' 'playwright>=1.40' $(TORCH_PINS)   # app, playwright: moremouse-app and its browser test
	$(PY) -m pip install -q --no-deps -e plugins/moremouse-upstream   # lists the paper's upstream methods with their status
	touch $@

train: setup
	$(VENV)/bin/moremouse-train experiment=full

test: setup
	$(PY) -m pytest -q $(PYTEST_ARGS)

test-fast: setup
	$(PY) -m pytest -q -m "$(FAST_MARKERS)" $(PYTEST_ARGS)

bench: setup
	for b in benchmarks/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean-venv:
	rm -rf $(VENV)
