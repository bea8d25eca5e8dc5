# Two commands: `make demo` runs the main job on the built-in example, `make test` runs the tests.
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test bench clean

$(STAMP): pyproject.toml
	@test -x $(PY) || "$$(.ci/find-python)" -m venv $(VENV)
	$(PY) -m pip install -q --no-compile -e '.[test]'
	$(PY) -m compileall -q -j 0 $(VENV)/lib src >/dev/null  # bytecode on every core (pip compiles on one: 28 s of 41)
	@touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/bwuq demo --out demo-output

test: $(STAMP)
	$(PY) -m pytest -q -n 2 --dist loadfile  # two processes (the 2-core CI machine), a test file each

bench: $(STAMP)
	$(PY) -m benchmarks.run

clean:
	rm -rf $(VENV) demo-output
