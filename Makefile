# Each target makes its own .venv if missing and installs what it needs into it.
# Only system python3 (with venv and pip) is assumed; `make test` also installs Mesa's EGL
# (apt-get, only when missing) for the offscreen viewer tests.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
PIP    := $(PY) -m pip --disable-pip-version-check -q
EGL_PACKAGES := libegl1 libegl-mesa0 libgl1-mesa-dri libgl1 libglx-mesa0

.PHONY: demo test bench bench-quick system-deps clean

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --upgrade pip setuptools

$(VENV)/.installed-%: pyproject.toml | $(PY)
	$(PIP) install -e ".[$*]"
	touch $@

# Mesa's EGL + llvmpipe lets ModernGL render offscreen with no display and no GPU.
system-deps:
	@if ldconfig -p | grep -q 'libEGL_mesa.so' && ldconfig -p | grep -q 'libGL.so.1'; then :; \
	elif command -v apt-get >/dev/null 2>&1 && [ "$$(id -u)" = 0 ]; then \
		echo "installing Mesa EGL: $(EGL_PACKAGES)"; \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $(EGL_PACKAGES); \
	else echo "Mesa EGL is missing: install $(EGL_PACKAGES) (as root)"; exit 1; fi

demo: $(VENV)/.installed-test,viewer,bench system-deps
	$(PY) -m viewer --demo

test: $(VENV)/.installed-test,viewer,bench,video system-deps
	@$(PY) -m pytest -q; rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "make test: pytest collected no tests"; exit 1; fi; exit $$rc

bench: $(VENV)/.installed-test,viewer,bench,peers system-deps
	$(PY) -m bench.run

bench-quick: $(VENV)/.installed-test,viewer,bench,peers system-deps
	$(PY) -m bench.run --quick

clean:
	rm -rf $(VENV) out .pytest_cache .benchmarks build *.egg-info
