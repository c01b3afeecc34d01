#!/usr/bin/env bash
# Makes a small certificate authority and the certificates for Zenoh over
# TLS, or mTLS instead of passwords (deploy/README.md, "mTLS"):
#   ca.pem ca.key            the clinic's CA (keep ca.key offline once done)
#   router.pem router.key    the router's; its names (SAN) are what clients connect to
#   ID.pem ID.key            one client identity each (CN=ID: the name the
#                            access-control rules match with cert_common_names)
# Output: $REHAP_TLS_DIR, default deploy/secrets/tls/ (git-ignored; keys 0600).
# An existing CA is reused, so it can be run again to add an identity.
#   deploy/make-certs.sh --router-names DNS:zenoh,IP:192.0.2.10 webapp gateway-rig-1 monitor
set -euo pipefail
names="DNS:zenoh,DNS:localhost,IP:127.0.0.1"
if [ "${1:-}" = "--router-names" ]; then names="$2"; shift 2; fi
dir="${REHAP_TLS_DIR:-$(cd "$(dirname "$0")" && pwd)/secrets/tls}"
umask 077
mkdir -p "$dir"
cd "$dir"
ec=(-newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes)
if [ ! -f ca.pem ]; then
  openssl req -x509 "${ec[@]}" -days 3650 -subj "/CN=Rehap clinic CA" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
    -keyout ca.key -out ca.pem 2>/dev/null
fi
sign() {  # NAME SUBJECT EXTENSIONS...
  local name="$1" subject="$2"; shift 2
  local ext=(); for e in "$@"; do ext+=(-addext "$e"); done
  openssl req "${ec[@]}" -subj "$subject" "${ext[@]}" -keyout "$name.key" -out "$name.csr" 2>/dev/null
  openssl x509 -req -in "$name.csr" -CA ca.pem -CAkey ca.key -CAcreateserial -days 825 \
    -copy_extensions copy -out "$name.pem" 2>/dev/null
  rm -f "$name.csr"
  echo "make-certs: $dir/$name.pem"
}
[ -f router.pem ] || sign router "/CN=zenoh" "subjectAltName=$names" "extendedKeyUsage=serverAuth"
for id in "$@"; do
  [[ "$id" =~ ^[A-Za-z0-9][A-Za-z0-9._-]*$ ]] || { echo "make-certs: bad identity name '$id'" >&2; exit 2; }
  [ -f "$id.pem" ] || sign "$id" "/CN=$id" "extendedKeyUsage=clientAuth"
done
