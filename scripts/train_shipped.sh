#!/usr/bin/env bash
# Reproduces the shipped checkpoints (checkpoints/doom, checkpoints/loom) and their numbers: data, training,
# float16 export, Table I, the Fig. 1 demo. Every step resumes when the script is run again. See docs/models.md.
# Usage: ./scripts/train_shipped.sh   (after ./scripts/setup.sh; on 2 cores ~31 min of data generation, then
# ~50 min of training as measured with a third run beside the two; see docs/models.md)
set -euo pipefail
cd "$(dirname "$0")/.."
RD=.venv/bin/rdmemory
D=data/v2
R=runs/v2

$RD generate --split train --episodes 2000 --workers 2 --seed 0 --out $D/train
$RD generate --split test-objects --episodes 200 --workers 2 --seed 1 --out $D/test-objects
$RD generate --split test-distractors --episodes 200 --workers 2 --seed 2 --out $D/test-distractors

# The two models train side by side, one core each.
mkdir -p $R
for m in doom loom; do
  $RD train --model $m --data $D/train --out $R/$m --epochs 20 --lr 3e-4 --batch-size 16 --threads 1 --seed 0 \
    --relation-weighting sqrt --resume > $R/$m.log 2>&1 &
done
wait

for m in doom loom; do
  $RD export $R/$m checkpoints/$m
done
$RD eval relations --checkpoints doom=checkpoints/doom loom=checkpoints/loom \
  --data $D/test-objects $D/test-distractors --out results/relations_v2
$RD demo --out results/demo
