#!/usr/bin/env bash
# An SROS2 keystore and its enclaves, made with openssl alone, for machines without
# `ros2 security` (sros2 is not on PyPI). The result has the files, names, links,
# certificates and S/MIME signatures that sros2 writes (sros2/keystore/_keystore.py,
# _enclave.py, _permission.py, _utilities.py, policy/defaults/dds/governance.xml and
# policy/defaults/policy.xml through templates/dds/permissions.xsl), so rcl, rmw_fastrtps,
# rmw_cyclonedds and tactile take it as they take sros2's.
#
# usage:
#   sros2-keystore.sh create_keystore KEYSTORE [options]    # = ros2 security create_keystore
#   sros2-keystore.sh create_enclave KEYSTORE NAME...        # = ros2 security create_enclave
#   sros2-keystore.sh check KEYSTORE                         # verifies every signature and link
# options of create_keystore (the governance of the domain; default: sros2's):
#   --profile sros2      sros2's governance: rtps SIGN, discovery/liveliness/metadata/data ENCRYPT
#   --profile tactile    the strongest governance tactile (RustDDS 0.15) works with both ways
#                        with Fast DDS 2.9 today: rtps ENCRYPT, data NONE (docs/security.md)
#   --rtps-protection K | --discovery-protection K | --liveliness-protection K |
#   --metadata-protection K | --data-protection K      K: NONE, SIGN, ENCRYPT (override one)
#   --ca-name CN         the CA's common name (default sros2CA; another name = another CA)
#   --domain-id N        the governance's and permissions' domain (default: ROS_DOMAIN_ID, else 0)
# The CA key stays in KEYSTORE/private; an enclave folder needs only its own files.
set -euo pipefail
set -f # topic patterns such as rt/* are not globs

die() { echo "sros2-keystore.sh: $*" >&2; exit 2; }
command -v openssl >/dev/null || die "openssl is not installed (Debian package openssl)"

[ $# -ge 2 ] || die "usage: sros2-keystore.sh create_keystore|create_enclave|check KEYSTORE [...] (see the script's head)"
verb=$1; ks=$(realpath -m "$2"); shift 2

# Certificates: a prime256v1 key (DDS Security 9.3.1), SHA-256 signature, a random 128-bit
# serial, valid from now for 3650 days, and only BasicConstraints (critical CA:TRUE,
# pathlen:1 for the CA; CA:FALSE for an enclave), as sros2's build_key_and_cert.
ext_file() {
    cat <<'EOF'
[ req ]
distinguished_name = dn
prompt = no
[ dn ]
[ ca ]
basicConstraints = critical, CA:TRUE, pathlen:1
subjectKeyIdentifier = none
authorityKeyIdentifier = none
[ leaf ]
basicConstraints = CA:FALSE
subjectKeyIdentifier = none
authorityKeyIdentifier = none
EOF
}

# CERT_OUT KEY_OUT SUBJECT_CN EXTENSION [CA_CERT CA_KEY]
make_cert() {
    local cert=$1 key=$2 cn=$3 ext=$4 ca_cert=${5:-} ca_key=${6:-}
    local tmp; tmp=$(mktemp -d)
    ext_file > "$tmp/ext.cnf"
    openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$tmp/key.pem" 2>/dev/null
    # A '/' inside the common name (an enclave name) is escaped for -subj.
    openssl req -new -key "$tmp/key.pem" -subj "/CN=${cn//\//\\/}" -config "$tmp/ext.cnf" -out "$tmp/req.csr"
    local sign=(-signkey "$tmp/key.pem")
    [ -n "$ca_cert" ] && sign=(-CA "$ca_cert" -CAkey "$ca_key")
    openssl x509 -req -in "$tmp/req.csr" "${sign[@]}" -sha256 -days 3650 \
        -set_serial "0x$(openssl rand -hex 16)" -extfile "$tmp/ext.cnf" -extensions "$ext" \
        -out "$tmp/cert.pem" 2>/dev/null
    mv "$tmp/key.pem" "$key"
    mv "$tmp/cert.pem" "$cert"
    rm -rf "$tmp"
}

# IN OUT: S/MIME, detached, text/plain, SHA-256, signed by the permissions CA (sros2's
# create_smime_signed_file: PKCS7 Text + DetachedSignature).
smime_sign() {
    openssl smime -sign -text -md sha256 -in "$1" -out "$2" \
        -signer "$ks/public/permissions_ca.cert.pem" -inkey "$ks/private/permissions_ca.key.pem"
}

protection() { # NAME VALUE
    case $2 in NONE|SIGN|ENCRYPT) echo "$2" ;; *) die "$1 $2: expected NONE, SIGN or ENCRYPT" ;; esac
}

domain_id=${ROS_DOMAIN_ID:-0}
[ -n "$domain_id" ] || domain_id=0

create_keystore() {
    local ca_name=sros2CA rtps=SIGN disc=ENCRYPT live=ENCRYPT meta=ENCRYPT data=ENCRYPT
    while [ $# -gt 0 ]; do
        case $1 in
            --profile)
                case ${2:-} in
                    sros2) rtps=SIGN disc=ENCRYPT live=ENCRYPT meta=ENCRYPT data=ENCRYPT ;;
                    tactile) rtps=ENCRYPT disc=ENCRYPT live=ENCRYPT meta=ENCRYPT data=NONE ;;
                    *) die "--profile ${2:-}: expected sros2 or tactile" ;;
                esac ;;
            --rtps-protection) rtps=$(protection "$1" "${2:-}") ;;
            --discovery-protection) disc=$(protection "$1" "${2:-}") ;;
            --liveliness-protection) live=$(protection "$1" "${2:-}") ;;
            --metadata-protection) meta=$(protection "$1" "${2:-}") ;;
            --data-protection) data=$(protection "$1" "${2:-}") ;;
            --ca-name) ca_name=${2:-}; [ -n "$ca_name" ] || die "--ca-name needs a name" ;;
            --domain-id) domain_id=${2:-}; [[ $domain_id =~ ^[0-9]+$ ]] || die "--domain-id ${2:-}: not a number" ;;
            *) die "unknown option $1" ;;
        esac
        shift 2
    done
    if [ -f "$ks/enclaves/governance.p7s" ]; then
        die "$ks is a keystore already (enclaves/governance.p7s exists)"
    fi
    mkdir -p "$ks/public" "$ks/private" "$ks/enclaves"
    (umask 077; make_cert "$ks/public/ca.cert.pem" "$ks/private/ca.key.pem" "$ca_name" ca)
    ln -sfn ca.cert.pem "$ks/public/identity_ca.cert.pem"
    ln -sfn ca.cert.pem "$ks/public/permissions_ca.cert.pem"
    ln -sfn ca.key.pem "$ks/private/identity_ca.key.pem"
    ln -sfn ca.key.pem "$ks/private/permissions_ca.key.pem"
    # sros2's policy/defaults/dds/governance.xml, its domain filled in.
    cat > "$ks/enclaves/governance.xml" <<EOF
<?xml version='1.0' encoding='UTF-8'?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains>
        <id>$domain_id</id>
      </domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>$disc</discovery_protection_kind>
      <liveliness_protection_kind>$live</liveliness_protection_kind>
      <rtps_protection_kind>$rtps</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>$meta</metadata_protection_kind>
          <data_protection_kind>$data</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
EOF
    smime_sign "$ks/enclaves/governance.xml" "$ks/enclaves/governance.p7s"
    echo "sros2-keystore.sh: keystore $ks (CA $ca_name, domain $domain_id; rtps $rtps, discovery $disc, liveliness $live, metadata $meta, data $data)" >&2
}

# The grant of sros2's default policy (one enclave, every topic, service and action of the
# ROS name space) as templates/dds/permissions.xsl writes it, with the certificate's validity.
permissions_xml() { # NAME CERT
    local name=$1 cert=$2 nb na
    nb=$(date -u -d "$(openssl x509 -in "$cert" -noout -startdate | cut -d= -f2)" +%Y-%m-%dT%H:%M:%S)
    na=$(date -u -d "$(openssl x509 -in "$cert" -noout -enddate | cut -d= -f2)" +%Y-%m-%dT%H:%M:%S)
    local topics="            <topic>rq/*/_action/cancel_goalRequest</topic>
            <topic>rq/*/_action/get_resultRequest</topic>
            <topic>rq/*/_action/send_goalRequest</topic>
            <topic>rq/*Request</topic>
            <topic>rr/*/_action/cancel_goalReply</topic>
            <topic>rr/*/_action/get_resultReply</topic>
            <topic>rr/*/_action/send_goalReply</topic>
            <topic>rr/*Reply</topic>
            <topic>rt/*</topic>
            <topic>rt/*/_action/feedback</topic>
            <topic>rt/*/_action/status</topic>"
    cat <<EOF
<?xml version='1.0' encoding='UTF-8'?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
    <grant name="$name">
      <subject_name>CN=$name</subject_name>
      <validity>
        <not_before>$nb</not_before>
        <not_after>$na</not_after>
      </validity>
      <allow_rule>
        <domains>
          <id>$domain_id</id>
        </domains>
        <publish>
          <topics>
$topics
          </topics>
        </publish>
        <subscribe>
          <topics>
$topics
          </topics>
        </subscribe>
      </allow_rule>
      <allow_rule>
        <domains>
          <id>$domain_id</id>
        </domains>
        <publish>
          <topics>
            <topic>ros_discovery_info</topic>
          </topics>
        </publish>
        <subscribe>
          <topics>
            <topic>ros_discovery_info</topic>
          </topics>
        </subscribe>
      </allow_rule>
      <default>DENY</default>
    </grant>
  </permissions>
</dds>
EOF
}

create_enclave() {
    [ -f "$ks/enclaves/governance.p7s" ] || die "$ks is not a keystore (run create_keystore first)"
    [ $# -ge 1 ] || die "create_enclave needs an enclave name, e.g. /tactile"
    # The domain of the keystore's governance, so enclaves made later agree with it.
    domain_id=$(sed -n 's:.*<id>\([0-9]*\)</id>.*:\1:p' "$ks/enclaves/governance.xml" | head -1)
    local name
    for name in "$@"; do
        # rclpy's validate_namespace: absolute, [A-Za-z0-9_/], no '//', no trailing '/',
        # no part starting with a digit.
        if [[ ! $name =~ ^(/[A-Za-z_][A-Za-z0-9_]*)+$ ]]; then
            die "enclave name $name: not a valid name (absolute, e.g. /tactile or /robot/left_hand)"
        fi
        local dir=$ks/enclaves/${name#/}
        mkdir -p "$dir"
        local f
        for f in identity_ca.cert.pem permissions_ca.cert.pem; do
            ln -sfn "$(realpath -ms --relative-to="$dir" "$ks/public/$f")" "$dir/$f"
        done
        ln -sfn "$(realpath -ms --relative-to="$dir" "$ks/enclaves/governance.p7s")" "$dir/governance.p7s"
        if [ ! -f "$dir/cert.pem" ] || [ ! -f "$dir/key.pem" ]; then
            (umask 077; make_cert "$dir/cert.pem" "$dir/key.pem" "$name" leaf \
                "$ks/public/identity_ca.cert.pem" "$ks/private/identity_ca.key.pem")
        fi
        permissions_xml "$name" "$dir/cert.pem" > "$dir/permissions.xml"
        smime_sign "$dir/permissions.xml" "$dir/permissions.p7s"
        echo "sros2-keystore.sh: enclave $name in $dir" >&2
    done
}

check() {
    local ca=$ks/public/permissions_ca.cert.pem bad=0 n=0
    verify_smime() {
        if openssl smime -verify -in "$1" -CAfile "$ca" -purpose any -out /dev/null 2>/dev/null; then
            n=$((n + 1))
        else
            echo "sros2-keystore.sh: $1: signature does not verify against $ca" >&2
            bad=$((bad + 1))
        fi
    }
    [ -f "$ks/enclaves/governance.p7s" ] || die "$ks is not a keystore (no enclaves/governance.p7s)"
    verify_smime "$ks/enclaves/governance.p7s"
    local key dir
    while IFS= read -r key; do
        dir=$(dirname "$key")
        local f
        for f in identity_ca.cert.pem cert.pem key.pem permissions_ca.cert.pem governance.p7s permissions.p7s; do
            [ -r "$dir/$f" ] || { echo "sros2-keystore.sh: $dir: no readable $f" >&2; bad=$((bad + 1)); }
        done
        verify_smime "$dir/permissions.p7s"
        if openssl verify -CAfile "$ks/public/identity_ca.cert.pem" "$dir/cert.pem" >/dev/null 2>&1; then
            n=$((n + 1))
        else
            echo "sros2-keystore.sh: $dir/cert.pem: not issued by the keystore's identity CA" >&2
            bad=$((bad + 1))
        fi
    done < <(find "$ks/enclaves" -name key.pem | sort)
    echo "sros2-keystore.sh: $ks: $n signatures verified, $bad problems" >&2
    [ "$bad" -eq 0 ]
}

case $verb in
    create_keystore) create_keystore "$@" ;;
    create_enclave) create_enclave "$@" ;;
    check) check ;;
    *) die "unknown command $verb (create_keystore, create_enclave, check)" ;;
esac
