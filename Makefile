# Two commands do all set-up on a fresh machine (see README):
#   make demo       the main job: uniform vs ZoomDet on synthetic drone
#                   data, one seed, about 12 minutes on 2 CPU cores
#   make test       the test suite
#   make benchmark  the comparison (3 seeds, 4 rows, about 75 minutes)
# Both install the environment on first use; later runs skip the install.
VENV  ?= .venv
PY    := $(VENV)/bin/python
STAMP := $(VENV)/.zoomdet_installed

.PHONY: all install demo benchmark test clean-venv
all: demo

$(STAMP): setup.py requirements/build.txt requirements/mmcv.txt \
          requirements/runtime.txt requirements/tests.txt \
          requirements/sahi.txt requirements/yolo.txt tools/install_env.sh
	bash tools/install_env.sh $(VENV)
	touch $@

install: $(STAMP)

demo: $(STAMP)
	$(PY) tools/demo.py

benchmark: $(STAMP)
	$(PY) tools/synthetic_benchmark.py

test: $(STAMP)
	$(PY) -m pytest tests -q

clean-venv:
	rm -rf $(VENV)
