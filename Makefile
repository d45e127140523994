# Set-up and entry points. On a fresh Debian 12 machine (root):
#   make quickstart   # installs everything, then generates, converts, labels and evaluates a few Lift demos
#   make test         # installs everything, then runs the test suite
SHELL := /bin/bash
PYTHON ?= python3
UV := $(PYTHON) -m uv
PY312 ?= $(shell ls -d /root/.pyenv/versions/3.12*/bin/python3 2>/dev/null | tail -n 1)
UV_PYTHON := $(if $(PY312),--python $(PY312),--python 3.12)
RUN := $(UV) run --frozen --no-sync
QUICKSTART_DIR ?= runs/quickstart

# Debian packages: libusb for open3d; EGL/Mesa for MuJoCo's offscreen rendering on CPU;
# FFmpeg shared libraries so torchcodec can decode videos (LeRobot otherwise falls back to PyAV).
DEBIAN_PACKAGES := libusb-1.0-0 libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1 \
	libavcodec59 libavformat59 libavutil57 libswscale6 libswresample4 libavdevice59 libavfilter8

.PHONY: setup system-deps venv quickstart test benchmarks clean

setup: system-deps venv

system-deps:
	@if dpkg -s $(DEBIAN_PACKAGES) >/dev/null 2>&1; then echo "system packages present"; else \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $(DEBIAN_PACKAGES); fi

venv:
	@$(UV) --version >/dev/null 2>&1 || $(PYTHON) -m pip install -q uv
	$(UV) sync --frozen $(UV_PYTHON)

quickstart: setup
	$(RUN) lerobot-precise-labels generate --task=lift --robot=iiwa --episodes=2 --seed=0 \
		--output=$(QUICKSTART_DIR)/lift_iiwa.hdf5 --workers=2 --resume=true
	$(RUN) lerobot-precise-labels generate --task=lift --robot=panda --episodes=2 --seed=0 \
		--output=$(QUICKSTART_DIR)/lift_panda.hdf5 --workers=2 --resume=true
	$(RUN) lerobot-precise-labels summarise --input=$(QUICKSTART_DIR)/lift_iiwa.hdf5 \
		--snapshot=$(QUICKSTART_DIR)/lift_iiwa_rig.png
	$(RUN) lerobot-precise-labels summarise --input=$(QUICKSTART_DIR)/lift_panda.hdf5 \
		--snapshot=$(QUICKSTART_DIR)/lift_panda_rig.png
	rm -rf $(QUICKSTART_DIR)/lift_hd $(QUICKSTART_DIR)/lift_td
	$(RUN) lerobot-precise-labels convert --input=$(QUICKSTART_DIR)/lift_iiwa.hdf5 \
		--output_root=$(QUICKSTART_DIR)/lift_hd --repo_id=local/lift_hd --role=hd --workers=2 --resume=true
	$(RUN) lerobot-precise-labels convert --input=$(QUICKSTART_DIR)/lift_panda.hdf5 \
		--output_root=$(QUICKSTART_DIR)/lift_td --repo_id=local/lift_td --role=td --workers=2 --resume=true
	rm -rf $(QUICKSTART_DIR)/lift_hd_labelled
	$(RUN) lerobot-precise-labels label --input_root=$(QUICKSTART_DIR)/lift_hd \
		--output_root=$(QUICKSTART_DIR)/lift_hd_labelled --workers=2
	$(RUN) lerobot-precise-labels eval-labels --root=$(QUICKSTART_DIR)/lift_hd_labelled

test: setup
	$(RUN) pytest -q

benchmarks: setup
	$(RUN) python benchmarks/generate.py
	$(RUN) python benchmarks/demo_success.py --attempts=20
	$(RUN) python benchmarks/rig_visibility.py
	$(RUN) python benchmarks/convert.py
	$(RUN) python benchmarks/labeling.py

clean:
	rm -rf runs .pytest_cache
