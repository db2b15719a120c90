#!/usr/bin/env bash
# The ablation of docs/learned-detector.md at the shipped weights' budget: the recipe's training and
# validation sets (those of scripts/train_recipe.sh), 500 held-out test scenes, then `lychee-sim ablate` on the
# rows ROWS names. Every step resumes: re-run the script after an
# interruption and it continues where it stopped (generate skips complete scenes; ablate keeps the finished rows
# of DATA_DIR/ablate/ablation.json and continues a row from its last finished epoch).
#
#   scripts/ablation_recipe.sh [DATA_DIR] [ROWS]
#
# ROWS: comma-separated, default every row. The `fcaf3d-lychee` row may be the shipped run itself: train it with
# scripts/train_recipe.sh DATA_DIR and copy DATA_DIR/model to DATA_DIR/ablate/fcaf3d-lychee before this script
# reaches that row (its resume checks refuse a run of another recipe).
# Environment: THREADS (default: all cores), STOP_AFTER (epochs per ablate invocation, optional); TRAIN_COUNT,
# VAL_COUNT, TEST_COUNT and EPOCHS (defaults 1000, 200, 500 and 8: the recipe's) for a smaller trial run.
set -euo pipefail
cd "$(dirname "$0")/.."
data="${1:-out/recipe}"
rows="${2:-geometric,fcaf3d-lychee,no-se,no-aux-seg,layer4-2x,fcaf3d-plain,no-voxel}"
bin="${CARGO_TARGET_DIR:-target}/release/lychee-sim"
scenario=assets/scenarios/paper-mix.toml
threads=()
[ -n "${THREADS:-}" ] && threads=(--threads "$THREADS")
stop=()
[ -n "${STOP_AFTER:-}" ] && stop=(--stop-after "$STOP_AFTER")
cargo build --release --quiet

# Seeds 202, 101 and 303 of the `generate/scene` stream: apart from each other and from eval's `eval/scene`.
"$bin" generate --scenario "$scenario" --count "${VAL_COUNT:-200}" --seed 202 --jpeg "${threads[@]}" \
    --out "$data/val" --no-progress
"$bin" generate --scenario "$scenario" --count "${TRAIN_COUNT:-1000}" --seed 101 --jpeg "${threads[@]}" \
    --out "$data/train" --no-progress
"$bin" generate --scenario "$scenario" --count "${TEST_COUNT:-500}" --seed 303 --jpeg "${threads[@]}" \
    --out "$data/test" --no-progress

[ -n "${THREADS:-}" ] && export RAYON_NUM_THREADS="$THREADS"
# --resume without DATA_DIR/ablate/ablation.json starts afresh; with it, it keeps the rows already there.
"$bin" ablate --scenario "$scenario" --preset cpu --epochs "${EPOCHS:-8}" --from-set "$data/train" \
    --val-from-set "$data/val" --test-from-set "$data/test" --out "$data/ablate" --only "$rows" --resume \
    --no-progress "${stop[@]}"
