#!/usr/bin/env bash
# A dry run of scripts/device_small_pipeline.sh on this machine, without a GPU or device time: every python3 call
# goes to a stand-in that logs its arguments and makes the files the real stage would leave in the data lake, so
# the stages' order, arguments and waits can be checked after an edit. One bank is "carried" at the start
# (close_drawer) and one arrives late (close_door, 12 s in). Uses (and clears) /tmp/logs and /tmp/res, as the
# pipeline does on the device.
#   bash scripts/device_pipeline_dry_run.sh [VAR=value ...]   # e.g. SCENES="0" PTASKS=turn_on_stove
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
D=$(mktemp -d /tmp/device_dry.XXXX)
mkdir -p $D/bin $D/orig/.dino/dinov2_small_imgfocus_bf16 $D/repo/.banks/close_drawer
rm -rf /tmp/logs /tmp/res && mkdir -p /tmp/logs /tmp/res
cp -r "$ROOT/scripts" "$ROOT/benchmarks" $D/repo/
touch $D/repo/.banks/close_drawer/bank.pt
cat > $D/bin/python3 <<'STUB'
#!/usr/bin/env bash
echo "$*" >> "$DRY/calls.log"
[ "$1" = "-" ] && { cat > /dev/null; exit 0; }   # the gsplat build check reads its script from stdin
script=$1; shift
stage=""; tasks=""; scenes=""; out=""
while [ $# -gt 0 ]; do
  case $1 in
    --stage) stage=$2; shift 2;;
    --tasks) shift; while [ $# -gt 0 ] && [[ $1 != --* ]]; do tasks="$tasks $1"; shift; done;;
    --scenes) shift; while [ $# -gt 0 ] && [[ $1 != --* ]]; do scenes="$scenes $1"; shift; done;;
    --out) out=$2; shift 2;;
    *) shift;;
  esac
done
L=$MOBIPI_DATA_LAKE/small
[ -z "$out" ] || mkdir -p "$out"
case "$(basename $script):$stage" in
  policy_experiment.py:demos) sleep 2; for t in $tasks; do mkdir -p $L/mimicgen_demos/$t; touch $L/mimicgen_demos/$t/demos.hdf5; done;;
  policy_experiment.py:train) sleep 3;;
  scene_experiment.py:scene) sleep 4;;
  scene_experiment.py:bank) sleep 1; for t in $tasks; do mkdir -p $L/dino_feature_banks/$t; touch $L/dino_feature_banks/$t/bank.pt; done;;
  scene_experiment.py:search) sleep 1; for t in $tasks; do for k in $scenes; do
    mkdir -p $L/pose_optimisation_runs/$k/$t; echo '[]' > $L/pose_optimisation_runs/$k/$t/runs.json; done; done;;
  scene_experiment.py:evaluate) sleep 2; for t in $tasks; do for k in $scenes; do
    mkdir -p $L/evaluation_runs/$k/$t; echo '{}' > $L/evaluation_runs/$k/$t/summary.json; done; done;;
  *) sleep 1;;
esac
STUB
chmod +x $D/bin/python3
(sleep 12; mkdir -p $D/orig/.banks/close_door; touch $D/orig/.banks/close_door/bank.pt) &
cd $D/repo
env DRY=$D PATH=$D/bin:$PATH ORIG=$D/orig MOBIPI_DATA_LAKE=$D/lake NOVIS=1 NOSWEEP=1 NOBO=1 SCENES="0 1" \
  PTASKS="turn_on_stove close_drawer" "$@" timeout 300 bash scripts/device_small_pipeline.sh
wait
echo "== python3 calls, in order"; sed 's/^-$/(the gsplat build check)/' $D/calls.log
echo "== kept for the results"; (cd /tmp/res/lake && find . -type f | sort)
rm -rf $D
