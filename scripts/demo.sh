#!/usr/bin/env bash
# The main job: simulate the PAM joint, record a PRBS experiment to a rosbag2, identify it (LS, GA,
# MGA), run the paper's scenarios with each control law, and write a report to demo_output/.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
trap pam_clean_shm EXIT
cd "$REPO_ROOT"
pam_demo --output "${PAM_DEMO_OUTPUT:-$REPO_ROOT/demo_output}" "$@"
