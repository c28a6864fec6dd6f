#!/usr/bin/env bash
# Checks the README's two commands the way a new user meets them: on a freshly bootstrapped
# Debian 12 (bookworm, minbase, with only git, ca-certificates, make and sudo added), the project
# cloned from this checkout's HEAD, `make test` and then `make run` run inside it as root.
#
# Usage (as root, on a machine with debootstrap):  tools/debian12_check.sh [DIR]
#   DIR   the root to build (default /tmp/goat-debian12); reused when it already holds a system
# Environment:
#   MIRROR      Debian mirror (default http://deb.debian.org/debian)
#   RUN_PORT    port for the `make run` check (default 8080)
#   SKIP_TEST=1 only the `make run` check
# Writes DIR/root/make-test.log and DIR/root/make-run.log, prints both ctest summaries, and exits
# non-zero when either command fails. It is not part of `make test` (it takes half an hour or more).
set -euo pipefail

root="${1:-/tmp/goat-debian12}"
mirror="${MIRROR:-http://deb.debian.org/debian}"
port="${RUN_PORT:-8080}"
here="$(cd "$(dirname "$0")/.." && pwd)"

[ "$(id -u)" = 0 ] || { echo "debian12_check: run as root (debootstrap and chroot need it)" >&2; exit 2; }
command -v debootstrap >/dev/null || { echo "debian12_check: apt-get install debootstrap" >&2; exit 2; }

mounted=()
cleanup() {
  for ((i = ${#mounted[@]} - 1; i >= 0; i--)); do umount -l "${mounted[i]}" 2>/dev/null || true; done
}
trap cleanup EXIT

if [ ! -x "$root/usr/bin/apt-get" ]; then
  echo "== debootstrap bookworm into $root"
  debootstrap --variant=minbase --include=git,ca-certificates,make,sudo bookworm "$root" "$mirror"
fi

# The package sources of a standard install (main, updates, security).
cat > "$root/etc/apt/sources.list" <<EOF
deb $mirror bookworm main
deb $mirror bookworm-updates main
deb http://deb.debian.org/debian-security bookworm-security main
EOF

# This machine reaches the registries through an egress proxy with its own CA: give the root the
# same certificates, apt settings and npm settings, nothing else.
if compgen -G "/usr/local/share/ca-certificates/*.crt" >/dev/null; then
  mkdir -p "$root/usr/local/share/ca-certificates"
  cp /usr/local/share/ca-certificates/*.crt "$root/usr/local/share/ca-certificates/"
fi
for f in /etc/apt/apt.conf.d/99artifact-registry; do [ -f "$f" ] && cp "$f" "$root/etc/apt/apt.conf.d/"; done
[ -f /root/.npmrc ] && cp /root/.npmrc "$root/root/.npmrc"
printf 'cafile=/etc/ssl/certs/ca-certificates.crt\n' > "$root/etc/npmrc"

for m in proc sys dev dev/pts; do
  mkdir -p "$root/$m"
  case "$m" in
    proc) mount -t proc proc "$root/proc" ;;
    sys) mount --rbind /sys "$root/sys" ;;
    *) mount --bind "/$m" "$root/$m" ;;
  esac
  mounted+=("$root/$m")
done
cp /etc/resolv.conf "$root/etc/resolv.conf" 2>/dev/null || true

in_root() { chroot "$root" /usr/bin/env -i HOME=/root PATH=/usr/sbin:/usr/bin:/sbin:/bin TERM=dumb \
  LANG=C.UTF-8 bash -lc "$1"; }

in_root "update-ca-certificates >/dev/null"
echo "== node in the root: $(in_root 'command -v node && node --version || echo none')"

rm -rf "$root/root/goat-overcooked"
git clone --quiet "$here" "$root/root/goat-overcooked"
echo "== cloned $(git -C "$here" rev-parse --short HEAD) into $root/root/goat-overcooked"

status=0
if [ "${SKIP_TEST:-0}" != 1 ]; then
  echo "== make test (log: $root/root/make-test.log)"
  start=$(date +%s)
  if in_root "cd /root/goat-overcooked && make test" > "$root/root/make-test.log" 2>&1; then
    echo "make test: passed in $(( $(date +%s) - start )) s"
  else
    echo "make test: FAILED after $(( $(date +%s) - start )) s"; status=1
  fi
  grep -E "tests passed|tests failed|Total Test time|EBADENGINE|npm (WARN|ERR)" "$root/root/make-test.log" || true
  echo "node: $(in_root 'node --version')  npm: $(in_root 'npm --version')"
fi

echo "== make run (PORT=$port, log: $root/root/make-run.log)"
in_root "cd /root/goat-overcooked && exec make run PORT=$port" > "$root/root/make-run.log" 2>&1 &
runpid=$!
ok=0
for _ in $(seq 1800); do
  if curl -fsS "http://127.0.0.1:$port/healthz" >/dev/null 2>&1; then ok=1; break; fi
  kill -0 $runpid 2>/dev/null || break
  sleep 1
done
if [ $ok = 1 ]; then
  page="$(curl -fsS "http://127.0.0.1:$port/")"
  agents="$(curl -fsS "http://127.0.0.1:$port/api/lobby" || true)"
  echo "make run: serving http://127.0.0.1:$port/ ($(printf %s "$page" | wc -c) bytes of lobby page)"
  echo "lobby: $agents" | head -c 600; echo
else
  echo "make run: FAILED (no answer on port $port)"; status=1
  tail -20 "$root/root/make-run.log"
fi
pkill -f "goat serve --host 127.0.0.1 --port $port" 2>/dev/null || true
wait $runpid 2>/dev/null || true
exit $status
