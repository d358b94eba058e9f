#!/usr/bin/env bash
# Regenerate LieGrasPFormer's physics-labelled data (the diffusion model's data recipe: seen objects,
# seeds 0 …) and retrain both shipped checkpoints: liegrasp_v1.pt (with the offset-attention blocks)
# and liegrasp_pointnet_v1.pt (without: the paper's ablation). Resumable: finished scene files are
# kept. The two trainings share the machine (one thread each). Measured on the 2-core CPU machine:
# see docs/models.md.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/setup.sh >/dev/null
PY=.venv/bin/python
D=${DATA:-data/diffusion}
MIN=${MINUTES:-22}
$PY -m grasp_models.diffusion.data_gen --out "$D" --scenes "${SCENES:-160}" --workers "${WORKERS:-2}" --seed 0
$PY -m grasp_models.liegrasp.train --data "$D" --minutes "$MIN" --threads 1 \
    --out grasp_models/checkpoints/liegrasp_v1.pt &
WITH=$!
$PY -m grasp_models.liegrasp.train --data "$D" --minutes "$MIN" --threads 1 --no-transformer \
    --out grasp_models/checkpoints/liegrasp_pointnet_v1.pt &
WITHOUT=$!
wait "$WITH"
wait "$WITHOUT"
