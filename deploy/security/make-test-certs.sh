#!/usr/bin/env bash
# Test certificates for TLS links between ECUs (zenoh tls/ endpoints): a CA and, for each NAME, a
# certificate and key signed by it, usable both to listen (a router) and to connect (a link with
# mutual TLS: the certificate's common name is NAME).
#
#   deploy/security/make-test-certs.sh OUT_DIR [NAME ...]      (default NAME: router)
#   EXTRA_SANS="IP:192.168.10.2,DNS:ecu-front" deploy/security/make-test-certs.sh out/certs ecu-front
#
# Writes OUT_DIR/ca.pem (give it to every node: root_ca_certificate, --tls-ca) and ca.key, and
# OUT_DIR/NAME.pem and NAME.key per NAME (--tls-certificate, --tls-key). Every certificate names
# NAME, localhost and 127.0.0.1 (zenoh checks the endpoint's host against them), plus EXTRA_SANS.
# For tests only: the keys are unencrypted and the CA's key lies beside them; a vehicle's come
# from the deployment's own PKI.
set -euo pipefail

if [[ $# -lt 1 || $1 == -h || $1 == --help ]]; then
    sed -n '2,13p' "$0" | sed 's/^# \{0,1\}//'
    exit 2
fi
out=$1
shift
names=("$@")
[[ ${#names[@]} -gt 0 ]] || names=(router)
# Long enough for a test run, short enough that nobody mistakes these for real ones.
days=${CERT_DAYS:-30}

for name in "${names[@]}"; do
    if [[ ! $name =~ ^[A-Za-z0-9][A-Za-z0-9_.-]*$ ]]; then
        echo "make-test-certs.sh: name '$name': expected letters, digits, _ . -" >&2
        exit 2
    fi
done
command -v openssl >/dev/null || { echo "make-test-certs.sh: openssl not found" >&2; exit 1; }

mkdir -p "$out"
umask 077
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$out/ca.key" 2>/dev/null
openssl req -x509 -new -key "$out/ca.key" -sha256 -days "$days" -subj "/CN=hitchview test CA" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
    -out "$out/ca.pem"

for name in "${names[@]}"; do
    sans="DNS:$name,DNS:localhost,IP:127.0.0.1${EXTRA_SANS:+,$EXTRA_SANS}"
    cat >"$work/$name.ext" <<EXT
basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature,keyEncipherment
extendedKeyUsage=serverAuth,clientAuth
subjectAltName=$sans
EXT
    openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$out/$name.key" 2>/dev/null
    openssl req -new -key "$out/$name.key" -subj "/CN=$name" -out "$work/$name.csr"
    openssl x509 -req -in "$work/$name.csr" -CA "$out/ca.pem" -CAkey "$out/ca.key" -CAcreateserial \
        -CAserial "$work/ca.srl" -days "$days" -sha256 -extfile "$work/$name.ext" -out "$out/$name.pem" 2>/dev/null
    echo "$out/$name.pem ($sans)"
done
# Certificates are public; the keys stay the owner's (umask 077).
chmod 644 "$out/ca.pem"
for name in "${names[@]}"; do chmod 644 "$out/$name.pem"; done
