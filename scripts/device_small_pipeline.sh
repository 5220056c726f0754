#!/usr/bin/env bash
# The stages of the small-profile GPU run with their dependencies (see device_small_run.sh). Results go to
# /tmp/res, logs to /tmp/logs; each stage's timing is echoed here.
set -u
L=/tmp/logs; R=/tmp/res
# DEMOS=N (with NAME, default small-reduced) runs a reduced copy of the small profile in its own lake folder
P="python3 scripts/policy_experiment.py --profile small --algo bet"
S="python3 scripts/scene_experiment.py --profile small"
if [ -n "${DEMOS:-}" ]; then
  P="$P --demos $DEMOS --name ${NAME:-small-reduced}"; S="$S --name ${NAME:-small-reduced}"
fi
echo "policy: $P; scenes: $S; steps ${STEPS:-3000}"
STEPS=${STEPS:-3000}
T0=$(date +%s)
stamp() { echo "[$(( $(date +%s) - T0 )) s] $*"; }
ORIG=${ORIG:-$PWD}   # the synced tree, where .dino arrives with a later call
export PYTHONPATH=/tmp/site:$PWD
(cd /tmp && python3 - <<'PY' > $L/gsplat_build.log 2>&1) &
import time, torch; t = time.time()
import gsplat
from gsplat.cuda._backend import _C
print("gsplat CUDA build", round(time.time() - t), "s", _C is not None)
PY
GS=$!
stamp "demos + scans start"
for t in close_drawer turn_on_stove; do $P --tasks $t --stage demos --workers 6 --out $R/demos_$t > $L/demos_$t.log 2>&1 & done
( while kill -0 $GS 2>/dev/null; do sleep 2; done; $S --stage scene --scenes test-0 test-1 test-2 --out $R/scene_a > $L/scene_a.log 2>&1 ) &
SA=$!
( while kill -0 $GS 2>/dev/null; do sleep 2; done; $S --stage scene --scenes test-3 test-4 --out $R/scene_b > $L/scene_b.log 2>&1 ) &
SB=$!
while pgrep -f "stage demos" > /dev/null; do sleep 5; done
stamp "demos done"
$P --tasks close_drawer turn_on_stove --stage train --device cuda --steps $STEPS --out $R/train > $L/train.log 2>&1 &
TR=$!
if [ -n "${BC:-}" ]; then  # bc_with_nav for close_drawer: training layouts' occupancy, mobile demos, policy
  BCN=${NAME:-small}; [ -z "${DEMOS:-}" ] || BCN=${NAME:-small-reduced}   # the same lake folder as $S
  B="python3 scripts/policy_experiment.py --profile small --algo bet --name $BCN --nav-demos ${NAV_DEMOS:-100}"
  [ -z "${DEMOS:-}" ] || B="$B --demos $DEMOS"
  ( $S --stage scene --no-splat --scenes train-0 train-1 train-2 train-3 train-4 --out $R/train_scenes &&
    $B --tasks close_drawer --stage nav-demos --workers 6 --out $R/nav_demos &&
    $B --tasks close_drawer --stage train-bc --device cuda --steps $STEPS --out $R/train_bc ) > $L/bc.log 2>&1 &
fi
while [ -z "${MOBIPI_DINO_WEIGHTS:-}" ] && [ ! -d $ORIG/.dino/dinov2_small_imgfocus_bf16 ]; do sleep 5; done
[ -n "${MOBIPI_DINO_WEIGHTS:-}" ] || { cp -r $ORIG/.dino . && export MOBIPI_DINO_WEIGHTS=$PWD/.dino/dinov2_small_imgfocus_bf16; }
$S --stage bank --tasks close_drawer turn_on_stove --out $R/bank > $L/bank.log 2>&1
stamp "banks done"
wait $SA $SB; stamp "scenes done"; wait $GS
Q=""
for k in 0 1 2 3 4; do
  OMP_NUM_THREADS=3 $S --stage search --scenes test-$k --search-seeds 2 --out $R/search_test-$k > $L/search_test-$k.log 2>&1 &
  Q="$Q $!"
done
wait $TR; stamp "training done"; cp $R/train/*.json $R/ 2>/dev/null
$P --tasks close_drawer turn_on_stove --stage eval --workers 8 --eval-device cuda --out $R/eval > $L/eval.log 2>&1 &
PE=$!
V=""
for k in 0 1 2 3 4; do
  OMP_NUM_THREADS=3 $S --stage evaluate --tasks close_drawer --scenes test-$k --seeds 2 --episodes 2 --workers 2 \
     --methods mobipi policy_default policy_perturb_5cm nav_to_object random_valid --out $R/evaluate_test-$k > $L/evaluate_test-$k.log 2>&1 &
  V="$V $!"
done
wait $V; stamp "mobile evaluation done"
wait $PE; stamp "policy eval done"
wait $Q; stamp "fidelity searches done"
$S --stage report --out $R/report > $L/report.log 2>&1
stamp "report done"
python3 benchmarks/search_speed.py --paper > $R/search_speed_gpu.txt 2> $L/search_speed.log
stamp "search speed done"
python3 benchmarks/policy_speed.py --size small --skip-cpu-train --train-steps 30 > $R/policy_speed_gpu.txt 2> $L/policy_speed.log
stamp "policy speed done"
touch /tmp/pipeline.done
