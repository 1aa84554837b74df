# The README's two commands: `make demo` and `make test`.
PY      ?= python3
VENV    ?= .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
TORCH   ?= torch==2.13.0
DEMO_OUT ?= runs/demo
DEMO_COUNT ?= 2

.PHONY: install demo test clean-venv

$(VPY):
	$(PY) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip

# torch first, as the CPU build pip finds on this machine, so no CUDA build is pulled in.
$(STAMP): $(VPY) pyproject.toml
	$(VPY) -c "import torch" 2>/dev/null || $(VPY) -m pip install -q $(TORCH)
	$(VPY) -m pip install -q -e ".[test]"
	$(VPY) -m synth.setup_env
	touch $(STAMP)

install: $(STAMP)

demo: install
	$(VENV)/bin/synth generate --objects builtin --count $(DEMO_COUNT) --out $(DEMO_OUT) --resume
	@echo "Results are in $(DEMO_OUT) (report: $(DEMO_OUT)/report.html)"

test: install
	$(VPY) -m pytest -q tests

clean-venv:
	rm -rf $(VENV)
