#!/bin/sh
# Install fovea as a systemd service: the binary, its bundled data, the unit, the udev
# rule and (only where none exists) the example config with its calibration.
#
#     cargo build --release && sudo systemd/install.sh
#     sudo systemctl enable --now fovea
#
# Variables: PREFIX (default /usr/local), DESTDIR (stage into a directory, e.g. for a
# package; nothing is reloaded then), FOVEA_BIN (default target/release/fovea).
# Idempotent: run it again after a new build; an existing /etc/fovea/fovea.ron is kept.
set -eu
here=$(cd "$(dirname "$0")/.." && pwd)
PREFIX=${PREFIX:-/usr/local}
DESTDIR=${DESTDIR:-}
bin=${FOVEA_BIN:-$here/target/release/fovea}
if [ ! -x "$bin" ]; then
    echo "install.sh: $bin is not there: run 'cargo build --release' first (or set FOVEA_BIN)" >&2
    exit 1
fi
install -D -m 0755 "$bin" "$DESTDIR$PREFIX/bin/fovea"
# Bundled data: found at run time as <exe dir>/../share/fovea (fovea::data).
install -D -m 0644 "$here/calib/example-waf.ron" "$DESTDIR$PREFIX/share/fovea/calib/example-waf.ron"
install -D -m 0644 "$here/README.md" "$DESTDIR$PREFIX/share/doc/fovea/README.md"
# The unit, pointing at the binary where it was installed.
mkdir -p "$DESTDIR/etc/systemd/system"
sed -e "s|/usr/local/bin/fovea|$PREFIX/bin/fovea|g" \
    -e "s|/usr/local/share/doc/fovea|$PREFIX/share/doc/fovea|g" \
    "$here/systemd/fovea.service" > "$DESTDIR/etc/systemd/system/fovea.service.tmp"
chmod 0644 "$DESTDIR/etc/systemd/system/fovea.service.tmp"
mv "$DESTDIR/etc/systemd/system/fovea.service.tmp" "$DESTDIR/etc/systemd/system/fovea.service"
install -D -m 0644 "$here/systemd/60-fovea.rules" "$DESTDIR/etc/udev/rules.d/60-fovea.rules"
# The config: never replace one that is there.
mkdir -p "$DESTDIR/etc/fovea"
if [ ! -e "$DESTDIR/etc/fovea/fovea.ron" ]; then
    install -m 0644 "$here/systemd/fovea.ron" "$DESTDIR/etc/fovea/fovea.ron"
    install -m 0644 "$here/calib/example-waf.ron" "$DESTDIR/etc/fovea/example-waf.ron"
    echo "install.sh: wrote $DESTDIR/etc/fovea/fovea.ron: edit its camera, calibration and recording"
else
    echo "install.sh: kept the existing $DESTDIR/etc/fovea/fovea.ron"
fi
"$DESTDIR$PREFIX/bin/fovea" daemon --check --config "$DESTDIR/etc/fovea/fovea.ron" ||
    echo "install.sh: the config does not pass the check yet: fix it before starting the service" >&2
if [ -z "$DESTDIR" ] && [ -d /run/systemd/system ]; then
    systemctl daemon-reload
    udevadm control --reload && udevadm trigger --subsystem-match=video4linux || true
    echo "install.sh: installed; start with: systemctl enable --now fovea"
else
    echo "install.sh: installed under '${DESTDIR:-/}' (systemd not running or DESTDIR set: nothing reloaded)"
fi
