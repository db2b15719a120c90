#!/usr/bin/env bash
# Builds and runs every cargo-fuzz target of fuzz/ for a bounded time, then prints one line per target.
#
#   scripts/fuzz.sh [SECONDS_PER_TARGET]      (default 60)
#
# Needs the nightly toolchain and cargo-fuzz (`cargo install cargo-fuzz --locked`). Each target starts from its
# seeds (fuzz/seeds/TARGET, committed), the inputs of earlier runs (fuzz/corpus/TARGET, generated, ignored by
# git) and the crashes already fixed (fuzz/regressions/TARGET, replayed every run). New crashes land in
# fuzz/artifacts/TARGET. Exits 1 when any target crashed (or failed to build or run), 0 otherwise.
set -uo pipefail

SECONDS_PER_TARGET="${1:-60}"
if ! [[ "$SECONDS_PER_TARGET" =~ ^[0-9]+$ ]] || [ "$SECONDS_PER_TARGET" -lt 1 ]; then
    echo "usage: $0 [SECONDS_PER_TARGET]   (a positive whole number, default 60)" >&2
    exit 2
fi
TARGETS=(ply_reader calibration_json scenario_toml detections_json)
FUZZ_DIR="$(cd "$(dirname "${BASH_SOURCE[0]}")/../fuzz" && pwd)"
cd "$FUZZ_DIR" || exit 2

if ! cargo +nightly fuzz build >/dev/null 2>"$FUZZ_DIR/build.log"; then
    cat "$FUZZ_DIR/build.log" >&2
    echo "fuzz: build failed (log above)" >&2
    exit 1
fi

status=0
summary=()
for t in "${TARGETS[@]}"; do
    mkdir -p "corpus/$t" "artifacts/$t"
    dirs=("corpus/$t" "seeds/$t")
    [ -d "regressions/$t" ] && dirs+=("regressions/$t")
    before=$(find "artifacts/$t" -type f | wc -l)
    log="artifacts/$t.log"
    # -rss_limit_mb: a reader that allocates gigabytes for a few bytes of input is a bug too.
    cargo +nightly fuzz run "$t" "${dirs[@]}" -- \
        -max_total_time="$SECONDS_PER_TARGET" -rss_limit_mb=2048 -print_final_stats=1 >"$log" 2>&1
    rc=$?
    after=$(find "artifacts/$t" -type f | wc -l)
    crashes=$((after - before))
    runs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | tail -1 | grep -o '[0-9]*$')
    corpus=$(find "corpus/$t" -type f | wc -l)
    if [ "$rc" -ne 0 ] || [ "$crashes" -ne 0 ]; then
        status=1
        verdict="FAIL (exit $rc; see fuzz/$log and fuzz/artifacts/$t)"
    else
        verdict="ok"
    fi
    summary+=("$(printf '%-17s %6ss  runs %-10s crashes %-3s corpus %-6s %s' "$t" "$SECONDS_PER_TARGET" "${runs:-?}" "$crashes" "$corpus" "$verdict")")
done
printf '%s\n' "${summary[@]}"
exit "$status"
