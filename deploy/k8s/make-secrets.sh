#!/usr/bin/env bash
# Makes the files the overlays' secretGenerators read, offline, with openssl:
#   ca/ca.pem, ca/ca.key         one CA for every workspace (its key stays here, never in a
#                                Secret)
#   overlays/NAME/secrets/
#     tls.crt, tls.key           the server's certificate, signed by the CA, for localhost and
#                                127.0.0.1 (its exec probes) and its Service's names
#                                (SERVICE, SERVICE.NAMESPACE, SERVICE.NAMESPACE.svc,
#                                SERVICE.NAMESPACE.svc.CLUSTER_DOMAIN)
#     tokens                     `admin TOKEN` and `query TOKEN` (reach-server --token-file)
#     query-token                the query token alone, no newline (RLGP_TOKEN of the bench)
#     ca.pem                     a copy of the CA's certificate
# for each overlay named (default: every folder in overlays/). SERVICE is the overlay's
# namePrefix followed by the name of base/service.yaml, NAMESPACE its namespace; both are read
# from the files. Files already there are kept (remove a folder to make new ones); ca/ and
# overlays/*/secrets/ are git-ignored (.gitignore beside this script).
#
#   deploy/k8s/make-secrets.sh [NAME...]       CLUSTER_DOMAIN (default cluster.local)
#
# Exit 0 when every file is there; 1 with one `make-secrets: FAILED: ...` line otherwise.
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
cd "$HERE"
fail() { echo "make-secrets: FAILED: $*" >&2; exit 1; }
command -v openssl >/dev/null 2>&1 || fail "openssl not found (apt-get install -y openssl)"
CLUSTER_DOMAIN=${CLUSTER_DOMAIN:-cluster.local}
umask 077
log=$(mktemp)
trap 'rm -f "$log"' EXIT
ossl() { openssl "$@" >>"$log" 2>&1 || fail "openssl $1: $(tail -n 1 "$log")"; }

# `key: value` at the top level of a kustomization (no nesting needed for these two keys).
top_key() { sed -n "s/^$1:[[:space:]]*\\([^#[:space:]]*\\).*/\\1/p" "$2" | head -n 1; }
# metadata.name of a one-object manifest.
object_name() { awk '/^metadata:/ { m = 1; next } m && /^  name:/ { print $2; exit } /^[^ #]/ { m = 0 }' "$1"; }

service=$(object_name base/service.yaml)
[ -n "$service" ] || fail "base/service.yaml: no metadata.name"

if [ $# -eq 0 ]; then
  set -- $(cd overlays && for d in */; do [ -f "$d/kustomization.yaml" ] && echo "${d%/}"; done)
fi
[ $# -gt 0 ] || fail "no overlay in $HERE/overlays"

mkdir -p ca
if [ ! -s ca/ca.pem ] || [ ! -s ca/ca.key ]; then
  ossl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days 825 \
    -subj "/CN=r-lgp kubernetes CA" -keyout ca/ca.key -out ca/ca.pem \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign"
fi

for name in "$@"; do
  k="overlays/$name/kustomization.yaml"
  [ -f "$k" ] || fail "no overlay $name ($k is missing)"
  ns=$(top_key namespace "$k")
  prefix=$(top_key namePrefix "$k")
  [ -n "$ns" ] || fail "$k sets no namespace"
  svc="$prefix$service"
  names="DNS:localhost,IP:127.0.0.1,DNS:$svc,DNS:$svc.$ns,DNS:$svc.$ns.svc,DNS:$svc.$ns.svc.$CLUSTER_DOMAIN"
  out="overlays/$name/secrets"
  mkdir -p "$out"
  cp ca/ca.pem "$out/ca.pem"
  if [ ! -s "$out/tls.crt" ] || [ ! -s "$out/tls.key" ]; then
    ossl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -subj "/CN=$svc" \
      -keyout "$out/tls.key" -out "$out/tls.csr"
    printf '%s\n' "basicConstraints=critical,CA:FALSE" "keyUsage=critical,digitalSignature" \
      "extendedKeyUsage=serverAuth" "subjectAltName=$names" >"$out/tls.ext"
    ossl x509 -req -in "$out/tls.csr" -CA ca/ca.pem -CAkey ca/ca.key -CAcreateserial \
      -days 825 -extfile "$out/tls.ext" -out "$out/tls.crt"
    rm -f "$out/tls.csr" "$out/tls.ext"
  fi
  if [ ! -s "$out/tokens" ]; then
    printf 'admin %s\nquery %s\n' "$(openssl rand -hex 32)" "$(openssl rand -hex 32)" \
      >"$out/tokens"
  fi
  query=$(awk '$1 == "query" { print $2; exit }' "$out/tokens")
  [ -n "$query" ] || fail "$out/tokens has no query token"
  printf '%s' "$query" >"$out/query-token"
  echo "$out: tls.crt tls.key tokens query-token ca.pem (certificate for $names)"
done
