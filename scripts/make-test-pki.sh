#!/usr/bin/env bash
# Makes a test certificate authority and one certificate per principal, for
# the secure mode's mutual TLS (never for a real deployment: the keys are
# unprotected files).
#
#   scripts/make-test-pki.sh DIR [PRINCIPAL ...]
#
# writes DIR/ca.pem (the CA every peer trusts), and DIR/<principal>.pem and
# DIR/<principal>.key for each principal (default: car1 station1 rogue
# router). Each certificate's common name is its principal, which Zenoh's
# access control matches; it is valid for localhost and 127.0.0.1 and for
# the hosts named in PTGC_PKI_HOSTS (comma-separated DNS names or IPs).
set -euo pipefail
dir=${1:?usage: make-test-pki.sh DIR [PRINCIPAL ...]}
shift
principals=("$@")
if ((${#principals[@]} == 0)); then
  principals=(car1 station1 rogue router)
fi
mkdir -p "$dir"
cd "$dir"
openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days 30 \
  -subj "/CN=ptgc-test-ca" -keyout ca.key -out ca.pem 2>/dev/null
san="DNS:localhost,IP:127.0.0.1"
IFS=',' read -r -a extra <<<"${PTGC_PKI_HOSTS:-}"
for host in "${extra[@]}"; do
  if [[ $host =~ ^[0-9.]+$ ]]; then san+=",IP:$host"; else san+=",DNS:$host"; fi
done
for name in "${principals[@]}"; do
  openssl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes \
    -subj "/CN=$name" -keyout "$name.key" -out "$name.csr" 2>/dev/null
  openssl x509 -req -in "$name.csr" -CA ca.pem -CAkey ca.key -CAcreateserial -days 30 \
    -extfile <(printf 'subjectAltName=%s\nextendedKeyUsage=serverAuth,clientAuth\n' "$san") \
    -out "$name.pem" 2>/dev/null
  rm "$name.csr"
done
rm -f ca.srl
echo "make-test-pki: CA and certificates for ${principals[*]} in $dir"
