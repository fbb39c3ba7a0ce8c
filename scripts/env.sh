# shellcheck shell=bash
# Sourced by scripts/test.sh and scripts/demo.sh: create or refresh .venv, install the project into
# it, and put every ROS 2 process started from here on loopback, in a domain of its own.
# Sets no shell options, so `source scripts/env.sh` is safe in an interactive shell; the scripts
# that source it run with `set -euo pipefail`.
REPO_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$REPO_ROOT/.venv"
PYTHON_BIN="${PYTHON:-python3}"

stamp_of_inputs() {
  cat "$REPO_ROOT/requirements.txt" "$REPO_ROOT/setup.py" "$REPO_ROOT/setup.cfg" | sha256sum | cut -d' ' -f1
}

if [ ! -x "$VENV/bin/python" ] || [ "$(cat "$VENV/.pam_stamp" 2>/dev/null)" != "$(stamp_of_inputs)" ]; then
  echo "[pam] setting up $VENV (ROS 2 Jazzy rclpy, messages, rosbags, numpy, scipy from PyPI) ..." >&2
  { "$PYTHON_BIN" -m venv "$VENV" &&
    "$VENV/bin/python" -m pip install --quiet --upgrade pip wheel setuptools >&2 &&
    "$VENV/bin/python" -m pip install --quiet -r "$REPO_ROOT/requirements.txt" >&2 &&
    "$VENV/bin/python" -m pip install --quiet --no-deps --no-build-isolation -e "$REPO_ROOT" >&2 &&
    stamp_of_inputs > "$VENV/.pam_stamp"; } || { echo "[pam] set-up of $VENV failed" >&2; return 1; }
  echo "[pam] environment ready" >&2
fi

export PATH="$VENV/bin:$PATH"
# DDS must never announce beyond loopback on these machines.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
# A domain of our own unless the caller chose one (0..101 are valid for Fast DDS).
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( ($$ % 90) + 10 ))}"
export ROS_LOG_DIR="${ROS_LOG_DIR:-$(mktemp -d -t pam_roslog.XXXXXX)}"
export PYTHONUNBUFFERED=1
# numpy's OpenBLAS threads busy-wait after each call: with the loop's small matrices they only
# take CPU from the other node processes on a small machine (bench_loop: core CPU > wall time).
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}"
export MPLBACKEND=Agg

# Fast DDS leaves shared-memory segments behind when a process is killed. `fastdds shm clean`
# (Fast DDS's own tool) removes only the zombie ones, those no live process holds, so it never
# pulls a segment from under a process of another session that is still running.
pam_clean_shm() {
  if [ -x "$VENV/bin/fastdds" ]; then
    timeout 60 "$VENV/bin/fastdds" shm clean >/dev/null 2>&1 || true
  fi
}
