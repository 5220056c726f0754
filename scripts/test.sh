#!/usr/bin/env bash
# Runs the test suite in the project's environment. pytest's exit 5 ("no tests ran") is a failure here.
# Test files run on several workers (pytest-xdist, one file per worker at a time, so a module's fixtures are
# built once): MOBIPI_TEST_WORKERS, default one more than the cores, at most 4; 1 runs them in this process. With
# more than one worker each gets one math-library thread (OMP_NUM_THREADS=1 unless set): on 2 cores, 2 workers of
# 2 threads each were no faster than one process (1,269 s against 1,281 s), 2 workers of 1 thread took 743 s
# (NOTES, session 26). The extra worker runs while the others wait on servers, subprocesses and disk: a fresh
# clone on the 2-core CPU, files heaviest first, 854 s with 3 workers (175 % CPU) against 900 and 1,046 s with 2.
set -uo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL="${MUJOCO_GL:-egl}"
# (nproc itself follows OMP_NUM_THREADS: with it set to 1 the suite ran in one process)
n="$(env -u OMP_NUM_THREADS -u OMP_THREAD_LIMIT nproc 2>/dev/null || echo 1)"
workers="${MOBIPI_TEST_WORKERS:-$(( n + 1 < 4 ? n + 1 : 4 ))}"
if ! [[ "$workers" =~ ^[1-9][0-9]*$ ]]; then
  echo "MOBIPI_TEST_WORKERS must be a positive whole number, got '$workers'" >&2
  exit 2
fi
xdist=()
if [ "$workers" -gt 1 ]; then
  export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}" MKL_NUM_THREADS="${MKL_NUM_THREADS:-1}"
  # files in collection order, which tests/conftest.py makes heaviest first (xdist's default: most tests first)
  xdist=(-n "$workers" --dist loadfile --no-loadscope-reorder)
fi
.venv/bin/python -m pytest "${xdist[@]}" "$@"
rc=$?
if [ "$rc" -eq 5 ]; then
  echo "pytest collected no tests: failing" >&2
  exit 1
fi
exit "$rc"
