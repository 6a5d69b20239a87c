#!/usr/bin/env bash
# The daemon on a simulated subject (no device needed): a calibration session, then a second
# session tracked at once with the stored profile, followed live with `sesc watch`; then the
# offline analysis: identification and validation against the literature models; then, if the
# PCL forest is installed, the Kinect path on a rendered depth recording (fakenect).
# Files go to demo-out/ (the store, the session recordings, the offline outputs).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=demo-out
echo "== building sesc (release; the first build on a fresh machine takes several minutes)"
cargo build --release
SESC=target/release/sesc
rm -rf "$OUT"
mkdir -p "$OUT"
run() { echo; echo "\$ ${*/#target\/release\//}"; "$@"; }

echo "== the daemon, live (config/demo.toml: simulated subject at 12x real time)"
"$SESC" daemon --config config/demo.toml > "$OUT/daemon.log" 2>&1 &
DAEMON=$!
trap 'kill "$DAEMON" 2>/dev/null || true' EXIT
for _ in $(seq 100); do [ -S "$OUT/sescd.sock" ] && break; sleep 0.1; done
# the dashboard's line comes just before "listening on"
for _ in $(seq 50); do grep -q "listening on" "$OUT/daemon.log" && break; sleep 0.1; done
if grep -q "dashboard on" "$OUT/daemon.log"; then
    echo "== the dashboard, live while the demo runs: open http://127.0.0.1:8750/#token=demo-token-not-a-secret"
else
    grep "dashboard is NOT served" "$OUT/daemon.log" || echo "(the dashboard did not start: see $OUT/daemon.log)"
fi
echo "\$ sesc watch --socket $OUT/sescd.sock --streams state,quality"
exec 3< <("$SESC" watch --socket "$OUT/sescd.sock" --streams state,quality)
WATCH=$!
idles=0
# until the second session has ended (the subject left twice)
while IFS= read -r line <&3; do
    echo "$line"
    case "$line" in
        *" idle "*|*" idle") idles=$((idles + 1)); if [ "$idles" -ge 2 ]; then break; fi ;;
    esac
done
kill "$WATCH" 2>/dev/null || true
exec 3<&-
run "$SESC" ctl --socket "$OUT/sescd.sock" status
kill -TERM "$DAEMON"
wait "$DAEMON" && echo "sescd stopped cleanly (SIGTERM, exit 0)"
trap - EXIT
echo "session recordings:"; ls -1 "$OUT/state/recordings"

echo; echo "== a guided assessment (docs/assessments.md): quiet standing, eyes open then closed, 30 s each,"
echo "   on the simulated subject that follows the prompts (config/demo-assess.toml, 12x real time)"
"$SESC" daemon --config config/demo-assess.toml > "$OUT/daemon-assess.log" 2>&1 &
DAEMON=$!
trap 'kill "$DAEMON" 2>/dev/null || true' EXIT
for _ in $(seq 100); do [ -S "$OUT/sescd.sock" ] && break; sleep 0.1; done
for _ in $(seq 50); do grep -q "listening on" "$OUT/daemon-assess.log" && break; sleep 0.1; done
if grep -q "dashboard on" "$OUT/daemon-assess.log"; then
    echo "== the same dashboard again (the open page reconnects): its Assessments view shows the prompts and the result"
fi
for _ in $(seq 300); do
    "$SESC" ctl --socket "$OUT/sescd.sock" status 2>/dev/null | grep -q '"tracking"' && break
    sleep 0.1
done
echo "\$ sesc watch --socket $OUT/sescd.sock --streams assessment"
exec 3< <("$SESC" watch --socket "$OUT/sescd.sock" --streams assessment)
WATCH=$!
sleep 0.5
run "$SESC" ctl --socket "$OUT/sescd.sock" assess_start quiet_standing
while IFS= read -r line <&3; do
    echo "$line"
    # after "finished", the store's row: "stored: assessment ID" (or why not)
    case "$line" in *stored*|*cancelled*) break ;; esac
done
kill "$WATCH" 2>/dev/null || true
exec 3<&-
kill -TERM "$DAEMON"
wait "$DAEMON" && echo "sescd stopped cleanly (SIGTERM, exit 0)"
trap - EXIT
run "$SESC" assessments sim-1 --state-dir "$OUT/state"
run "$SESC" assessments sim-1 --state-dir "$OUT/state" --measure romberg.firm.cop.mean_velocity_ML_AND_AP
"$SESC" assessments sim-1 --state-dir "$OUT/state" --json > "$OUT/assessments.json"
echo "every measure of the assessment, with its unit: $OUT/assessments.json"
# the newest assessment's id, and its report: its own recording over its own time range
ASSESSMENT=$(grep -o '"id": [0-9]*' "$OUT/assessments.json" | tail -n 1 | grep -o '[0-9]*$')
run "$SESC" report --assessment "$ASSESSMENT" --state-dir "$OUT/state" -o "$OUT/assessment-report.html"
echo "the report of assessment $ASSESSMENT: $OUT/assessment-report.html"

echo; echo "== the offline analysis"
run "$SESC" simulate --seed 1 -o "$OUT/calib.jsonl.zst" --truth "$OUT/calib-truth.json"
run "$SESC" simulate --seed 2 --subject-seed 1 -o "$OUT/session.jsonl.zst" --truth "$OUT/session-truth.json"
run "$SESC" identify "$OUT/calib.jsonl.zst" -o "$OUT/subject.json"
run "$SESC" validate "$OUT/session.jsonl.zst" --profile "$OUT/subject.json" --model winter --model deleva
run "$SESC" replay "$OUT/session.jsonl.zst" --profile "$OUT/subject.json" -o "$OUT/com.jsonl"
echo; echo "first CoM lines of $OUT/com.jsonl:"; head -n 3 "$OUT/com.jsonl"

echo; echo "== posturography and exports (docs/posturography.md)"
# A 30 s window whose CoM has no tracker stall (a gap > 0.25 s between skeletons): the
# spectral and diffusion descriptors refuse one, by name. The first such window from 10 s on,
# in 10 s steps; without one, 100-130 s and the stall said.
FROM=""
for f in $(seq 10 10 190); do
    if "$SESC" metrics "$OUT/session.jsonl.zst" --from "$f" --to $((f + 30)) --signal com \
        --profile "$OUT/subject.json" --json | grep -q '"errors":{}'; then
        FROM=$f
        break
    fi
done
if [ -n "$FROM" ]; then
    echo "window $FROM-$((FROM + 30)) s: the first 30 s window without a tracker stall, so every descriptor is computed."
    echo "This simulated session moves from posture to posture every few seconds, and so does this"
    echo "window: its descriptors measure those movements (amplitudes of tens of cm), not quiet"
    echo "standing; the quiet-standing measures are the guided assessment's above."
else
    FROM=100
    echo "window 100-130 s: every 30 s window has a tracker stall longer than 0.25 s, so the CoM's"
    echo "spectral and diffusion descriptors are not computed (each says why below)"
fi
TO=$((FROM + 30))
run "$SESC" metrics "$OUT/session.jsonl.zst" --from "$FROM" --to "$TO"
echo; echo "\$ sesc metrics $OUT/session.jsonl.zst --from $FROM --to $TO --signal com --profile $OUT/subject.json --json > $OUT/metrics-com.json"
"$SESC" metrics "$OUT/session.jsonl.zst" --from "$FROM" --to "$TO" --signal com --profile "$OUT/subject.json" --json > "$OUT/metrics-com.json"
echo "every CoM descriptor with its unit: $OUT/metrics-com.json; for example:"
for k in rms_ML mean_velocity_ML_AND_AP confidence_ellipse_area_ML_AND_AP cop_com_distance_rms_ML margin_of_stability_min; do
    value=$(grep -o "\"$k\":[-0-9.e]*" "$OUT/metrics-com.json" | head -n 1 | cut -d: -f2)
    unit=$(grep -o "\"$k\":\"[^\"]*\"" "$OUT/metrics-com.json" | head -n 1 | cut -d'"' -f4)
    printf '  %-36s %10.3f %s\n' "$k" "$value" "$unit"
done
echo "(the window holds posture changes: these are not quiet-standing measures; the assessment's above are)"
run "$SESC" export "$OUT/session.jsonl.zst" --format csv --profile "$OUT/subject.json" -o "$OUT/ticks.csv" --board-csv "$OUT/board.csv"
echo; echo "first lines of $OUT/ticks.csv (cut at 160 characters):"; head -n 3 "$OUT/ticks.csv" | cut -c1-160
run "$SESC" export "$OUT/session.jsonl.zst" --format c3d --profile "$OUT/subject.json" -o "$OUT/session.c3d"
run "$SESC" report "$OUT/session.jsonl.zst" --from "$FROM" --to "$TO" --profile "$OUT/subject.json" -o "$OUT/report.html"

echo; echo "== the Kinect path, without a Kinect (a rendered depth recording through the real driver)"
FOREST="${SESC_FOREST_DIR:-}"
for d in /usr/local/share/sesc/pcl-people-forest ../shared/models/pcl-people-forest; do
    if [ -z "$FOREST" ] && [ -f "$d/forest1-tree_20.txt.bz2" ]; then FOREST="$d"; fi
done
if [ -z "$FOREST" ]; then
    echo "skipped: the PCL body-part forest is not installed (docs/tracker.md says where to get"
    echo "it; then set SESC_FOREST_DIR or install it in /usr/local/share/sesc/pcl-people-forest)"
    exit 0
fi
run "$SESC" render-fakenect "$OUT/depth" --scenario sway --seconds 8
echo; echo "\$ fakenect $OUT/depth sesc record --kinect --forest $FOREST --seconds 6 -o $OUT/kinect.jsonl"
fakenect "$OUT/depth" "$SESC" record --kinect --forest "$FOREST" --seconds 6 -o "$OUT/kinect.jsonl"
run "$SESC" track "$OUT/depth" --forest "$FOREST" -o "$OUT/tracked.jsonl"
