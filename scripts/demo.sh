#!/usr/bin/env bash
# Set up if needed, then run the default job: a small pick evaluation (oracle policy on the analytic
# antipodal proposer, the first 3 seen benchmark cases, 2 runs each) that prints the results table.
# Pass extra graspenvs-eval flags to override, e.g.: bash scripts/demo.sh --runs 15 --max-cases 10
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh"
cd "$ROOT"
rm -rf results/demo  # a fresh run each time (a results dir is only resumed with identical settings)
exec .venv/bin/graspenvs-eval --task pick --split seen --policy oracle --proposer antipodal \
  --max-cases 3 --runs 2 --out results/demo "$@"
