#!/usr/bin/env bash
# The whole analysis on a simulated subject, with no device attached: a calibration session,
# identification of the subject's SESC, validation on a separate session against the literature
# models, and the 15 Hz CoM of that session. Output files go to the folder given (demo-out).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-demo-out}
cargo build --release --quiet
SESC=target/release/sesc
mkdir -p "$OUT"
run() { echo; echo "\$ ${*/#target\/release\//}"; "$@"; }
run $SESC simulate --seed 1 -o "$OUT/calib.jsonl.zst" --truth "$OUT/calib-truth.json"
run $SESC simulate --seed 2 --subject-seed 1 -o "$OUT/session.jsonl.zst" --truth "$OUT/session-truth.json"
run $SESC identify "$OUT/calib.jsonl.zst" -o "$OUT/subject.json"
run $SESC validate "$OUT/session.jsonl.zst" --profile "$OUT/subject.json" --model winter --model deleva
run $SESC replay "$OUT/session.jsonl.zst" --profile "$OUT/subject.json" -o "$OUT/com.jsonl"
echo; echo "first CoM lines of $OUT/com.jsonl:"; head -n 3 "$OUT/com.jsonl"
