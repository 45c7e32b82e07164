#!/usr/bin/env bash
# Soak test of `fovea daemon` (issue 12; not CI): the bundled 640x480 recording replayed at
# full speed (lossless: every frame processed) with rolling recording under a small byte
# budget (segments close and are deleted all the time), a reload every RELOAD_EVERY seconds
# that alternates between two view sets, for DURATION seconds. Prints the daemon's RSS and
# open file descriptors at start and at every reload (they should stay flat), the frames in
# and out, and every drop counter (lossless replay: the queue drops none; the recorder's
# bounded channel may drop, counted). Exit 1 if the daemon did not exit 0 on SIGTERM, or if a
# reload was rejected.
#
#     scripts/soak-daemon.sh                        # 30 minutes, reload every minute
#     DURATION=150 RELOAD_EVERY=20 FOVEA_BIN=target/debug/fovea scripts/soak-daemon.sh
set -euo pipefail
cd "$(dirname "$0")/.."
DURATION=${DURATION:-1800}
RELOAD_EVERY=${RELOAD_EVERY:-60}
BIN=${FOVEA_BIN:-target/release/fovea}
if [ ! -x "$BIN" ]; then
    cargo build --release --bin fovea
fi
work=$(mktemp -d)
pid=
cleanup() {
    if [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null; then kill -KILL "$pid" || true; fi
    rm -rf "$work"
}
trap cleanup EXIT
cat > "$work/views-a.ron" <<'RON'
ViewConfig(views: [(kind: Fovea(size: Some(64))), (kind: Polar(rings: Some(32), sectors: Some(64)))])
RON
cat > "$work/views-b.ron" <<'RON'
ViewConfig(views: [(kind: Fovea(size: Some(48)))])
RON
cp "$work/views-a.ron" "$work/views.ron"
cat > "$work/fovea.ron" <<RON
DaemonConfig(
    stats_interval_s: 10.0,
    cameras: [(
        name: "soak",
        source: "replay:$PWD/recordings/sim-waf-checkerboard-640x480.mcap",
        calibration: "$PWD/calib/example-waf.ron",
        views: Some("views.ron"),
        realtime: false,
        record: Some((dir: "$work/rec", segment_mb: 4, budget_mb: 16)),
    )],
)
RON
"$BIN" daemon --check --config "$work/fovea.ron" >/dev/null
"$BIN" daemon --config "$work/fovea.ron" 2> "$work/daemon.log" &
pid=$!
sample() {
    local rss fds
    rss=$(awk '/^VmRSS/ {print $2}' "/proc/$pid/status")
    fds=$(ls "/proc/$pid/fd" | wc -l)
    printf '%8s s  RSS %7s KiB  fds %4s  %s\n' "$1" "$rss" "$fds" "$2"
}
sleep 5
echo "soak: $BIN, ${DURATION} s, reload every ${RELOAD_EVERY} s, pid $pid"
sample 5 "start (after 5 s warm-up)"
start=$(date +%s)
reloads=0
while :; do
    now=$(date +%s)
    left=$((start + DURATION - now))
    [ "$left" -le 0 ] && break
    sleep $((left < RELOAD_EVERY ? left : RELOAD_EVERY))
    [ $(( $(date +%s) - start )) -ge "$DURATION" ] && break
    reloads=$((reloads + 1))
    if [ $((reloads % 2)) -eq 1 ]; then cp "$work/views-b.ron" "$work/views.ron"; else cp "$work/views-a.ron" "$work/views.ron"; fi
    kill -HUP "$pid"
    sleep 1
    sample $(( $(date +%s) - start + 5 )) "after reload $reloads"
done
sample $(( $(date +%s) - start + 5 )) "end"
kill -TERM "$pid"
code=0
wait "$pid" || code=$?
pid=
echo "soak: exit code $code after SIGTERM"
echo "soak: reloads sent $reloads, applied $(grep -c 'reloaded: ' "$work/daemon.log" || true), rejected $(grep -c 'reload rejected' "$work/daemon.log" || true)"
grep 'camera soak: stopped\.' "$work/daemon.log" | sed 's/^.*camera soak: /soak: final: /'
grep 'frames recorded in' "$work/daemon.log" | sed 's/^.*camera soak: /soak: recording: /'
echo "soak: segments left $(ls "$work/rec" | grep -c '\.mcap$'), $(du -sh "$work/rec" | cut -f1)"
rejected=$(grep -c 'reload rejected' "$work/daemon.log" || true)
[ "$code" -eq 0 ] && [ "$rejected" -eq 0 ]
