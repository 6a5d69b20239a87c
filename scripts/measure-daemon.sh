#!/usr/bin/env bash
# The daemon's CPU and memory at live rates: starts the real binary on the simulated subject
# (real time, default configuration otherwise: calibration starts by itself), optionally with K
# `sesc watch --json` clients, lets it run, samples /proc, then SIGTERM and checks exit 0.
#
#   scripts/measure-daemon.sh [-s SECONDS] [-k CLIENTS] [-w WARMUP_S] [-b SESC_BINARY]
#
# Defaults: 60 s, 0 clients, 3 s warm-up (the source simulates its first session in memory
# before streaming; that start-up is not measured), binary
# ${SESC_BIN:-${CARGO_TARGET_DIR:-target}/release/sesc}. Build it first with
# `cargo build --release`. Everything lives in a temporary directory, removed at the end.
set -euo pipefail

seconds=60
clients=0
warmup=3
bin="${SESC_BIN:-${CARGO_TARGET_DIR:-target}/release/sesc}"
while getopts "s:k:w:b:h" opt; do
    case "$opt" in
        s) seconds="$OPTARG" ;;
        k) clients="$OPTARG" ;;
        w) warmup="$OPTARG" ;;
        b) bin="$OPTARG" ;;
        *) sed -n '2,11p' "$0"; exit 2 ;;
    esac
done
[[ -x "$bin" ]] || { echo "measure-daemon: no executable $bin (cargo build --release)" >&2; exit 2; }

tmp="$(mktemp -d)"
pid=""
watchers=()
cleanup() {
    for w in "${watchers[@]}"; do kill "$w" 2>/dev/null || true; done
    if [[ -n "$pid" ]] && kill -0 "$pid" 2>/dev/null; then kill -KILL "$pid" 2>/dev/null || true; fi
    rm -rf "$tmp"
}
trap cleanup EXIT

cat >"$tmp/sescd.toml" <<EOF
[daemon]
state_dir = "$tmp/state"
watchdog = false
[server]
socket = "$tmp/sescd.sock"
[source]
kind = "simulated"
speed = 1.0
EOF

"$bin" daemon --config "$tmp/sescd.toml" 2>"$tmp/daemon.log" &
pid=$!
for _ in $(seq 200); do
    [[ -S "$tmp/sescd.sock" ]] && break
    kill -0 "$pid" 2>/dev/null || { cat "$tmp/daemon.log" >&2; echo "measure-daemon: the daemon died" >&2; exit 1; }
    sleep 0.1
done
[[ -S "$tmp/sescd.sock" ]] || { echo "measure-daemon: no socket after 20 s" >&2; exit 1; }

for i in $(seq 1 "$clients"); do
    "$bin" watch --socket "$tmp/sescd.sock" --json >"$tmp/watch-$i.jsonl" 2>/dev/null &
    watchers+=($!)
done
sleep "$warmup"

hz="$(getconf CLK_TCK)"
# utime + stime in clock ticks (fields 14 and 15; the name in parentheses may contain spaces)
cpu_ticks() { sed 's/^.*) //' "/proc/$1/stat" | awk '{ print $12 + $13 }'; }
status_kb() { awk -v k="$2:" '$1 == k { print $2 }' "/proc/$1/status"; }
clients_ticks() {
    local sum=0 w
    for w in "${watchers[@]}"; do
        [[ -r /proc/$w/stat ]] && sum=$((sum + $(cpu_ticks "$w")))
    done
    echo "$sum"
}

t0="$(date +%s.%N)"
c0="$(cpu_ticks "$pid")"
w0="$(clients_ticks)"
rss_min=""
rss_max=0
rss_sum=0
n=0
for _ in $(seq 1 "$seconds"); do
    sleep 1
    kill -0 "$pid" 2>/dev/null || { cat "$tmp/daemon.log" >&2; echo "measure-daemon: the daemon died" >&2; exit 1; }
    rss="$(status_kb "$pid" VmRSS)"
    rss_sum=$((rss_sum + rss)); n=$((n + 1))
    ((rss > rss_max)) && rss_max=$rss
    [[ -z "$rss_min" || rss -lt rss_min ]] && rss_min=$rss
done
t1="$(date +%s.%N)"
c1="$(cpu_ticks "$pid")"
w1="$(clients_ticks)"
hwm="$(status_kb "$pid" VmHWM)"
threads="$(status_kb "$pid" Threads)"
lines=0
for i in $(seq 1 "$clients"); do lines=$((lines + $(wc -l <"$tmp/watch-$i.jsonl"))); done

kill -TERM "$pid"
start_stop="$(date +%s.%N)"
rc=0
wait "$pid" || rc=$?
stop_s="$(awk -v a="$start_stop" -v b="$(date +%s.%N)" 'BEGIN { print b - a }')"
pid=""
for w in "${watchers[@]}"; do wait "$w" 2>/dev/null || true; done
watchers=()

awk -v c0="$c0" -v c1="$c1" -v w0="$w0" -v w1="$w1" -v t0="$t0" -v t1="$t1" -v hz="$hz" \
    -v k="$clients" -v n="$n" -v sum="$rss_sum" -v lo="$rss_min" -v hi="$rss_max" -v hwm="$hwm" \
    -v thr="$threads" -v lines="$lines" -v rc="$rc" -v stop="$stop_s" 'BEGIN {
    wall = t1 - t0
    printf "sesc daemon, simulated subject at real time, %d watch clients, %.1f s measured\n", k, wall
    printf "  daemon CPU: %.2f %% of one core (%d ticks at %d Hz)\n", 100 * (c1 - c0) / hz / wall, c1 - c0, hz
    printf "  daemon RSS: mean %.1f MB, min %.1f, max %.1f; VmHWM %.1f MB; %d threads\n", sum / n / 1024, lo / 1024, hi / 1024, hwm / 1024, thr
    if (k > 0) printf "  watch clients: %.2f %% of one core together; %d lines received\n", 100 * (w1 - w0) / hz / wall, lines
    printf "  SIGTERM: exit %d after %.2f s\n", rc, stop
}'
if [[ "$rc" -ne 0 ]]; then
    echo "measure-daemon: the daemon exited with $rc" >&2
    tail -20 "$tmp/daemon.log" >&2
    exit 1
fi
