#!/usr/bin/env bash
# Builds the R-LGP image (deploy/container/Containerfile) on a machine that can pull no image and
# smoke-tests it: a server over TLS with tokens, health SERVING, one `lgp plan` from the host, a
# call without a token refused, SIGTERM exits 0, the library kept on its volume, the image under
# 100 MB. Run as root from anywhere: bash deploy/container/build-and-smoke.sh
#
# Phases (each timed, the times printed at the end and written to
# target/deploy-container/times.txt, with each phase's log beside it):
#   base   debootstrap a Debian bookworm root with gcc, libc6-dev and CA certificates, add the
#          host's Rust toolchain (rustc 1.95) and import it as the builder image; skipped when
#          that image exists.
#   build  podman build of the image (release build of reach-server, reach-probe and lgp inside
#          it; crates fetched with --network host, kept in a build cache).
#   smoke  the test above, on a port of 127.0.0.1 only.
#
# Settings (environment): RLGP_IMAGE (default localhost/rlgp:dev), RLGP_SMOKE_PORT (default: a
# free port), RLGP_LGP (the host's lgp; default target/release/lgp, built if missing),
# RLGP_REBUILD_BASE=1 (make the builder image again).
# Exit 0 when all passed; otherwise 1 with one `build-and-smoke: FAILED: ...` line on stderr.
set -Eeuo pipefail

HERE=$(cd "$(dirname "$0")" && pwd)
REPO=$(cd "$HERE/../.." && pwd)
IMAGE=${RLGP_IMAGE:-localhost/rlgp:dev}
LOGS=$REPO/target/deploy-container
# Bounds (seconds) of the phases' long commands.
BASE_TIMEOUT=1200
BUILD_TIMEOUT=3600
HEALTH_TIMEOUT=120
PLAN_TIMEOUT=300
STOP_TIMEOUT=30
# The runtime image must stay under this (bytes).
MAX_IMAGE_BYTES=100000000
# The server's user in the image (Containerfile: USER).
IMAGE_UID=10001

fail() {
  echo "build-and-smoke: FAILED: $*" >&2
  exit 1
}
trap 'rc=$?; fail "line $LINENO: \`$BASH_COMMAND\` exited $rc"' ERR

[ "$(id -u)" = 0 ] || fail "run as root (apt-get and rootful podman)"
mkdir -p "$LOGS"
TMP=$(mktemp -d /tmp/rlgp-container.XXXXXX)
CTR=rlgp-smoke-$$
VOL=rlgp-smoke-$$-db
cleanup() {
  set +e
  podman rm -f -t 0 "$CTR" "$CTR-again" >/dev/null 2>&1
  podman volume rm -f "$VOL" >/dev/null 2>&1
  rm -rf "$TMP"
}
trap cleanup EXIT

# --- what this machine needs ------------------------------------------------------------------
missing=()
for tool in podman runc debootstrap openssl; do
  command -v "$tool" >/dev/null 2>&1 || missing+=("$tool")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "== installing ${missing[*]}"
  { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq podman runc \
      debootstrap openssl; } >"$LOGS/apt.log" 2>&1 \
    || fail "apt-get install podman runc debootstrap openssl failed: see $LOGS/apt.log"
fi
# podman's default runtime (crun) and default ulimits fail here (../shared/deploy/FACTS.md).
cat >"$TMP/containers.conf" <<'EOF'
[containers]
default_ulimits = []

[engine]
runtime = "runc"
EOF
export CONTAINERS_CONF=$TMP/containers.conf
podman() { command podman --runtime runc "$@"; }

command -v rustc >/dev/null 2>&1 || fail "rustc not found: the builder image takes the host's Rust 1.95 toolchain"
RUST_VERSION=$(rustc --version | awk '{print $2}')
case $RUST_VERSION in
  1.95.*) ;;
  *) fail "the host's rustc is $RUST_VERSION; the build needs 1.95 (rustup toolchain install 1.95.0)" ;;
esac
BUILDER=localhost/rlgp-rust:$RUST_VERSION-bookworm

declare -A SECONDS_OF
phase_start() {
  PHASE=$1
  PHASE_T0=$(date +%s)
  echo "== $PHASE"
}
phase_end() {
  SECONDS_OF[$PHASE]="$(($(date +%s) - PHASE_T0)) s${1:+ ($1)}"
  echo "   $PHASE: ${SECONDS_OF[$PHASE]}"
}

# --- base: the builder image from debootstrap and the host's toolchain --------------------------
phase_start base
if [ "${RLGP_REBUILD_BASE:-0}" != 1 ] && podman image exists "$BUILDER"; then
  phase_end "cached: $BUILDER exists"
else
  ROOTFS=$TMP/rootfs
  timeout "$BASE_TIMEOUT" debootstrap --variant=minbase --include=gcc,libc6-dev,ca-certificates \
    bookworm "$ROOTFS" >"$LOGS/debootstrap.log" 2>&1 \
    || fail "debootstrap bookworm failed: see $LOGS/debootstrap.log"
  # The toolchain's compiler, cargo, their libraries and the x86_64 standard library (not its
  # documentation or other targets).
  SYSROOT=$(rustc --print sysroot)
  TARGET_LIB=lib/rustlib/x86_64-unknown-linux-gnu
  [ -x "$SYSROOT/bin/cargo" ] || fail "no cargo in the toolchain at $SYSROOT"
  install -d "$ROOTFS/usr/local/rust/bin" "$ROOTFS/usr/local/rust/$TARGET_LIB"
  cp -a "$SYSROOT/bin/rustc" "$SYSROOT/bin/cargo" "$ROOTFS/usr/local/rust/bin/"
  cp -a "$SYSROOT"/lib/*.so* "$ROOTFS/usr/local/rust/lib/"
  cp -a "$SYSROOT/$TARGET_LIB/." "$ROOTFS/usr/local/rust/$TARGET_LIB/"
  rm -rf "$ROOTFS"/var/cache/apt/archives/*.deb "$ROOTFS"/var/lib/apt/lists/*
  tar -C "$ROOTFS" -c . \
    | podman import \
        --change 'ENV PATH=/usr/local/rust/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
        --change 'ENV LANG=C.UTF-8' \
        - "$BUILDER" >"$LOGS/import.log" 2>&1 \
    || fail "podman import of the builder root failed: see $LOGS/import.log"
  rm -rf "$ROOTFS"
  podman run --rm --network none "$BUILDER" sh -c 'rustc --version && cargo --version && cc --version | head -1' \
    >>"$LOGS/import.log" 2>&1 || fail "the builder image cannot run rustc, cargo and cc: see $LOGS/import.log"
  phase_end "debootstrap and import"
fi

# --- build ----------------------------------------------------------------------------------------
phase_start build
# The build trusts what the host trusts (a machine that reaches crates.io through a proxy with a
# CA of its own has it there), without baking it into an image.
HOST_CA_BUNDLE=/etc/ssl/certs/ca-certificates.crt
CA_MOUNT=()
[ -s "$HOST_CA_BUNDLE" ] && CA_MOUNT=(-v "$HOST_CA_BUNDLE:/etc/ssl/certs/ca-certificates.crt:ro")
timeout "$BUILD_TIMEOUT" podman build --format docker --network host "${CA_MOUNT[@]}" \
  --build-arg "BUILDER=$BUILDER" \
  -f "$HERE/Containerfile" --ignorefile "$HERE/.containerignore" \
  -t "$IMAGE" "$REPO" >"$LOGS/build.log" 2>&1 \
  || fail "podman build failed: see $LOGS/build.log ($(tail -n 1 "$LOGS/build.log"))"
SIZE=$(podman image inspect --format '{{.Size}}' "$IMAGE")
SIZE_MB=$(awk -v b="$SIZE" 'BEGIN { printf "%.1f", b / 1e6 }')
phase_end "image $IMAGE, $SIZE_MB MB"

# --- smoke ----------------------------------------------------------------------------------------
phase_start smoke
[ "$SIZE" -lt "$MAX_IMAGE_BYTES" ] || fail "the image is $SIZE_MB MB, not under 100 MB"
[ "$(podman image inspect --format '{{.Config.User}}' "$IMAGE")" = "$IMAGE_UID:$IMAGE_UID" ] \
  || fail "the image does not run as $IMAGE_UID:$IMAGE_UID"
podman image inspect --format '{{json .Config.Healthcheck}}' "$IMAGE" | grep -q reach-probe \
  || fail "the image has no HEALTHCHECK running reach-probe (built without --format docker?)"

LGP=${RLGP_LGP:-$REPO/target/release/lgp}
if [ ! -x "$LGP" ]; then
  echo "   building the host's lgp (cargo build --release -p lgp-client)"
  (cd "$REPO" && timeout "$BUILD_TIMEOUT" cargo build --release -p lgp-client) >"$LOGS/lgp-build.log" 2>&1 \
    || fail "cargo build --release -p lgp-client failed: see $LOGS/lgp-build.log"
fi
PORT=${RLGP_SMOKE_PORT:-$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')}

# A test CA and a server certificate for localhost and 127.0.0.1, made now; two tokens.
openssl_quiet() { openssl "$@" >>"$LOGS/openssl.log" 2>&1 || fail "openssl $1 failed: see $LOGS/openssl.log"; }
: >"$LOGS/openssl.log"
openssl_quiet req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days 1 \
  -subj "/CN=rlgp smoke test CA" -keyout "$TMP/ca.key" -out "$TMP/ca.pem" \
  -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign"
openssl_quiet req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes \
  -subj "/CN=localhost" -keyout "$TMP/server.key" -out "$TMP/server.csr"
printf '%s\n' "basicConstraints=critical,CA:FALSE" "keyUsage=critical,digitalSignature" \
  "extendedKeyUsage=serverAuth" "subjectAltName=DNS:localhost,IP:127.0.0.1" >"$TMP/server.ext"
openssl_quiet x509 -req -in "$TMP/server.csr" -CA "$TMP/ca.pem" -CAkey "$TMP/ca.key" \
  -CAcreateserial -days 1 -extfile "$TMP/server.ext" -out "$TMP/server.pem"
ADMIN_TOKEN=$(openssl rand -hex 32)
QUERY_TOKEN=$(openssl rand -hex 32)
SECRETS=$TMP/secrets
install -d -m 0700 "$SECRETS"
cp "$TMP/server.pem" "$SECRETS/tls.crt"
cp "$TMP/server.key" "$SECRETS/tls.key"
cp "$TMP/ca.pem" "$SECRETS/ca.pem"
printf 'admin %s\nquery %s\n' "$ADMIN_TOKEN" "$QUERY_TOKEN" >"$SECRETS/tokens"
chmod 0400 "$SECRETS"/*
chown -R "$IMAGE_UID:$IMAGE_UID" "$SECRETS"

podman volume create "$VOL" >/dev/null
run_server() {
  podman run -d --name "$1" --read-only --cap-drop all --security-opt no-new-privileges \
    -p "127.0.0.1:$PORT:50051" \
    -v "$VOL:/var/lib/reach-server" -v "$SECRETS:/run/secrets:ro" \
    "$IMAGE" >"$LOGS/run.log" 2>&1 || fail "podman run $IMAGE failed: $(tail -n 1 "$LOGS/run.log")"
}
# Health through the image's HEALTHCHECK (reach-probe inside the container, over TLS).
wait_healthy() {
  local deadline=$(($(date +%s) + HEALTH_TIMEOUT))
  until podman healthcheck run "$1" >/dev/null 2>&1; do
    if [ "$(podman inspect --format '{{.State.Running}}' "$1")" != true ]; then
      podman logs "$1" >"$LOGS/server.log" 2>&1
      fail "the server exited before it was healthy: $(tail -n 1 "$LOGS/server.log")"
    fi
    [ "$(date +%s)" -lt "$deadline" ] || fail "health not SERVING within $HEALTH_TIMEOUT s"
    sleep 1
  done
}
stop_server() {
  # (podman says on stderr that it has no systemd timer of the health check to remove: harmless.)
  timeout $((STOP_TIMEOUT + 10)) podman stop -t "$STOP_TIMEOUT" "$1" >"$LOGS/stop.log" 2>&1 \
    || fail "podman stop $1 failed: $(tail -n 1 "$LOGS/stop.log")"
  podman logs "$1" >"$LOGS/$2" 2>&1
  local code
  code=$(podman inspect --format '{{.State.ExitCode}}' "$1")
  [ "$code" = 0 ] || fail "after SIGTERM the server exited $code, not 0: see $LOGS/$2"
  grep -q 'SIGTERM received' "$LOGS/$2" || fail "the server's log does not say SIGTERM received: see $LOGS/$2"
}

T_START=$(date +%s)
run_server "$CTR"
[ "$(podman inspect --format '{{.HostConfig.ReadonlyRootfs}}' "$CTR")" = true ] || fail "the root file system is not read-only"
wait_healthy "$CTR"
echo "   health SERVING after $(($(date +%s) - T_START)) s"

# One plan from the host over TLS with the query token, verified.
SERVER=https://127.0.0.1:$PORT
PLAN_OUT=$TMP/plan
(cd "$REPO" && RLGP_TLS_CA=$TMP/ca.pem RLGP_TOKEN=$QUERY_TOKEN timeout "$PLAN_TIMEOUT" \
  "$LGP" plan scenarios/pick_place.toml --server "$SERVER" --out "$PLAN_OUT") >"$LOGS/plan.log" 2>&1 \
  || fail "lgp plan --server $SERVER failed (exit $?): $(tail -n 1 "$LOGS/plan.log")"
grep -q '"status": "solved"' "$PLAN_OUT/plan.json" && grep -q '"success": true' "$PLAN_OUT/plan.json" \
  || fail "plan.json is not a solved, verified plan: see $LOGS/plan.log"
(cd "$REPO" && timeout "$PLAN_TIMEOUT" "$LGP" verify "$PLAN_OUT/plan.json" --scenario scenarios/pick_place.toml) \
  >>"$LOGS/plan.log" 2>&1 || fail "lgp verify rejects the plan: see $LOGS/plan.log"
cp "$PLAN_OUT/plan.json" "$LOGS/plan.json"
echo "   $(grep '^plan verified' "$LOGS/plan.log")"

# Without a token: refused.
if (cd "$REPO" && RLGP_TLS_CA=$TMP/ca.pem RLGP_TOKEN='' timeout "$PLAN_TIMEOUT" \
  "$LGP" plan scenarios/pick_place.toml --server "$SERVER" --out "$TMP/plan-no-token") >"$LOGS/no-token.log" 2>&1; then
  fail "a plan without a token was answered"
fi
grep -qi 'unauthenticated' "$LOGS/no-token.log" \
  || fail "a call without a token failed, but not as UNAUTHENTICATED: $(tail -n 1 "$LOGS/no-token.log")"
echo "   without a token: UNAUTHENTICATED"

# SIGTERM: drained, flushed, exit 0.
stop_server "$CTR" server.log
echo "   podman stop (SIGTERM): exit 0"

# The library is on the volume: a new container on it restores the graph instead of building it.
run_server "$CTR-again"
wait_healthy "$CTR-again"
stop_server "$CTR-again" server-again.log
grep -q 'graph restored from the db' "$LOGS/server-again.log" \
  || fail "a new container on the same volume did not restore the graph: see $LOGS/server-again.log"
echo "   a new container on the volume restored the graph; exit 0"
phase_end "port 127.0.0.1:$PORT"

{
  echo "image $IMAGE: $SIZE bytes ($SIZE_MB MB)"
  for p in base build smoke; do echo "$p: ${SECONDS_OF[$p]}"; done
} | tee "$LOGS/times.txt"
echo "build-and-smoke: passed"
