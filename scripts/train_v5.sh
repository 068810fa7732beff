#!/usr/bin/env bash
# v5: the v3/v4 datasets re-rendered with meshes drawn whole (sim.assets.load_obj; until 2026-12-14 a
# random_urdfs object was drawn as its first convex piece, 5-250 pixels), then the shipped models (v3c: v3
# train + train-carry) fine-tuned on them, then Table I, tracking and planning. The states and actions are the
# v3/v4 ones: `rerender` draws them again, it does not simulate. Every step resumes when the script is run
# again (rerender skips written episodes, training continues from runs/v5/NAME/last).
# Usage: ./scripts/train_v5.sh   (after ./scripts/train_v3.sh and ./scripts/train_carry.sh; EPOCHS=3 by default)
set -euo pipefail
cd "$(dirname "$0")/.."
RD=.venv/bin/rdmemory
EPOCHS=${EPOCHS:-3}
D=data/v5

$RD rerender data/v3/train $D/train --workers 2
$RD rerender data/v3/train-carry $D/train-carry --workers 2
$RD rerender data/v4/test-objects $D/test-objects --workers 2
$RD rerender data/v4/test-distractors $D/test-distractors --workers 2
$RD rerender data/v3/test-carry $D/test-carry --workers 2
for s in train train-carry; do  # the FPS cache once, before two runs would each build it
  .venv/bin/python -c "from rdmemory.training.dataset import load_samples; load_samples('$D/$s')"
done

mkdir -p runs/v5
tune() {  # name: fine-tunes runs/v3c/NAME/best into runs/v5/NAME
  $RD train --model "$1" --data $D/train --extra-data $D/train-carry --init runs/v3c/$1/best --out runs/v5/$1 \
    --epochs "$EPOCHS" --lr 1e-4 --batch-size 16 --threads 1 --seed 0 --relation-weighting sqrt --resume \
    >> runs/v5/$1.log 2>&1
}
tune doom & tune baseline & wait
tune loom

# The evaluations as BENCHMARKS.md reports them (each writes its own results directory).
$RD eval relations --checkpoints doom=runs/v3c/doom loom=runs/v3c/loom baseline=runs/v3c/baseline \
  nomemory=runs/v3/nomemory --data $D/test-objects $D/test-distractors --out results/relations_v5_old
$RD eval relations --checkpoints doom=runs/v5/doom baseline=runs/v5/baseline \
  --data $D/test-objects $D/test-distractors $D/test-carry --out results/relations_v5_db
$RD eval relations --checkpoints loom=runs/v5/loom \
  --data $D/test-objects $D/test-distractors $D/test-carry --out results/relations_v5_loom
$RD eval relations --checkpoints doom_follow=runs/v5/doom --follow-containers \
  --data $D/test-objects $D/test-distractors $D/test-carry --out results/relations_v5_follow
$RD eval tracking --data $D/test-objects $D/test-distractors --out results/tracking_v5
# Planning: two batches of 12 scenes per cell; DOOM follows containers by default, and once without.
$RD eval planning --checkpoints doom=runs/v5/doom --no-follow-containers --trials 12 --out results/planning_v8/doom
$RD eval planning --checkpoints doom_follow=runs/v5/doom --trials 12 --out results/planning_v8/doom_follow
for m in loom baseline; do
  $RD eval planning --checkpoints $m=runs/v5/$m --trials 12 --out results/planning_v8/$m
done
$RD eval planning --checkpoints nomemory=runs/v3/nomemory --trials 12 --out results/planning_v8/nomemory
for m in doom loom baseline; do
  $RD eval planning --checkpoints $m=runs/v5/$m --trials 12 --seed 1012 --out results/planning_v8_more/$m
done
$RD eval planning --checkpoints nomemory=runs/v3/nomemory --trials 12 --seed 1012 --out results/planning_v8_more/nomemory
for m in doom loom; do
  $RD export runs/v5/$m checkpoints/$m
done
$RD demo --out results/demo
