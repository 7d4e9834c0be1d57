#!/usr/bin/env bash
# One short GPU check (issue #5): the test suite on the GPU, then the benchmark for
# B in {100, 1000, 10000} episodes and W in {1, 64} simulations per tree (POMCP and RAGE,
# Maintenance, 1024 sims), printing all figures. Needs a CUDA jax already installed (e.g. carried wheels: see the device tool's
# README); it installs nothing from the network.
#   bash scripts/gpu_check.sh [OUT_DIR]
set -uo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-${OUT:-/tmp/gpu_check}}"
mkdir -p "$OUT"
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
python3 -c "import jax; print('jax', jax.__version__, jax.devices())" | tee "$OUT/devices.txt"
python3 -m pytest -q -x -p no:cacheprovider tests/search/test_search.py tests/search/test_relevance.py \
  tests/search/test_parallel_sims.py \
  2>&1 | tee "$OUT/tests.txt" | tail -n 5
for B in 100 1000 10000; do
  for W in 1 64; do
    for P in pomcp rage; do
      python3 -m airec_jax.cli bench --domain maintenance --planner "$P" --sims 1024 \
        --parallel-sims "$W" --episodes "$B" --json "$OUT/bench-$P-B$B-W$W.json" \
        | grep -E '"(sims_per_second|episodes_per_second|compile_seconds|peak_memory_mb|lanes_per_device)"' \
        | sed "s/^/$P B=$B W=$W /"
    done
  done
done
