#!/usr/bin/env bash
# Fine-tune the v3 models on train + train-carry (episodes in which the pitcher is carried with an object
# hidden in it), then Table I with the memory columns on the v3 test splits and test-carry. Needs the v3 runs
# (scripts/train_v3.sh). Every step resumes when the script is run again.
# Usage: ./scripts/train_carry.sh   (EPOCHS=3 by default; each model starts from runs/v3/NAME/best).
set -euo pipefail
cd "$(dirname "$0")/.."
RD=.venv/bin/rdmemory
D=data/v3
EPOCHS=${EPOCHS:-3}

$RD generate --split train-carry --episodes 1200 --workers 2 --seed 11 --out $D/train-carry
$RD generate --split test-carry --episodes 200 --workers 2 --seed 12 --out $D/test-carry
.venv/bin/python -c "from rdmemory.training.dataset import load_samples; load_samples('$D/train-carry')"

mkdir -p runs/v3c
tune() {  # name: fine-tunes runs/v3/NAME/best into runs/v3c/NAME (--resume continues runs/v3c/NAME/last)
  $RD train --model "$1" --data $D/train --extra-data $D/train-carry --init runs/v3/$1/best --out runs/v3c/$1 \
    --epochs "$EPOCHS" --lr 1e-4 --batch-size 16 --threads 1 --seed 0 --relation-weighting sqrt --resume \
    >> runs/v3c/$1.log 2>&1
}
tune doom & tune baseline & wait
tune loom

$RD eval relations --checkpoints doom=runs/v3/doom/best doom_carry=runs/v3c/doom loom=runs/v3/loom/best \
  loom_carry=runs/v3c/loom baseline=runs/v3/baseline baseline_carry=runs/v3c/baseline \
  --data $D/test-objects $D/test-distractors $D/test-carry --out results/relations_v3_carry
