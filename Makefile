# Set-up and entry points. On a fresh Debian 12 machine (root):
#   make quickstart   # installs everything, then runs the chain on a few Lift demos: generate, convert,
#                     # label, mix, a short CPU training, two Panda rollouts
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

.PHONY: setup system-deps venv quickstart quickstart-steps test test-fast lint benchmarks clean

setup: system-deps venv

system-deps:
	@if dpkg -s $(DEBIAN_PACKAGES) >/dev/null 2>&1; then echo "system packages present"; else \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $(DEBIAN_PACKAGES); fi

# Bytecode compiled at install: where PYTHONDONTWRITEBYTECODE is set (as on this project's
# machines) Python never caches it, and every command would compile torch, LeRobot and Open3D
# from source at each start (an import of the three: 17 s of CPU without, 10.6 s with).
venv:
	@$(UV) --version >/dev/null 2>&1 || $(PYTHON) -m pip install -q uv
	$(UV) sync --frozen --compile-bytecode $(UV_PYTHON)
	@$(RUN) python -m compileall -q lerobot_precise_labels benchmarks >/dev/null

quickstart: setup
	@start=$$(date +%s); \
	$(MAKE) --no-print-directory quickstart-steps && \
	echo "quickstart finished in $$(( $$(date +%s) - start )) s"

# The whole chain on a tiny Lift default: 2 demos per arm -> datasets -> labels (accuracy
# table) -> a 2 TD + 2 HD mix -> a short CPU training -> two Panda rollouts.
quickstart-steps:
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
	rm -rf $(QUICKSTART_DIR)/mix_lift_2td_2hd
	$(RUN) lerobot-precise-labels mix --td_root=$(QUICKSTART_DIR)/lift_td --td_episodes=2 \
		--hd_root=$(QUICKSTART_DIR)/lift_hd_labelled --hd_episodes=2 --seed=0 \
		--output_root=$(QUICKSTART_DIR)/mix_lift_2td_2hd --repo_id=local/lift_2td_2hd
	rm -rf $(QUICKSTART_DIR)/train $(QUICKSTART_DIR)/eval
	$(RUN) lerobot-train --config_path=recipes/smoke/lift_smoke.yaml \
		--dataset.root=$(QUICKSTART_DIR)/mix_lift_2td_2hd --output_dir=$(QUICKSTART_DIR)/train \
		--steps=20 --save_freq=20 --env_eval_freq=20
	$(RUN) lerobot-eval --policy.path=$(QUICKSTART_DIR)/train/checkpoints/last/pretrained_model \
		--env.type=robosuite_precise --env.task=lift --env.robot=panda \
		--env.episode_length=60 --eval.n_episodes=2 --eval.batch_size=2 --policy.device=cpu \
		--eval.use_async_envs=false --output_dir=$(QUICKSTART_DIR)/eval
	@echo ""
	@echo "Everything is under $(QUICKSTART_DIR)/:"
	@echo "  lift_{iiwa,panda}.hdf5, lift_*_rig.png     scripted demonstrations (HD on iiwa, TD on Panda), one frame per camera"
	@echo "  lift_hd, lift_td                           LeRobot datasets with calibrated RGB-D (docs/dataset.md)"
	@echo "  lift_hd_labelled, lift_hd_labelled_eval/   estimated labels and their error plots / overlays"
	@echo "  mix_lift_2td_2hd                           the training mix (policy streams only)"
	@echo "  train/checkpoints/last/pretrained_model    the smoke policy (20 CPU steps: it is not expected to succeed)"
	@echo "  eval/eval_info.json, eval/videos/          two Panda rollouts"
	@echo "Next: real experiments with recipes/ (recipes/README.md), or the CPU experiment"
	@echo "  uv run python benchmarks/executability.py  can the Panda execute HD labels? (no policy; docs/actions.md)"
	@echo "  uv run python benchmarks/policy_lowdim.py --task=lift   TD vs HD policies on the Panda (docs/actions.md)"

test: setup
	$(RUN) ruff check .
	$(RUN) pytest -q

# the unit tests only (no simulated scene, no command in a new process, no training): a developer's check in minutes
test-fast: venv
	$(RUN) ruff check .
	$(RUN) pytest -q -m unit

lint: venv
	$(RUN) ruff check .

benchmarks: setup
	$(RUN) python benchmarks/generate.py
	$(RUN) python benchmarks/demo_success.py --attempts=20
	$(RUN) python benchmarks/rig_visibility.py
	$(RUN) python benchmarks/convert.py
	$(RUN) python benchmarks/labeling.py
	$(RUN) python benchmarks/sharded.py

clean:
	rm -rf runs .pytest_cache
