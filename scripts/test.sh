#!/usr/bin/env bash
# Run the test suite: sets up .venv on first use, then pytest (slow tests excluded; pass -m slow
# or any pytest arguments to change that).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
trap pam_clean_shm EXIT
cd "$REPO_ROOT"
if [ "$#" -eq 0 ]; then set -- -m "not slow"; fi
python -m pytest -p no:cacheprovider -rsx "$@"
