#!/usr/bin/env bash
# Set up if needed, then run the default job: a small evaluation of the oracle policy (analytic
# antipodal grasp proposer, A²-style place candidates) on the first seen benchmark cases of each task
# — pick 3 cases, place 3 cases, pick-n-place 1 case, 2 runs each — printing each task's results
# table and then the A² Table-4 summary. Extra graspenvs-eval flags apply to every task, e.g.:
#   bash scripts/demo.sh --policy random
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh"
cd "$ROOT"
rm -rf results/demo  # a fresh run each time (a results dir is only resumed with identical settings)
run() {
  .venv/bin/graspenvs-eval --split seen --policy oracle --proposer antipodal --runs 2 \
    --task "$1" --max-cases "$2" --out "results/demo/$1" "${@:3}"
}
run pick 3 "$@"
run place 3 "$@"
run pickplace 1 "$@"
exec .venv/bin/graspenvs-eval table results/demo/pick results/demo/place results/demo/pickplace --ci
