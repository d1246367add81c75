#!/usr/bin/env bash
# Accelerator check (issue 14), under 5 minutes on a GPU: rollout throughput at B = 1024, 16 384
# and 65 536 (set-steps per second, and the ratio to the 2-thread numba batch measured on the
# CPU in the same run), a sweep and a short tune, on JAX's default device. Run it on a machine
# with a GPU and a CUDA jaxlib (pip install -U "jax[cuda12]"):
#
#     bench/device_check.sh [--json device_check.json]
#     bench/device_check.sh --quick        # small sizes: checks on a CPU that it runs
#
# Prints the figures; --json FILE also writes them. Exit status: the script's, or 124 when it
# ran past its time limit (FPIC_DEVICE_CHECK_TIMEOUT seconds, default 300).
set -euo pipefail
cd "$(dirname "$0")/.."
if [ -z "${VIRTUAL_ENV:-}" ] && [ -f .venv/bin/activate ]; then
  # shellcheck disable=SC1091
  . .venv/bin/activate
fi
export NUMBA_NUM_THREADS="${NUMBA_NUM_THREADS:-2}"   # the CPU peer: numba on 2 threads
exec timeout "${FPIC_DEVICE_CHECK_TIMEOUT:-300}" python bench/device_check.py "$@"
