# Two commands do all set-up on a fresh machine (see README):
#   make demo       the main job: uniform vs ZoomDet on synthetic drone
#                   data, one seed, about 12 minutes on 2 CPU cores
#   make test       the test suite
#   make benchmark  the comparison (3 seeds, 4 rows, about 75 minutes)
#   make gpu-check  on a machine with a GPU: the CUDA checks, 50 training
#                   iterations and Table 7's costs (a few minutes)
# Both install the environment on first use; later runs skip the install.
VENV  ?= .venv
PY    := $(VENV)/bin/python
STAMP := $(VENV)/.zoomdet_installed

.PHONY: all install demo benchmark test gpu-check clean-venv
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

# gpu-check needs a CUDA build of torch and mmcv, which `make install`
# (the CPU wheel) does not give: point PY at such an environment's python,
# e.g. make gpu-check PY=/opt/venv/bin/python
GPU_CHECK_OUT ?= outputs/gpu_check
gpu-check:
	$(PY) tools/gpu_check.py --device cuda --out $(GPU_CHECK_OUT)

clean-venv:
	rm -rf $(VENV)
