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
	@# a sequence whose grasp fails is recorded in the manifest; the demo still reports what it made
	$(VENV)/bin/synth generate --objects builtin --count $(DEMO_COUNT) --out $(DEMO_OUT) --resume \
	  || echo "some sequences failed: see $(DEMO_OUT)/manifest.jsonl and $(DEMO_OUT)/errors/"
	$(VENV)/bin/synth eval $(DEMO_OUT) --quiet
	$(VENV)/bin/synth report $(DEMO_OUT) --quiet
	@echo "Results are in $(DEMO_OUT): sequences/<id>/ (motion.npz, scene.usdc, rgb/, videos/), report.html"

test: install
	$(VPY) -m pytest -q tests

clean-venv:
	rm -rf $(VENV)
