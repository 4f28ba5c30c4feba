# The two commands a new user types: `make demo` and `make test`.
# Both build the virtual environment from nothing on first use.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test clean

$(STAMP): setup.py
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip
	$(BIN)/pip install -e '.[test,plot]'
	touch $(STAMP)

# The node, headless, on the demo scene: bodies spawned through its ~/spawn topic, recorded to
# out/demo.mcap, rendered to out/demo.png and out/demo.gif (GPU if present, else a ~1 min CPU run).
demo: $(STAMP)
	$(BIN)/python -m hetfluid_ros.ros.demo --out out

test: $(STAMP)
	$(BIN)/python -m pytest -q

clean:
	rm -rf $(VENV) out
