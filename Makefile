# Two commands do all set-up on a fresh machine:  make demo  and  make test.
VENV ?= .venv
PY := $(VENV)/bin/python
export MUJOCO_GL ?= egl

.PHONY: demo test setup clean

$(VENV)/.installed: pyproject.toml scripts/setup.sh
	bash scripts/setup.sh $(VENV)
	touch $@

setup: $(VENV)/.installed

demo: setup
	$(PY) -m scripts.demo

test: setup
	$(PY) -m pytest -q -n auto --dist worksteal --durations=15

clean:
	rm -rf $(VENV) runs/demo
