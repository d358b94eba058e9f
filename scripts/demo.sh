#!/usr/bin/env bash
# Set up if needed, then run the default job: a small evaluation of the oracle policy (the default
# grasp proposer — the trained diffusion model's samples through the learned evaluator and the
# refinement — and A²-style place candidates) on the first seen benchmark cases of each task — pick
# 3 cases (also with the analytic antipodal proposer, and with the learned A²-style policy instead of
# the oracle), place 3 cases, pick-n-place 1 case, 2 runs each — printing each run's results table
# and then the A² Table-4 summary. Extra graspenvs-eval flags apply to every run, e.g.:
#   bash scripts/demo.sh --policy random
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh"
cd "$ROOT"
rm -rf results/demo  # a fresh run each time (a results dir is only resumed with identical settings)
run() {  # run TASK CASES OUT [flags...]
  .venv/bin/graspenvs-eval --split seen --policy oracle --proposer diffusion --runs 2 \
    --task "$1" --max-cases "$2" --out "results/demo/$3" "${@:4}"
}
run pick 3 pick "$@"
run pick 3 pick_antipodal --proposer antipodal "$@"
dirs=(results/demo/pick results/demo/pick_antipodal)
if [[ " $* " != *" --policy"* ]]; then  # the learned-policy row only when no other policy is asked for
  run pick 3 pick_a2 "$@" --policy a2
  dirs+=(results/demo/pick_a2)
fi
run place 3 place "$@"
run pickplace 1 pickplace "$@"
exec .venv/bin/graspenvs-eval table "${dirs[@]}" results/demo/place results/demo/pickplace --ci
