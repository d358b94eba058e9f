#!/usr/bin/env bash
# Regenerate the data of the shipped diffusion_v2 / evaluator_v4 pair and retrain both
# (grasp_models/checkpoints/diffusion_v2.pt, evaluator_v4.pt). Resumable: finished scene files are kept.
#   1. the diffusion model's data: seen-object piles (data/diffusion) and piles of the 200 procedurally
#      randomised training shapes (data/randomised, graspenvs.objects.randomised), analytic grasps,
#      their perturbations and random grasps, each executed in physics;
#   2. diffusion_v2 = diffusion_v1 fine-tuned on both;
#   3. the evaluator's on-generator data: the shipped pipeline's own raw samples, perturbations and
#      composed outputs on seen piles (with diffusion_v1, and with an intermediate model fine-tuned on
#      them) and on randomised piles (with diffusion_v2);
#   4. evaluator_v4 (contact crop + contact features) trained from scratch on the three.
# About 1.5 h on the 2-core CPU machine (docs/models.md gives each step's time).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/setup.sh >/dev/null
PY=.venv/bin/python
D=${DATA:-data}
CK=grasp_models/checkpoints
W="--workers ${WORKERS:-2}"
$PY -m grasp_models.diffusion.data_gen --out "$D/diffusion" --scenes 156 --seed 0 $W
$PY -m grasp_models.diffusion.data_gen --out "$D/randomised" --scenes 200 --seed 70000 --object-set randomised $W
$PY -m grasp_models.diffusion.train --data "$D/diffusion" "$D/randomised" --init-from $CK/diffusion_v1.pt \
    --steps 3000 --lr 3e-4 --threads 1 --out $CK/diffusion_v2.pt
GEN="$PY -m grasp_models.evaluator.data_gen $W --refined-from $CK/evaluator_v2.pt"
$GEN --out "$D/ongen/train" --scenes 150 --seed 60000 --num-diffusion 24 --num-antipodal 0 --num-near 16 \
    --num-far 0 --num-random 0 --num-refined 32 --diffusion-checkpoint $CK/diffusion_v1.pt
$PY -m grasp_models.diffusion.train --data "$D/diffusion" "$D/ongen/train" --init-from $CK/diffusion_v1.pt \
    --steps 3000 --lr 3e-4 --threads 2 --out "$D/ongen/diffusion_ongen.pt"
$GEN --out "$D/ongen/train_r2" --scenes 150 --seed 61000 --num-diffusion 24 --num-antipodal 6 --num-near 16 \
    --num-far 2 --num-random 2 --num-refined 24 --diffusion-checkpoint "$D/ongen/diffusion_ongen.pt"
for split in seen unseen; do
    $GEN --out "$D/ongen/val_$split" --scenes 24 --seed 90000 --split $split --num-diffusion 24 --num-antipodal 12 \
        --num-near 12 --num-far 2 --num-random 2 --num-refined 12 --diffusion-checkpoint "$D/ongen/diffusion_ongen.pt"
done
$GEN --out "$D/eval_rand" --scenes 150 --seed 71000 --object-set randomised --num-refined 24 \
    --diffusion-checkpoint $CK/diffusion_v2.pt
$PY -m grasp_models.evaluator.train --data "$D/ongen/train" "$D/ongen/train_r2" "$D/eval_rand" \
    --val "$D/ongen/val_seen" "$D/ongen/val_unseen" --epochs 30 --threads 1 --set contact=true --out $CK/evaluator_v4.pt
