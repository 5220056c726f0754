#!/usr/bin/env bash
# Issue 33's GPU figures, one benchmark after another, each one's log in OUTDIR (most important first, so a lease
# cut short still brings the K(p) and search rows):
#   1. search_speed.py --paper: K(p) evaluations/s at batch 1 / 64 / 512 with its stage limits, the pipelined
#      scorer's chunks, compiled DINO and bf16 against float32, whole searches (greedy_ucb, GP on CPU and CUDA)
#   2. search_speed.py --bo-only: the BO loop alone, GP on CUDA and on the host CPU, seeds 0-4
#   3. a 200-view 512^2 scan of test-1, then splat_speed.py --steps 30000 on it (time, PSNR, rasteriser limit)
#
#   bash benchmarks/gpu_speed.sh OUTDIR            # PYTHON (default python3) runs the benchmarks
# On this workplace's GPU machine: through scripts/gpu.sh bench (README, "One GPU machine").
set -uo pipefail
cd "$(dirname "$0")/.."
out=${1:?usage: benchmarks/gpu_speed.sh OUTDIR}
py=${PYTHON:-python3}
mkdir -p "$out"
scan=$(mktemp -d "${TMPDIR:-/tmp}/mobipi_gpu_speed_scan.XXXXXX")
trap 'rm -rf "$scan"' EXIT
step() {  # name, command...: the command's output to OUTDIR/name.log and its exit status in the summary
  local name=$1; shift
  local t=$SECONDS
  "$@" > "$out/$name.log" 2>&1
  echo "$name: exit $? in $((SECONDS - t)) s" | tee -a "$out/summary.txt"
}
"$py" -c "import torch; print('torch', torch.__version__, 'cuda', torch.cuda.is_available(), \
torch.cuda.get_device_name(0) if torch.cuda.is_available() else '')" > "$out/machine.txt" 2>&1
step search_speed "$py" benchmarks/search_speed.py --paper --acquisitions greedy_ucb --gp-devices cpu cuda
step bo_only "$py" benchmarks/search_speed.py --bo-only --bo-devices cuda cpu --bo-seeds 0 1 2 3 4 \
  --acquisitions greedy_ucb
step scan512 "$py" -m mobipi_pipeline.cli scan --scene test-1 --views 200 --size 512 --out "$scan/test-1"
step splat_speed "$py" benchmarks/splat_speed.py --scan "$scan/test-1" --steps 30000 --out "$out/splat_speed.json"
