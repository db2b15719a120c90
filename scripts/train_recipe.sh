#!/usr/bin/env bash
# The recipe of the shipped fcaf3d-lychee weights (docs/learned-detector.md): two generated sets of the
# mixed-conditions scenario, then training on one and validation on the other. Every step resumes: re-run
# the script after an interruption and it continues where it stopped (generate skips complete scenes, train
# continues from its last finished epoch).
#
#   scripts/train_recipe.sh [DATA_DIR] [STEP]     STEP: all (default), generate or train
#
# Environment: THREADS (default: all cores), EPOCHS (default 8, the shipped run), STOP_AFTER (epochs per invocation, optional).
set -euo pipefail
cd "$(dirname "$0")/.."
data="${1:-out/recipe}"
step="${2:-all}"
bin=target/release/lychee-sim
threads=()
[ -n "${THREADS:-}" ] && threads=(--threads "$THREADS")
scenario=assets/scenarios/paper-mix.toml
cargo build --release --quiet

if [ "$step" = all ] || [ "$step" = generate ]; then
    # Run seeds 101 and 202: both streams are `generate/scene`, apart from eval's `eval/scene`.
    "$bin" generate --scenario "$scenario" --count 200 --seed 202 --jpeg "${threads[@]}" --out "$data/val" --no-progress
    "$bin" generate --scenario "$scenario" --count 1000 --seed 101 --jpeg "${threads[@]}" --out "$data/train" --no-progress
fi

if [ "$step" = all ] || [ "$step" = train ]; then
    resume=()
    [ -f "$data/model/train_state.json" ] && resume=(--resume)
    stop=()
    [ -n "${STOP_AFTER:-}" ] && stop=(--stop-after "$STOP_AFTER")
    [ -n "${THREADS:-}" ] && export RAYON_NUM_THREADS="$THREADS"
    "$bin" train --scenario "$scenario" --preset cpu --epochs "${EPOCHS:-8}" \
        --from-set "$data/train" --val-from-set "$data/val" --out "$data/model" --no-progress "${resume[@]}" "${stop[@]}"
fi
