#!/usr/bin/env bash
# `mobipi run` on a bare GPU machine without network (this workplace's GPU image: Python 3.12, PyTorch, CUDA).
#   scripts/gpu.sh bundle                  # here, after setup.sh: .gpu/ (git-ignored) with what the image lacks
#   scripts/gpu.sh start [mobipi run args] # there (carrying .gpu/wheels .gpu/site.tgz .gpu/gl): install, start
#                                          # `mobipi run` in the background, then wait as below
#   scripts/gpu.sh wait [seconds]          # there (carrying .gpu/dino): progress; results in $OUT
#   scripts/gpu.sh stage DIR...            # here: DIRs into .gpu/inputs/ (without their .hdf5 demo files)
#   scripts/gpu.sh bench ['COMMAND']       # there: as start, but COMMAND (a benchmark, run by bash in a copy of the
#                                          # repo) instead of mobipi run; without COMMAND, install only. It writes
#                                          # under $RESULTS (copied back to $OUT/results) and reads $INPUTS
# .gpu/dino (the DINO weights, 43 MB) travels with the second call: one call carries at most 64 MiB.
# .gpu/inputs/ (git-ignored, made here) is merged into $INPUTS by every call that carries it: a call's sync
# removes what the calls before it carried, so inputs over 64 MiB travel in parts, one call each.
set -euo pipefail
cd "$(dirname "$0")/.."
B=$PWD/.gpu
W=/tmp/mobipi_gpu            # the install, the run's Dagster home, lake and log (outside the synced tree)
OUT=${OUT:-$W/out}; mkdir -p "$OUT"
cmd=${1:-}; shift || true

bundle() {
  rm -rf "$B.tmp" && mkdir -p "$B.tmp/wheels" "$B.tmp/gl"
  # what mobipi imports on the GPU that the image lacks (its torch, numpy, CUDA libraries and the rest stay)
  python3 -m pip download -q --only-binary=:all: --python-version 3.12 --implementation cp \
    --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_24_x86_64 \
    --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 -d "$B.tmp/wheels" \
    dagster==1.13.27 mlflow-skinny==3.18.0 sqlalchemy==2.1.10 alembic==1.20.1 mujoco==3.3.7 gsplat==1.5.3 \
    diffusers==0.43.0 fast-simplification==0.2.0 glfw==2.11.1 PyOpenGL==4.0.0 termcolor cma==4.5.0 pytest==9.2.0 2>&1 \
    | grep -v "^WARNING: Location" || true
  local have="absl-py annotated-doc anyio certifi charset-normalizer click cloudpickle cuda-bindings cuda-pathfinder
    etils filelock fsspec grpcio h11 hf-xet huggingface-hub idna jaxtyping jinja2 markdown-it-py markupsafe mdurl
    mpmath networkx ninja numpy pillow pygments pyyaml regex requests rich safetensors six sympy tabulate
    torch tqdm triton typing-extensions urllib3 wadler-lindig zipp"
  for f in "$B.tmp"/wheels/*.whl; do
    n=$(basename "$f" | cut -d- -f1 | tr '[:upper:]_.' '[:lower:]--')
    case " $(echo $have) " in *" $n "*) rm "$f";; esac
    [[ $n != nvidia-* ]] || rm "$f"
  done
  # robosuite without the assets mobipi never loads (the wheel is 157 MB); the EGL / GL loaders
  .venv/bin/python - "$B.tmp/site.tgz" <<'PY'
import os, sys, tarfile, robosuite
site = os.path.dirname(os.path.dirname(robosuite.__file__)) + "/"
keep = ("robosuite/models/assets/robots/panda/", "robosuite/models/assets/bases/meshes/omron_mobile_base/",
        "robosuite/models/assets/grippers/meshes/panda_gripper/")
with tarfile.open(sys.argv[1], "w:gz") as t:
    for root, dirs, files in os.walk(site + "robosuite"):
        dirs[:] = [d for d in dirs if d != "__pycache__"]
        for f in files:
            rel = os.path.join(root, f)[len(site):]
            if "/models/assets/" not in rel or rel.endswith(".xml") and "/robots/" not in rel or rel.startswith(keep):
                t.add(site + rel, arcname=rel)
PY
  o='-oAPT::Architecture=amd64 -oAPT::Architectures=amd64 -oDir::State::Lists=/tmp/amd64'
  mkdir -p /tmp/amd64/partial && apt-get $o update > /dev/null
  (cd "$B.tmp/gl" && apt-get $o download libvulkan1 libegl1 libglvnd0 libopengl0 libgl1 libglx0 libgles2 > /dev/null 2>&1)
  .venv/bin/python -c "
import torch, sys
from mobipi_pipeline.features.dino_weights import load_dinov2
load_dinov2().to(torch.bfloat16).save_pretrained(sys.argv[1])" "$B.tmp/dino"
  rm -rf "$B" && mv "$B.tmp" "$B"
  du -sh "$B"/*
}

setup() {  # once per machine: the loaders, the wheels into $W/site, robosuite beside them
  mkdir -p "$W" "$OUT"
  for f in "$B"/gl/*.deb; do [ ! -f "$f" ] || dpkg -x "$f" /; done; ldconfig   # the first call carries them
  if [ ! -f "$W/site.done" ]; then
    python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target "$W/site" "$B"/wheels/*.whl
    tar xzf "$B/site.tgz" -C "$W/site" && touch "$W/site.done"
  fi
  # the run reads its code from a copy: each call resyncs the tree under it
  [ -f "$W/run.started" ] || { rm -rf "$W/repo" && mkdir -p "$W/repo" && cp -r mobipi_pipeline benchmarks pyproject.toml "$W/repo/"; }
}

environment() {
  export PYTHONPATH=$W/site:$W/repo PYTHONUNBUFFERED=1 MUJOCO_GL=egl PYOPENGL_PLATFORM=egl CUDA_HOME=/usr/local/cuda \
    TORCH_EXTENSIONS_DIR=$W/torch_extensions MAX_JOBS=16 TORCH_CUDA_ARCH_LIST=9.0 DAGSTER_HOME=$W/dagster_home \
    MOBIPI_DATA_LAKE=$W/lake MOBIPI_CACHE=$W/cache MOBIPI_DINO_WEIGHTS=$W/dino INPUTS=$W/inputs RESULTS=$W/results
  if [ -d "$B/dino" ] && [ ! -d "$W/dino" ]; then cp -r "$B/dino" "$W/dino.tmp" && mv "$W/dino.tmp" "$W/dino"; fi
  mkdir -p "$INPUTS" "$RESULTS"
  if [ -d "$B/inputs" ]; then cp -r "$B/inputs/." "$INPUTS/"; fi
}

results() {  # what comes back: the log, the report, the ledger's step timings and the lake's small records
  cp "$W/run.log" "$OUT/" 2>/dev/null || true
  local r; r=$(ls -d "$W"/lake/*/benchmark_report 2>/dev/null | head -1) || true   # (no lake: a bench run)
  [ -z "$r" ] || cp "$r/report.md" "$r/report.html" "$OUT/" 2>/dev/null || true
  (cd "$W/lake" 2>/dev/null && find . -path '*/.tmp' -prune -o \( -name '*.json' -o -name '*.md' -o -name '*.parquet' \
     -o -name '*.csv' -o -path '*/benchmark_report/*.png' \) -size -2M -print | tar czf "$OUT/.lake.tgz" -T - \
     && mv "$OUT/.lake.tgz" "$OUT/lake.tgz") || true
  if [ -n "$(ls -A "$W/results" 2>/dev/null)" ]; then
    (cd "$W/results" && find . -size -2M -type f | tar czf "$OUT/.results.tgz" -T - && mv "$OUT/.results.tgz" "$OUT/results.tgz") || true
  fi
  { nvidia-smi --query-gpu=name,utilization.gpu,memory.used,memory.total --format=csv,noheader; nproc; uptime; } \
    > "$OUT/machine.txt" 2>&1 || true
}

wait_run() {
  local end=$(( $(date +%s) + ${1:-540} )) n=0
  while [ "$(date +%s)" -lt "$end" ] && [ ! -f "$W/run.rc" ]; do
    sleep 10; n=$((n + 1)); [ $((n % 6)) -ne 0 ] || results   # every minute: a call cut off still brings them
  done
  grep -v "Warning\|warn(" "$W/run.log" | tail -25 || true
  local f; for f in "$W"/results/*.log; do [ ! -f "$f" ] || { echo "== $f"; tr '\r' '\n' < "$f" | tail -n 3; }; done
  [ ! -f "$W/run.rc" ] || echo "mobipi run ended: exit $(cat "$W/run.rc")"
  results
}

stage() {
  [ $# -gt 0 ] || { echo "scripts/gpu.sh stage: name the folders to carry" >&2; exit 2; }
  local d; for d in "$@"; do [ -d "$d" ] || { echo "scripts/gpu.sh stage: $d: not a folder" >&2; exit 2; }; done
  mkdir -p "$B/inputs"
  for d in "$@"; do tar cf - --exclude='*.hdf5' -C "$(dirname "$d")" "$(basename "$d")" | tar xf - -C "$B/inputs"; done
  du -sh "$B/inputs"/*
}

launch() {  # $1, a bash command line, in the repo copy in the background, once per machine; its exit status to run.rc
  touch "$W/run.started"
  (cd "$W/repo" && setsid nohup bash -c 'bash -c "$1"; echo $? > "$2"' launch "$1" "$W/run.rc" \
     > "$W/run.log" 2>&1 < /dev/null &)
}

case "$cmd" in
  bundle) bundle ;;
  stage) stage "$@" ;;
  start)
    # RESTART=1: launch again after a run that ended (e.g. a step that needed .gpu/dino before the second call
    # brought it); the ledger skips the steps already done
    [ -z "${RESTART:-}" ] || rm -f "$W/run.started" "$W/run.rc"
    setup; environment
    python3 -c "import dagster, mlflow, robosuite, mujoco, gsplat, torch; print('dagster', dagster.__version__, \
'mlflow', mlflow.__version__, 'torch', torch.__version__, 'cuda', torch.cuda.is_available())"
    if [ ! -f "$W/run.started" ]; then
      # gsplat's CUDA extension builds once (minutes) while the first steps run; the splat steps wait on its lock
      (cd /tmp && setsid nohup python3 -c "from gsplat.cuda._backend import _C" > "$W/gsplat_build.log" 2>&1 < /dev/null &)
      # the DINO weights come with the second call; where a step needed them before (the oracle plan's first
      # bank can be ready in 60 s), the run stops, and is launched again once they are here (the ledger skips
      # what is done), after waiting for them at most 10 minutes
      run="python3 -m mobipi_pipeline.cli run${*:+ $(printf '%q ' "$@")}"
      if [ -d "$W/dino" ]; then launch "$run"; else
        launch "$run || { for i in \$(seq 120); do [ -d '$W/dino' ] && break; sleep 5; done; [ -d '$W/dino' ] || exit 1
echo 'mobipi run: again, with the DINO weights'; $run; }"
      fi
    fi
    wait_run "${WAIT:-240}" ;;
  wait) environment; wait_run "${1:-540}" ;;
  bench)
    setup; environment
    du -sh "$INPUTS"/* 2>/dev/null || true
    if [ -n "${1:-}" ] && [ ! -f "$W/run.started" ]; then
      launch "$1"
      wait_run "${WAIT:-240}"
    fi ;;
  *) echo "usage: scripts/gpu.sh bundle | start [mobipi run args] | wait [seconds] | stage DIR... | bench ['COMMAND']" >&2; exit 2 ;;
esac
