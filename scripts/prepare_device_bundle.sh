#!/usr/bin/env bash
# Build what GPU device runs carry (all git-ignored via .git/info/exclude): .whl/ (cp312 wheels the GPU image
# lacks), .device_data/robosuite_slim.tar.gz (robosuite code + the Panda / Omron / gripper assets; the wheel
# itself is 157 MB, over the transfer limit) and .gl/ (EGL/GL loader debs). Run after scripts/setup.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
for p in /.whl/ /.device_data/ /.gl/; do grep -qx "$p" .git/info/exclude 2>/dev/null || echo "$p" >> .git/info/exclude; done
mkdir -p .whl .device_data .gl
py() { .venv/bin/pip show "$1" | awk '/^Version/ {print $2}'; }
python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_24_x86_64 \
  --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 -d .whl \
  mujoco==3.3.7 diffusers==0.43.0 gsplat==1.5.3 fast-simplification==0.2.0 termcolor \
  "glfw==$(py glfw)" "PyOpenGL==$(py PyOpenGL)"
SITE=$(.venv/bin/python -c "import robosuite, os; print(os.path.dirname(os.path.dirname(robosuite.__file__)))")
.venv/bin/python - "$SITE" <<'PY'
import os, sys, tarfile
site = sys.argv[1] + "/"
keep = ["robosuite/models/assets/robots/panda/", "robosuite/models/assets/bases/meshes/omron_mobile_base/",
        "robosuite/models/assets/grippers/meshes/panda_gripper/"]
with tarfile.open(".device_data/robosuite_slim.tar.gz", "w:gz") as t:
    for root, dirs, files in os.walk(site + "robosuite"):
        dirs[:] = [d for d in dirs if d != "__pycache__"]
        for f in files:
            rel = os.path.join(root, f)[len(site):]
            if "/models/assets/" in rel and not ((rel.endswith(".xml") and "/robots/" not in rel)
                                                 or any(rel.startswith(k) for k in keep)):
                continue
            t.add(site + rel, arcname=rel)
print("robosuite_slim.tar.gz:", os.path.getsize(".device_data/robosuite_slim.tar.gz") // 1_000_000, "MB")
PY
o='-oAPT::Architecture=amd64 -oAPT::Architectures=amd64 -oDir::State::Lists=/tmp/amd64'
mkdir -p /tmp/amd64/partial && apt-get $o update > /dev/null
(cd .gl && apt-get $o download libvulkan1 libegl1 libglvnd0 libopengl0 libgl1 libglx0 libgles2 > /dev/null 2>&1)
du -sh .whl .device_data .gl
# .dino/: the offline DINOv2-S/14 as a bf16 Hugging Face checkpoint (43 MB; travels with the second call of a
# device run, as the wheels leave too little room; device runs set MOBIPI_DINO_WEIGHTS to it)
grep -qx "/.dino/" .git/info/exclude || echo "/.dino/" >> .git/info/exclude
.venv/bin/python - <<'PY'
import torch
from mobipi_pipeline.features.dino_weights import load_dinov2
load_dinov2().to(torch.bfloat16).save_pretrained(".dino/dinov2_small_imgfocus_bf16")
PY
du -sh .dino
