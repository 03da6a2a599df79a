#!/usr/bin/env bash
# Makes the secrets compose.yaml reads: a CA (secrets/ca.pem, its key secrets/ca.key), a server
# certificate for localhost (the health check) and the servers' service names (secrets/tls.crt,
# secrets/tls.key), an admin and a query token (secrets/tokens), and .env with the query token
# for the bench workers and the tools (RLGP_QUERY_TOKEN). Files already there are kept; remove
# secrets/ and .env to make new ones. The files the containers read are owned by the image's
# user (10001) when run as root, as rootful podman needs (rootless: `podman unshare chown
# 10001:10001 secrets/*`).
set -euo pipefail
cd "$(dirname "$0")"
fail() { echo "make-secrets: FAILED: $*" >&2; exit 1; }
command -v openssl >/dev/null 2>&1 || fail "openssl not found (apt-get install -y openssl)"
umask 077
mkdir -p secrets
log=$(mktemp)
trap 'rm -f "$log"' EXIT
ossl() { openssl "$@" >>"$log" 2>&1 || fail "openssl $1: $(tail -n 1 "$log")"; }
# Every name a client dials: the health check inside each container, the services on the
# compose network, and the ports published on the host's loopback.
names="DNS:localhost,IP:127.0.0.1"
for service in $(sed -n 's/^  \(reach-[a-z0-9-]*\):$/\1/p' compose.yaml); do
  names="$names,DNS:$service"
done
if [ ! -s secrets/ca.pem ]; then
  ossl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days 825 \
    -subj "/CN=rlgp compose CA" -keyout secrets/ca.key -out secrets/ca.pem \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign"
fi
if [ ! -s secrets/tls.crt ]; then
  ossl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -subj "/CN=reach-server" \
    -keyout secrets/tls.key -out secrets/tls.csr
  printf '%s\n' "basicConstraints=critical,CA:FALSE" "keyUsage=critical,digitalSignature" \
    "extendedKeyUsage=serverAuth" "subjectAltName=$names" >secrets/tls.ext
  ossl x509 -req -in secrets/tls.csr -CA secrets/ca.pem -CAkey secrets/ca.key -CAcreateserial \
    -days 825 -extfile secrets/tls.ext -out secrets/tls.crt
  rm -f secrets/tls.csr secrets/tls.ext
fi
if [ ! -s secrets/tokens ]; then
  printf 'admin %s\nquery %s\n' "$(openssl rand -hex 32)" "$(openssl rand -hex 32)" >secrets/tokens
fi
query=$(awk '$1 == "query" { print $2; exit }' secrets/tokens)
[ -n "$query" ] || fail "secrets/tokens has no query token"
printf 'RLGP_QUERY_TOKEN=%s\n' "$query" >.env
chmod 0400 secrets/ca.pem secrets/tls.crt secrets/tls.key secrets/tokens
if [ "$(id -u)" = 0 ]; then
  chown 10001:10001 secrets/ca.pem secrets/tls.crt secrets/tls.key secrets/tokens
fi
echo "secrets/: ca.pem tls.crt tls.key tokens (certificate for $names); .env: RLGP_QUERY_TOKEN"
