#!/usr/bin/env bash
# The small-profile GPU run of issues 4, 6 and 7 as one background pipeline (setsid: it outlives each call
# while the machine stays warm); every call after `start` waits on it and reports.
#   bash scripts/device_small_run.sh start  [wait_s]   # launch the pipeline, then wait
#   bash scripts/device_small_run.sh wait   [wait_s]   # wait, report progress, copy results to $OUT
set -u
cd "$(dirname "$0")/.."
source scripts/device_env.sh
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
L=/tmp/logs; mkdir -p $L /tmp/res
if [ "$1" = start ] && [ ! -f /tmp/pipeline.started ]; then
  touch /tmp/pipeline.started
  nvidia-smi --query-gpu=name,memory.total --format=csv,noheader; nproc
  # run from a copy: each call re-syncs the tree under the running jobs (a build there lost its cwd)
  rm -rf /tmp/repo && cp -r "$PWD" /tmp/repo
  (cd /tmp/repo && ORIG="$OLDPWD" setsid nohup bash scripts/device_small_pipeline.sh > $L/pipeline.log 2>&1 < /dev/null &)
fi
# a bank carried by a later call (the carry limit is 64 MiB a call: the bundle, two banks and the DINO weights
# do not fit in two calls) joins the start-time copy, where the pipeline reads banks once the weights are here
if [ -d .banks ] && [ -d /tmp/repo ] && [ "$PWD" != /tmp/repo ]; then
  mkdir -p /tmp/repo/.banks && cp -r .banks/. /tmp/repo/.banks/ && echo "banks here: $(ls /tmp/repo/.banks | tr '\n' ' ')"
fi
end=$(( $(date +%s) + ${2:-540} ))
# results into $OUT every minute too: a call cut off at the lease's end still brings back what was there
snap() { (cd /tmp/res && tar czf "$OUT/.results.tgz" . 2>/dev/null && mv "$OUT/.results.tgz" "$OUT/results.tgz")
         tar czf "$OUT/.logs.tgz" -C $L . 2>/dev/null && mv "$OUT/.logs.tgz" "$OUT/logs.tgz"; }
n=0
while [ $(date +%s) -lt $end ] && [ ! -f /tmp/pipeline.done ]; do sleep 10; n=$((n + 1)); [ $((n % 6)) -ne 0 ] || snap; done
clean() { tr '\r' '\n' | grep -v "WARN\|Warning\|warn(" ; }
echo "== pipeline"; clean < $L/pipeline.log | tail -40
for f in $L/*.log; do echo "== $(basename $f)"; clean < $f | grep -v "^\s*$" | tail -4; done
nvidia-smi --query-gpu=utilization.gpu,memory.used --format=csv,noheader; uptime
snap
ls -la /tmp/res | head -40
