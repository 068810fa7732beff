#!/usr/bin/env bash
# v7: data from the simulator as it is now (exact boxes of turned primitives, the 19-21 cm box, the checked,
# tilted and deeper grasps), the four models fine-tuned on it from one start, then Table I and planning.
# The shipped DOOM and LOOM (v5) start their own fine-tuning; the Baseline and no-memory start from the shipped
# DOOM (`train --init` across memory kinds: every shared tensor, the Baseline's history MLP fresh), because
# their own v5 weights did not survive. All four then see the same data.
# Every step resumes when the script is run again (generate skips written episodes, training continues
# from runs/v7/NAME/last).
# Usage: ./scripts/train_v7.sh   (EPOCHS=4 by default; the Baseline gets 2 * EPOCHS)
set -euo pipefail
cd "$(dirname "$0")/.."
RD=.venv/bin/rdmemory
EPOCHS=${EPOCHS:-4}
D=data/v7
export OMP_NUM_THREADS=1

$RD generate --split train --episodes 5000 --workers 2 --seed 0 --out $D/train
$RD generate --split train-carry --episodes 600 --workers 2 --seed 11 --out $D/train-carry
$RD generate --split test-objects --episodes 200 --workers 2 --seed 1 --out $D/test-objects
$RD generate --split test-distractors --episodes 200 --workers 2 --seed 2 --out $D/test-distractors
$RD generate --split test-carry --episodes 200 --workers 2 --seed 12 --out $D/test-carry
for s in train train-carry; do  # the FPS cache once, before two runs would each build it
  .venv/bin/python -c "from rdmemory.training.dataset import load_samples; load_samples('$D/$s')"
done

mkdir -p runs/v7
tune() {  # name, start checkpoint, epochs: fine-tunes into runs/v7/NAME
  $RD train --model "$1" --data $D/train --extra-data $D/train-carry --init "$2" --out runs/v7/$1 \
    --epochs "$3" --lr 1e-4 --batch-size 16 --threads 1 --seed 0 --relation-weighting sqrt --resume \
    >> runs/v7/$1.log 2>&1
}
# The Baseline's history MLP starts fresh and its validation loss still fell at epoch 4 (30.9, 25.3, 24.6,
# 24.2): it gets twice the epochs (run first to 4 beside DOOM, then resumed to 8 beside LOOM and no-memory).
tune doom checkpoints/doom "$EPOCHS" & tune baseline checkpoints/doom "$EPOCHS" & wait
tune loom checkpoints/loom "$EPOCHS" & tune nomemory checkpoints/doom "$EPOCHS" &
tune baseline checkpoints/doom $((2 * EPOCHS)) & wait

for m in doom loom baseline nomemory; do  # the evaluations below read runs/v7/export; checkpoints/v7 is shipped
  $RD export runs/v7/$m runs/v7/export/$m
  $RD export runs/v7/$m checkpoints/v7/$m
done
$RD eval relations --checkpoints doom=runs/v7/export/doom baseline=runs/v7/export/baseline \
  --data $D/test-objects $D/test-distractors $D/test-carry --out results/relations_v7_db &
$RD eval relations --checkpoints loom=runs/v7/export/loom nomemory=runs/v7/export/nomemory \
  --data $D/test-objects $D/test-distractors $D/test-carry --out results/relations_v7_ln &
wait
# Planning: the same two batches of 24 scenes per cell as the v16 runs of the v5 checkpoints (no memory, which
# cannot name the hidden object, on the first batch only).
for seed in 1000 1024; do
  out=results/planning_v17_$seed
  $RD eval planning --checkpoints doom=runs/v7/export/doom --trials 24 --seed $seed --out $out/doom &
  $RD eval planning --checkpoints loom=runs/v7/export/loom --trials 24 --seed $seed --out $out/loom &
  wait
done
$RD eval planning --checkpoints baseline=runs/v7/export/baseline --trials 24 --seed 1000 \
  --out results/planning_v17_1000/baseline &
$RD eval planning --checkpoints nomemory=runs/v7/export/nomemory --trials 24 --seed 1000 \
  --out results/planning_v17_1000/nomemory &
wait
$RD eval planning --checkpoints baseline=runs/v7/export/baseline --trials 24 --seed 1024 \
  --out results/planning_v17_1024/baseline
