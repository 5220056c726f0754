#!/usr/bin/env bash
# The stages of the small-profile GPU run with their dependencies (see device_small_run.sh). Results go to
# /tmp/res, logs to /tmp/logs; each stage's timing is echoed here. Order = priority (a lease can end early):
# demos -> training -> the manipulation sweeps (issue 4), while one scan + splat job per test scene trains;
# per scene, as soon as its splat is there, its fidelity searches (issue 6) and its mobile evaluation
# (issue 7); the report; then the speed benchmarks, once the GPU is otherwise idle.
set -u
L=/tmp/logs; R=/tmp/res
# NOSWEEP=1 skips the manipulation sweeps and the policy-speed benchmark (the policies are still trained for the
# mobile evaluation) and runs each scene's evaluation beside its searches (with the sweeps: after them).
# DEMOS=N (with NAME, default small-reduced) runs a reduced copy of the small profile in its own lake folder
P="python3 scripts/policy_experiment.py --profile small --algo bet"
S="python3 scripts/scene_experiment.py --profile small"
if [ -n "${DEMOS:-}" ]; then
  P="$P --demos $DEMOS --name ${NAME:-small-reduced}"; S="$S --name ${NAME:-small-reduced}"
fi
STEPS=${STEPS:-3000}
# SCENES: the test scenes (indices) scanned, splatted, searched and evaluated here (default all five);
# SPEED_EXTRA: more arguments for search_speed.py (e.g. --no-compile for a short lease)
# NOBO=1 skips the BO-only speed benchmark (the paper-budget search and the evals/s still run); NOVIS=1 skips the
# second search of each scene (the reference's K_obj, "visible", beside the default)
SCENES=${SCENES:-0 1 2 3 4}
EPISODES=${EPISODES:-2}   # mobile evaluation episodes per seed (2 seeds) and test scene, each method
# PTASKS: the tasks whose demos, policy and sweeps run here (default both); the searches use both banks, and a
# bank carried in .banks/<task>/bank.pt (built elsewhere from the same demos) is used instead of building one
PTASKS=${PTASKS:-close_drawer turn_on_stove}
DW=$(( 12 / $(echo $PTASKS | wc -w) ))
EW=$(( 14 / $(echo $PTASKS | wc -w) ))
echo "policy: $P; scenes: $S; steps $STEPS; policy tasks $PTASKS (demo workers $DW each)"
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
[ -n "${BENCH:-}" ] || for t in $PTASKS; do
  $P --tasks $t --stage demos --workers $DW --out $R/demos_$t > $L/demos_$t.log 2>&1 &
done
waitgs() { while kill -0 $GS 2>/dev/null; do sleep 2; done; }
policy_speed() {
  python3 benchmarks/policy_speed.py --size small --skip-cpu-train --train-steps 30 > $R/policy_speed_gpu.txt 2> $L/policy_speed.log
  stamp "policy speed done$1"
}
sweeps() {  # after training: the manipulation sweeps of PTASKS at once, one pool each (run in the background)
  while kill -0 $TR 2>/dev/null; do sleep 5; done; stamp "training done"; cp $R/train/*.json $R/ 2>/dev/null
  [ -z "${NOSWEEP:-}" ] || return 0   # NOSWEEP=1: issue 4's sweeps are done; train only (the evaluation needs the policies)
  local E=""
  for t in $PTASKS; do
    $P --tasks $t --stage eval --workers $EW --eval-device cuda --out $R/eval_$t > $L/eval_$t.log 2>&1 &
    E="$E $!"
  done
  wait $E; stamp "policy eval done"
}
# a short lease: the two speed benchmarks and PTASKS' sweeps, no scenes or searches
[ -z "${SHORT:-}" ] || { policy_speed " (beside the demos)" & }
# one scene job per test scene (the splat trainings are launch-bound; five share the GPU better than two)
SC=()
if [ -z "${SHORT:-}${BENCH:-}" ]; then
  for k in $SCENES; do
    ( waitgs; $S --stage scene --scenes test-$k --out $R/scene_$k > $L/scene_$k.log 2>&1 ) &
    SC[$k]=$!
  done
fi
alive() { kill -0 "$1" 2>/dev/null; }
waitdino() {  # .dino arrives with the second call
  while [ -z "${MOBIPI_DINO_WEIGHTS:-}" ] && [ ! -d $ORIG/.dino/dinov2_small_imgfocus_bf16 ]; do sleep 5; done
  [ -n "${MOBIPI_DINO_WEIGHTS:-}" ] || { cp -r $ORIG/.dino . && export MOBIPI_DINO_WEIGHTS=$PWD/.dino/dinov2_small_imgfocus_bf16; }
  stamp "dino weights here"
}
search_speed() {  # issue 6's speed benchmarks
  OMP_NUM_THREADS=2 python3 benchmarks/search_speed.py --paper --render-sizes 224 112 --gp-devices cuda cpu ${SPEED_EXTRA:-} > $R/search_speed_gpu.txt 2> $L/search_speed.log
  stamp "search speed done"
  python3 benchmarks/acquisition_speed.py > $R/acquisition_speed_gpu.txt 2>> $L/search_speed.log   # ~30 s
  stamp "acquisition speed done"
  [ -z "${NOBO:-}" ] || return 0
  OMP_NUM_THREADS=4 python3 benchmarks/search_speed.py --bo-only --acq-maxiters none 20 > $R/bo_speed_gpu.txt 2>> $L/search_speed.log
  stamp "BO speed done"
}
# BENCH=1, the shortest lease: the benchmarks of issues 4 and 6 alone, one after the other on the GPU
# (NOPOLSPEED=1: issue 6's alone)
if [ -n "${BENCH:-}" ]; then
  [ -n "${NOPOLSPEED:-}" ] || policy_speed " (alone on the GPU)"
  waitgs; waitdino; search_speed; touch /tmp/pipeline.done; exit 0
fi
while pgrep -f "stage demos" > /dev/null; do sleep 5; done
stamp "demos done"
$P --tasks $PTASKS --stage train --device cuda --steps $STEPS --out $R/train > $L/train.log 2>&1 &
TR=$!
sweeps &
SW=$!
if [ -n "${SHORT:-}" ]; then
  wait $SW; waitgs; waitdino; search_speed; wait; touch /tmp/pipeline.done; exit 0
fi
waitdino
LAKE=$MOBIPI_DATA_LAKE/${NAME:-small}; [ -z "${DEMOS:-}" ] || LAKE=$MOBIPI_DATA_LAKE/${NAME:-small-reduced}
# banks carried by the start call (its copy, here: a later call's sync removes the paths that only the first
# call carried) or by a later call (the synced tree) that the lake lacks: copied in, their tasks printed
carry_banks() {
  local b t
  for b in $PWD/.banks/*/bank.pt $ORIG/.banks/*/bank.pt; do
    [ -f "$b" ] || continue; t=$(basename $(dirname $b))
    [ -f $LAKE/dino_feature_banks/$t/bank.pt ] && continue
    mkdir -p $LAKE/dino_feature_banks/$t; cp $b $LAKE/dino_feature_banks/$t/; echo $t
  done
}
for t in $(carry_banks); do stamp "bank of $t carried"; done
STASKS=""   # the tasks with a bank (carried, or built here from this run's demos for PTASKS, side by side)
B=""
for t in close_door close_drawer turn_on_stove; do
  [ -f $LAKE/dino_feature_banks/$t/bank.pt ] || [[ " $PTASKS " != *" $t "* ]] || {
    $S --stage bank --tasks $t --out $R/bank_$t > $L/bank_$t.log 2>&1 & B="$B $!"; }
done
[ -z "$B" ] || wait $B   # (a bare wait would wait for every job)
for t in close_door close_drawer turn_on_stove; do
  [ -f $LAKE/dino_feature_banks/$t/bank.pt ] && STASKS="$STASKS $t"
done
stamp "banks done:$STASKS"
# per test scene, once its splat is there: its fidelity searches (issue 6) and, once the policies are trained,
# its mobile evaluation (issue 7), side by side with the other scenes' splat training
scene_work() {
  local k=$1
  while alive ${SC[$k]}; do sleep 5; done; stamp "scene test-$k done"
  # the default score (K_obj by placement), then the reference's K_obj (in view only) for the comparison
  ( OMP_NUM_THREADS=2 $S --stage search --tasks $STASKS --scenes test-$k --search-seeds 2 --out $R/search_test-$k \
      > $L/search_test-$k.log 2>&1
    [ -n "${NOVIS:-}" ] || OMP_NUM_THREADS=2 $S --stage search --kobj visible --tasks $STASKS --scenes test-$k --search-seeds 2 \
      --out $R/search_visible_test-$k > $L/search_visible_test-$k.log 2>&1 ) &
  local Q=$!
  [ -n "${NOSWEEP:-}" ] || wait $Q   # with the sweeps on, the CPUs are theirs: searches first
  while alive $TR; do sleep 5; done
  local E=""   # one evaluation process per policy task, side by side
  for t in $PTASKS; do
    OMP_NUM_THREADS=2 $S --stage evaluate --tasks $t --scenes test-$k --seeds 2 --episodes $EPISODES --workers 3 \
       --methods mobipi policy_default policy_perturb_5cm nav_to_object random_valid --out $R/evaluate_${t}_test-$k \
       > $L/evaluate_${t}_test-$k.log 2>&1 &
    E="$E $!"
  done
  wait $E; stamp "evaluation test-$k done"
  wait $Q; stamp "searches test-$k done"
  keep evaluation_runs/test-$k; keep pose_optimisation_runs/test-$k; keep pose_optimisation_runs_kobj-visible/test-$k
}
keep() {  # a lake folder's records, summaries and plots into the results (they come back with every snapshot)
  (cd $LAKE && find "$1" \( -name "*.json" -o -name "*.parquet" -o -name "*.png" -o -name "*.md" \) \
     -exec cp --parents {} $R/lake/ \;) 2>/dev/null
}
mkdir -p $R/lake
W=""
for k in $SCENES; do scene_work $k & W="$W $!"; done
wait $W; stamp "fidelity searches and mobile evaluation done"
# banks that came with a call after the searches above began (built elsewhere while the run went on): their
# fidelity searches now, every scene side by side
LATE=$(carry_banks | xargs)
if [ -n "$LATE" ]; then
  stamp "late banks: $LATE"
  W=""
  for k in $SCENES; do
    ( OMP_NUM_THREADS=4 $S --stage search --tasks $LATE --scenes test-$k --search-seeds 2 --out $R/search_late_test-$k \
        > $L/search_late_test-$k.log 2>&1; keep pose_optimisation_runs/test-$k ) &
    W="$W $!"
  done
  wait $W; stamp "late searches done"
fi
$S --stage report --out $R/report > $L/report.log 2>&1
stamp "report done"; keep benchmark_report
wait $SW
search_speed
[ -n "${NOSWEEP:-}" ] || policy_speed ""
touch /tmp/pipeline.done
