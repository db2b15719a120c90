#!/usr/bin/env bash
# The training-box pilot of a learned model (issue "The paper's Table 1 in simulation", deliver 2): the first
# TRAIN aimed scenes of the recipe's training set and the first VAL of its validation set (folders of links, so
# nothing is copied), then `train --model MODEL --box-width-m W` for each width W (boxes W × W × 2W) for EPOCHS
# epochs, and the best validation F1 of each. Every run resumes: re-run the script after an interruption.
#
#   scripts/box_size_pilot.sh MODEL RECIPE_DIR OUT_DIR
#
# Environment: WIDTHS (default "0.02 0.03 0.04 0.06 0.08"), TRAIN (300), VAL (100), EPOCHS (4), THREADS (1),
# BIN (default target/release/lychee-sim), EXTRA (more `train` options, e.g. "--head-level 1" for TR3D), TAG
# (appended to each run's folder name, e.g. "-level1").
set -euo pipefail
cd "$(dirname "$0")/.."
model="$1" recipe="$2" out="$3"
bin="${BIN:-target/release/lychee-sim}"
widths="${WIDTHS:-0.02 0.03 0.04 0.06 0.08}"
scenario=assets/scenarios/paper-mix.toml
export RAYON_NUM_THREADS="${THREADS:-1}"

# A set of the first N scenes of SET the robot aimed at (scene.json's aim.aimed), as links.
subset() {
    local set="$1" n="$2" dest="$3"
    [ -d "$dest/scenes" ] && return
    mkdir -p "$dest/scenes.partial"
    local k=0
    for scene in "$set"/scenes/*/; do
        grep -q '"aimed": true' "$scene/scene.json" 2>/dev/null || continue
        ln -s "$(realpath "$scene")" "$dest/scenes.partial/$(basename "$scene")"
        k=$((k + 1))
        [ "$k" -ge "$n" ] && break
    done
    mv "$dest/scenes.partial" "$dest/scenes"
}
subset "$recipe/train" "${TRAIN:-300}" "$out/train"
subset "$recipe/val" "${VAL:-100}" "$out/val"

for w in $widths; do
    run="$out/$model-w$w${TAG:-}"
    resume=()
    [ -f "$run/train_state.json" ] && resume=(--resume)
    "$bin" train --scenario "$scenario" --model "$model" --preset cpu --box-width-m "$w" --epochs "${EPOCHS:-4}" \
        --from-set "$out/train" --val-from-set "$out/val" --out "$run" --no-progress ${EXTRA:-} "${resume[@]}" 2>&1 \
        | grep -E "positives/box|best epoch" | tail -2 | sed "s/^/w=$w: /"
done
