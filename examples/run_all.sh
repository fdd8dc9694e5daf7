#!/usr/bin/env bash
# The worked examples on small run counts, timed (run by .ci/run; docs/examples.md shows the times).
set -euo pipefail
cd "$(dirname "$0")/.."
py=${PYTHON:-.venv/bin/python}
for ex in "reproduce_paper.py --runs 5" "bring_your_own.py --runs 4" "replay_recording.py --approaches MDTS,KF" "python_api.py --runs 5"; do
  t0=$(date +%s%N)
  $py examples/$ex > /dev/null
  t1=$(date +%s%N)
  echo "example $ex: $(( (t1 - t0) / 1000000 )) ms"
done
