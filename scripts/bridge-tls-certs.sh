#!/usr/bin/env bash
# A certificate authority of your own and two certificates it signs, for the bridge's TLS
# listener and for a remote client (docs/realtime.md, "Securing the bridge"):
#   DIR/ca.crt                  the CA both sides trust (ca.key: keep it off the robot cell)
#   DIR/bridge.crt, bridge.key  the bridge's listener
#   DIR/client.crt, client.key  a remote client (mutual TLS: the bridge refuses others)
# Usage: scripts/bridge-tls-certs.sh DIR [HOSTNAME]   (HOSTNAME: the bridge's, default localhost)
set -euo pipefail
dir=${1:?usage: bridge-tls-certs.sh DIR [HOSTNAME]}
host=${2:-localhost}
mkdir -p "$dir"
cd "$dir"
key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1.key" 2>/dev/null; }
key ca
openssl req -x509 -new -key ca.key -days 3650 -subj "/CN=servoloop cell CA" -out ca.crt \
  -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign"
for name in bridge client; do
  key "$name"
  openssl req -new -key "$name.key" -subj "/CN=$name" -out "$name.csr"
  printf 'subjectAltName=DNS:%s,DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n' \
    "$host" > "$name.ext"
  openssl x509 -req -in "$name.csr" -CA ca.crt -CAkey ca.key -CAcreateserial -days 825 \
    -extfile "$name.ext" -out "$name.crt" 2>/dev/null
  rm "$name.csr" "$name.ext"
done
chmod 600 ./*.key
