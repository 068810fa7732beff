#!/usr/bin/env bash
# The full-size run (issue 2's 20,000+ skill executions): v3 data (behind-the-box placement that no longer
# topples the box), then DOOM, LOOM, Baseline, no-memory and DOOM with --relative-action, two at a time (one
# core each), then Table I, tracking and planning on the v3 test splits. Every step resumes when the script
# is run again (generation skips written episodes, training continues from runs/v3/NAME/last).
# Usage: ./scripts/train_v3.sh   (after ./scripts/setup.sh). On this 2-core machine: ~65 min of data
# generation; training time per model is recorded in BENCHMARKS.md once measured.
# The shipped checkpoints (checkpoints/doom, checkpoints/loom) are the float16 exports of runs/v3/doom and
# runs/v3/loom (best validation epoch) made at the end; docs/models.md has their record.
set -euo pipefail
cd "$(dirname "$0")/.."
RD=.venv/bin/rdmemory
D=data/v3
R=runs/v3
EPOCHS=${EPOCHS:-12}

$RD generate --split test-objects --episodes 200 --workers 2 --seed 1 --out $D/test-objects
$RD generate --split test-distractors --episodes 200 --workers 2 --seed 2 --out $D/test-distractors
$RD generate --split train --episodes 7200 --workers 2 --seed 0 --out $D/train

mkdir -p $R
# The FPS cache once, before two runs would each build it.
.venv/bin/python -c "from rdmemory.training.dataset import load_samples; load_samples('$D/train')"
train() {  # name, model, extra flags
  $RD train --model "$2" --data $D/train --out "$R/$1" --epochs "$EPOCHS" --lr 3e-4 --batch-size 16 --threads 1 \
    --seed 0 --relation-weighting sqrt --resume "${@:3}" >> "$R/$1.log" 2>&1
}
train doom doom & train doom_relative doom --relative-action & wait
train loom loom & train baseline baseline & wait
train nomemory nomemory

$RD eval relations --checkpoints doom=$R/doom doom_relative=$R/doom_relative loom=$R/loom baseline=$R/baseline \
  nomemory=$R/nomemory --data $D/test-objects $D/test-distractors --out results/relations_v3
$RD eval tracking --data $D/test-objects $D/test-distractors --out results/tracking_v3
for m in doom doom_relative loom baseline nomemory; do
  $RD eval planning --checkpoints $m=$R/$m --trials 6 --out results/planning_v3/$m
done
for m in doom loom; do
  $RD export $R/$m checkpoints/$m
done
$RD demo --out results/demo
