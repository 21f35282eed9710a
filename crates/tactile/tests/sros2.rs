//! DDS Security (SROS2): the keystore script's output against what sros2 writes; the
//! daemon's refusals under `ROS_SECURITY_STRATEGY=Enforce` and its unsecured run under
//! `Permissive`; and the daemon in a secured graph with peers nobody here wrote (a Cyclone
//! DDS C program and a Fast DDS C++ program, tests/sros2/), including peers without
//! security or with another CA, and a packet capture of the wire. Every case runs in a
//! private network namespace (tests/netns), every process under `timeout`.

mod common;
mod netns;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::repo_root;
use netns::{last_json, netns_available, random_models, run_isolated};
use serde_json::Value;

fn keystore_script() -> PathBuf {
    repo_root().join("launch-scripts/sros2-keystore.sh")
}

/// What `sros2-keystore.sh ARGS...` did.
fn keystore_run(args: &[&str]) -> std::process::Output {
    Command::new(keystore_script())
        .args(args)
        .output()
        .expect("run sros2-keystore.sh")
}

/// `sros2-keystore.sh ARGS...`, which must succeed.
fn keystore(args: &[&str]) {
    let out = keystore_run(args);
    assert!(
        out.status.success(),
        "sros2-keystore.sh {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A keystore at `dir/name` with the enclaves, made with `options` (e.g. `--profile tactile`).
fn make_keystore(dir: &Path, name: &str, options: &[&str], enclaves: &[&str]) -> PathBuf {
    let ks = dir.join(name);
    let ks_s = ks.to_str().unwrap();
    let mut args = vec!["create_keystore", ks_s];
    args.extend_from_slice(options);
    keystore(&args);
    let mut args = vec!["create_enclave", ks_s];
    args.extend_from_slice(enclaves);
    keystore(&args);
    ks
}

fn openssl(args: &[&str]) -> String {
    let out = Command::new("openssl")
        .args(args)
        .output()
        .expect("openssl");
    assert!(
        out.status.success(),
        "openssl {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn require_netns() {
    assert!(
        netns_available(),
        "the SROS2 tests need a private network namespace (unshare -n): secured DDS traffic \
         must not leave this machine"
    );
}

/// The files of a keystore with enclaves /tactile and /robot/left_hand as sros2 writes
/// them: `create_keystore` (sros2/keystore/_keystore.py) makes public/ca.cert.pem and
/// private/ca.key.pem, links the identity and permissions CA names to them, and writes and
/// signs enclaves/governance.xml; `create_enclave` (_enclave.py) makes the enclave folder
/// with cert.pem, key.pem, permissions.xml and permissions.p7s, and relative links to the
/// two public CA names and to enclaves/governance.p7s. "l TARGET" is a link.
const SROS2_FILES: &[(&str, &str)] = &[
    ("enclaves/governance.p7s", "f"),
    ("enclaves/governance.xml", "f"),
    ("enclaves/robot/left_hand/cert.pem", "f"),
    (
        "enclaves/robot/left_hand/governance.p7s",
        "l ../../governance.p7s",
    ),
    (
        "enclaves/robot/left_hand/identity_ca.cert.pem",
        "l ../../../public/identity_ca.cert.pem",
    ),
    ("enclaves/robot/left_hand/key.pem", "f"),
    ("enclaves/robot/left_hand/permissions.p7s", "f"),
    ("enclaves/robot/left_hand/permissions.xml", "f"),
    (
        "enclaves/robot/left_hand/permissions_ca.cert.pem",
        "l ../../../public/permissions_ca.cert.pem",
    ),
    ("enclaves/tactile/cert.pem", "f"),
    ("enclaves/tactile/governance.p7s", "l ../governance.p7s"),
    (
        "enclaves/tactile/identity_ca.cert.pem",
        "l ../../public/identity_ca.cert.pem",
    ),
    ("enclaves/tactile/key.pem", "f"),
    ("enclaves/tactile/permissions.p7s", "f"),
    ("enclaves/tactile/permissions.xml", "f"),
    (
        "enclaves/tactile/permissions_ca.cert.pem",
        "l ../../public/permissions_ca.cert.pem",
    ),
    ("private/ca.key.pem", "f"),
    ("private/identity_ca.key.pem", "l ca.key.pem"),
    ("private/permissions_ca.key.pem", "l ca.key.pem"),
    ("public/ca.cert.pem", "f"),
    ("public/identity_ca.cert.pem", "l ca.cert.pem"),
    ("public/permissions_ca.cert.pem", "l ca.cert.pem"),
];

fn files_of(root: &Path) -> Vec<(String, String)> {
    fn walk(root: &Path, dir: &Path, out: &mut Vec<(String, String)>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            let rel = p.strip_prefix(root).unwrap().to_string_lossy().into_owned();
            let meta = std::fs::symlink_metadata(&p).unwrap();
            if meta.file_type().is_symlink() {
                let t = std::fs::read_link(&p).unwrap();
                out.push((rel, format!("l {}", t.display())));
            } else if meta.is_dir() {
                walk(root, &p, out);
            } else {
                out.push((rel, "f".into()));
            }
        }
    }
    let mut out = Vec::new();
    walk(root, root, &mut out);
    out.sort();
    out
}

#[test]
fn the_keystore_script_writes_what_sros2_writes() {
    let dir = tempfile::tempdir().unwrap();
    let ks = make_keystore(dir.path(), "ks", &[], &["/tactile", "/robot/left_hand"]);
    let want: Vec<(String, String)> = SROS2_FILES
        .iter()
        .map(|(p, k)| (p.to_string(), k.to_string()))
        .collect();
    assert_eq!(files_of(&ks), want);

    // The CA: self-signed, CN sros2CA, prime256v1, only a critical BasicConstraints CA:TRUE
    // pathlen:1, SHA-256 (sros2's build_key_and_cert with ca=True).
    let ca = openssl(&[
        "x509",
        "-in",
        ks.join("public/ca.cert.pem").to_str().unwrap(),
        "-noout",
        "-text",
    ]);
    assert!(
        ca.contains("Issuer: CN = sros2CA") && ca.contains("Subject: CN = sros2CA"),
        "{ca}"
    );
    assert!(ca.contains("ASN1 OID: prime256v1"), "{ca}");
    assert!(
        ca.contains("Basic Constraints: critical") && ca.contains("CA:TRUE, pathlen:1"),
        "{ca}"
    );
    assert!(
        ca.contains("Signature Algorithm: ecdsa-with-SHA256"),
        "{ca}"
    );
    assert!(!ca.contains("Subject Key Identifier"), "{ca}");
    let days = |text: &str| {
        let date = |key: &str| {
            let line = text.lines().find(|l| l.contains(key)).unwrap();
            let d = line.split_once(':').unwrap().1.trim().to_string();
            let out = Command::new("date")
                .args(["-u", "-d", &d, "+%s"])
                .output()
                .unwrap();
            String::from_utf8_lossy(&out.stdout)
                .trim()
                .parse::<i64>()
                .unwrap()
        };
        (date("Not After") - date("Not Before")) / 86_400
    };
    assert_eq!(days(&ca), 3650);

    // An enclave: CN = its name, issued by the CA, CA:FALSE, not critical.
    let leaf_path = ks.join("enclaves/robot/left_hand/cert.pem");
    let leaf = openssl(&[
        "x509",
        "-in",
        leaf_path.to_str().unwrap(),
        "-noout",
        "-text",
    ]);
    assert!(leaf.contains("Subject: CN = /robot/left_hand"), "{leaf}");
    assert!(leaf.contains("Issuer: CN = sros2CA"), "{leaf}");
    assert!(
        leaf.contains("CA:FALSE") && !leaf.contains("critical"),
        "{leaf}"
    );
    assert_eq!(days(&leaf), 3650);
    let key = std::fs::read_to_string(ks.join("enclaves/tactile/key.pem")).unwrap();
    assert!(
        key.starts_with("-----BEGIN PRIVATE KEY-----"),
        "PKCS#8, unencrypted: {key}"
    );

    // The signed documents: S/MIME multipart/signed over text/plain with SHA-256 (sros2's
    // PKCS7 Text + DetachedSignature), each verifying against the permissions CA.
    for doc in [
        "enclaves/governance.p7s",
        "enclaves/tactile/permissions.p7s",
    ] {
        let text = std::fs::read_to_string(ks.join(doc)).unwrap();
        assert!(
            text.contains("multipart/signed") && text.contains("micalg=\"sha-256\""),
            "{doc}: {text}"
        );
        assert!(text.contains("Content-Type: text/plain"), "{doc}");
    }
    let perms =
        std::fs::read_to_string(ks.join("enclaves/robot/left_hand/permissions.xml")).unwrap();
    assert!(
        perms.contains("<grant name=\"/robot/left_hand\">"),
        "{perms}"
    );
    assert!(
        perms.contains("<subject_name>CN=/robot/left_hand</subject_name>"),
        "{perms}"
    );
    assert!(
        perms.contains("<topic>rt/*</topic>") && perms.contains("<default>DENY</default>"),
        "{perms}"
    );
    let gov = std::fs::read_to_string(ks.join("enclaves/governance.xml")).unwrap();
    for want in [
        "<allow_unauthenticated_participants>false</allow_unauthenticated_participants>",
        "<rtps_protection_kind>SIGN</rtps_protection_kind>",
        "<data_protection_kind>ENCRYPT</data_protection_kind>",
        "<id>0</id>",
    ] {
        assert!(gov.contains(want), "{want}: {gov}");
    }
    let check = keystore_run(&["check", ks.to_str().unwrap()]);
    assert!(
        check.status.success(),
        "{}",
        String::from_utf8_lossy(&check.stderr)
    );
    assert!(
        String::from_utf8_lossy(&check.stderr).contains("5 signatures verified, 0 problems"),
        "{}",
        String::from_utf8_lossy(&check.stderr)
    );

    // A tampered document or a certificate of another CA is found by the check.
    let rogue = make_keystore(
        dir.path(),
        "rogue",
        &["--ca-name", "rogueCA"],
        &["/tactile"],
    );
    std::fs::copy(
        rogue.join("enclaves/tactile/cert.pem"),
        ks.join("enclaves/tactile/cert.pem"),
    )
    .unwrap();
    let p7s = ks.join("enclaves/robot/left_hand/permissions.p7s");
    let tampered = std::fs::read_to_string(&p7s)
        .unwrap()
        .replace("DENY", "ALLOW");
    std::fs::write(&p7s, tampered).unwrap();
    let check = keystore_run(&["check", ks.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&check.stderr);
    assert!(!check.status.success(), "{err}");
    assert!(
        err.contains("left_hand/permissions.p7s: signature does not verify"),
        "{err}"
    );
    assert!(
        err.contains("tactile/cert.pem: not issued by the keystore's identity CA"),
        "{err}"
    );
    assert!(err.contains("2 problems"), "{err}");
}

#[test]
fn the_keystore_script_refuses_what_sros2_refuses() {
    let dir = tempfile::tempdir().unwrap();
    let ks = make_keystore(dir.path(), "ks", &["--profile", "tactile"], &["/tactile"]);
    let gov = std::fs::read_to_string(ks.join("enclaves/governance.xml")).unwrap();
    assert!(
        gov.contains("<rtps_protection_kind>ENCRYPT</rtps_protection_kind>"),
        "{gov}"
    );
    assert!(
        gov.contains("<data_protection_kind>NONE</data_protection_kind>"),
        "{gov}"
    );
    let ks_s = ks.to_str().unwrap();
    for (args, want) in [
        (vec!["create_keystore", ks_s], "is a keystore already"),
        (vec!["create_enclave", ks_s, "tactile"], "not a valid name"),
        (vec!["create_enclave", ks_s, "/9lives"], "not a valid name"),
        (vec!["create_enclave", ks_s, "/a//b"], "not a valid name"),
        (
            vec!["create_enclave", "/nonexistent/ks", "/a"],
            "is not a keystore",
        ),
        (
            vec!["create_keystore", "/tmp/x", "--data-protection", "STRONG"],
            "expected NONE, SIGN or ENCRYPT",
        ),
    ] {
        let out = keystore_run(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?}");
        assert!(err.contains(want), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
    }
}

/// `tactile run` under the security environment `env` (shell assignments), with the
/// enclave argument `enclave`; returns (exit status, stderr) after at most `secs`.
fn run_daemon_briefly(dir: &Path, env: &str, enclave: &str, secs: u32) -> (i32, String) {
    let (obj, props) = random_models(dir);
    let script = format!(
        r#"
set +e
{env} TACTILE_LOG=info,rustdds=off,ros2_client=error timeout {secs} "$TACTILE" run $TACTILE_IF --object-model {obj} --properties-model {props} --ros-args -e {enclave} -- 2> run.err
echo "rc=$?"
cat run.err >&2
"#,
        obj = obj.display(),
        props = props.display()
    );
    let (_, out, err) = run_isolated(&script, dir);
    let rc = out
        .lines()
        .find_map(|l| l.strip_prefix("rc="))
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or_else(|| panic!("no rc in {out}\n{err}"));
    (rc, err)
}

#[test]
fn enforce_refuses_an_unusable_enclave_in_one_line() {
    require_netns();
    let dir = tempfile::tempdir().unwrap();
    let ks = make_keystore(
        dir.path(),
        "ks",
        &["--profile", "tactile"],
        &["/tactile", "/no_perms", "/bad_gov", "/foreign"],
    );
    let rogue = make_keystore(
        dir.path(),
        "rogue",
        &["--ca-name", "rogueCA"],
        &["/foreign"],
    );
    std::fs::remove_file(ks.join("enclaves/no_perms/permissions.p7s")).unwrap();
    let gov = ks.join("enclaves/bad_gov/governance.p7s");
    std::fs::remove_file(&gov).unwrap();
    let text = std::fs::read_to_string(ks.join("enclaves/governance.p7s")).unwrap();
    std::fs::write(&gov, text.replace("<id>0</id>", "<id>7</id>")).unwrap();
    for f in ["cert.pem", "key.pem"] {
        std::fs::copy(
            rogue.join("enclaves/foreign").join(f),
            ks.join("enclaves/foreign").join(f),
        )
        .unwrap();
    }
    let enforce = format!(
        "ROS_SECURITY_KEYSTORE={} ROS_SECURITY_ENABLE=true ROS_SECURITY_STRATEGY=Enforce",
        ks.display()
    );
    for (enclave, want) in [
        ("/absent", "enclave /absent: no folder"),
        ("/no_perms", "no permissions.p7s"),
        ("/bad_gov", "refused by DDS Security"),
        ("/foreign", "refused by DDS Security"),
        ("tactile", "not a fully qualified name"),
    ] {
        let (rc, err) = run_daemon_briefly(dir.path(), &enforce, enclave, 20);
        assert_ne!(rc, 0, "{enclave}: {err}");
        assert_ne!(rc, 124, "{enclave}: not refused at start: {err}");
        let line = err
            .lines()
            .find(|l| l.contains("DDS security:"))
            .unwrap_or_else(|| panic!("{enclave}: no refusal in {err}"));
        assert!(line.contains(want), "{enclave}: {line}");
        assert!(line.contains("ROS_SECURITY_STRATEGY=Enforce"), "{line}");
        assert!(
            !line.contains("\\n") && line.len() < 400,
            "{enclave}: not one short line: {line}"
        );
    }
    // No keystore at all.
    let (rc, err) = run_daemon_briefly(
        dir.path(),
        "ROS_SECURITY_ENABLE=true ROS_SECURITY_STRATEGY=Enforce",
        "/tactile",
        20,
    );
    assert!(
        rc != 0 && rc != 124 && err.contains("ROS_SECURITY_KEYSTORE is not set"),
        "{rc}: {err}"
    );
    // The good enclave starts (and is stopped by the timeout).
    let (rc, err) = run_daemon_briefly(dir.path(), &enforce, "/tactile", 4);
    assert_eq!(rc, 124, "{err}");
    assert!(err.contains("DDS security on: enclave /tactile"), "{err}");
}

/// The values of the first `/diagnostics` status in `echo --json` output.
fn diag_values(v: &Value) -> std::collections::HashMap<String, String> {
    v["status"][0]["values"]
        .as_array()
        .unwrap()
        .iter()
        .map(|kv| {
            (
                kv["key"].as_str().unwrap().to_string(),
                kv["value"].as_str().unwrap().to_string(),
            )
        })
        .collect()
}

#[test]
fn permissive_runs_unsecured_and_says_so() {
    require_netns();
    let dir = tempfile::tempdir().unwrap();
    let ks = make_keystore(dir.path(), "ks", &["--profile", "tactile"], &["/tactile"]);
    let (obj, props) = random_models(dir.path());
    let script = format!(
        r#"
ROS_SECURITY_KEYSTORE={ks} ROS_SECURITY_ENABLE=true ROS_SECURITY_STRATEGY=Permissive timeout 60 "$TACTILE" run $TACTILE_IF --object-model {obj} --properties-model {props} --ros-args -e /absent -p diagnostics_period_s:=0.5 -- 2> run.err &
pid=$!
timeout 40 "$TACTILE" echo $TACTILE_IF /diagnostics --json --count 1 --timeout 30 > diag.jsonl
kill -INT $pid; wait $pid || true
cat run.err >&2
cat diag.jsonl
"#,
        ks = ks.display(),
        obj = obj.display(),
        props = props.display()
    );
    let (ok, out, err) = run_isolated(&script, dir.path());
    assert!(ok, "{err}\n{out}");
    assert!(
        err.contains("running UNSECURED") && err.contains("enclave /absent: no folder"),
        "{err}"
    );
    let d = last_json(&out);
    let v = diag_values(&d);
    assert!(
        v["security"].starts_with("unsecured (permissive): enclave /absent: no folder"),
        "{v:?}"
    );
    assert_eq!(v["security_enclave"], "/absent");
    assert_eq!(v["security_strategy"], "Permissive");
    assert!(d["status"][0]["level"].as_u64().unwrap() >= 1, "{d}");
}

/// The peer programs of tests/sros2 (built once by build-peers.sh; Debian's Cyclone DDS and
/// Fast DDS, installed by tests/debian-packages.sh).
fn peers() -> PathBuf {
    let out = Command::new(repo_root().join("tests/sros2/build-peers.sh"))
        .output()
        .expect("run tests/sros2/build-peers.sh");
    assert!(
        out.status.success(),
        "tests/sros2/build-peers.sh: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    repo_root().join("target/sros2-peers/bin")
}

/// The number after `KEY=` or `KEY ` in the last line of `log` that starts with `what:`
/// and has it (the peers print `feed: sent N matched_tactile=M`, `listen: received N`).
fn count(log: &str, what: &str, key: &str) -> u64 {
    let value = |l: &str| -> Option<u64> {
        let words: Vec<&str> = l.split_whitespace().collect();
        words.iter().enumerate().find_map(|(i, w)| {
            if let Some(v) = w.strip_prefix(&format!("{key}=")) {
                v.trim_matches('"').parse().ok()
            } else if *w == key {
                words.get(i + 1).and_then(|v| v.parse().ok())
            } else {
                None
            }
        })
    };
    log.lines()
        .rev()
        .filter(|l| l.starts_with(&format!("{what}:")))
        .find_map(value)
        .unwrap_or_else(|| panic!("no {key} in a {what} line of:\n{log}"))
}

/// What a secured run said: the logs of the scripts's steps, by file name.
struct Run {
    files: std::collections::HashMap<String, String>,
}

impl Run {
    fn get(&self, name: &str) -> &str {
        self.files
            .get(name)
            .unwrap_or_else(|| panic!("{name} missing"))
    }
    fn diagnostics(&self, name: &str) -> std::collections::HashMap<String, String> {
        diag_values(&last_json(self.get(name)))
    }
}

/// The daemon, secured with enclave /tactile of `ks`, in a graph of Fast DDS peers
/// (`peer_fastdds`), with a capture of the loopback: first an unsecured feeder and one of
/// another CA (`rogue`) try to feed it, then a secured feeder feeds it while a secured,
/// an unsecured and a foreign listener listen, and `tactile record` (secured) records its
/// object topic. `secure` false runs the same with every participant unsecured (the
/// capture's control).
fn secured_graph(dir: &Path, ks: &Path, rogue: &Path, secure: bool) -> Run {
    let bin = peers();
    let (obj, props) = random_models(dir);
    let sec = if secure {
        format!(
            "ROS_SECURITY_KEYSTORE={} ROS_SECURITY_ENABLE=true ROS_SECURITY_STRATEGY=Enforce",
            ks.display()
        )
    } else {
        String::new()
    };
    let enc = |name: &str| {
        if secure {
            ks.join("enclaves").join(name).display().to_string()
        } else {
            String::new()
        }
    };
    let script = format!(
        r#"
# Cyclone DDS uses loopback only when it can multicast on it.
ip link set lo multicast on
ip route add 224.0.0.0/4 dev lo
F={bin}/peer_fastdds
C={bin}/peer_cyclone
tcpdump -i lo -U -w wire.pcap udp 2> tcpdump.err &
tp=$!
sleep 1
{sec} TACTILE_LOG=info,rustdds=off,ros2_client=error timeout 90 "$TACTILE" run $TACTILE_IF --object-model {obj} --properties-model {props} --ros-args -e /tactile -p diagnostics_period_s:=0.5 -- 2> run.err &
pid=$!
sleep 2
# 1: peers that must not reach it.
timeout 20 "$F" feed 5 > plain_feed.log 2>&1 || true &
timeout 20 "$C" feed 5 > plain_cyclone_feed.log 2>&1 || true &
timeout 20 "$F" feed 5 {rogue_feeder} > rogue_feed.log 2>&1 || true &
wait %3 %4 %5 2>/dev/null || true
{sec} timeout 30 "$TACTILE" echo $TACTILE_IF --enclave /listener /diagnostics --json --count 1 --timeout 25 > diag_before.jsonl
# 2: the secured feeder, and listeners of each kind; a capture of its own, in which no
# unsecured participant has the tactile input topic to announce in the clear.
sleep 0.5; kill $tp; wait $tp || true
tcpdump -i lo -U -w wire2.pcap udp 2>> tcpdump.err &
tp=$!
sleep 1
timeout 30 "$F" listen 12 {listener} > listen.log 2>&1 || true &
l1=$!
timeout 30 "$F" listen 12 > plain_listen.log 2>&1 || true &
l2=$!
timeout 30 "$F" listen 12 {rogue_listener} > rogue_listen.log 2>&1 || true &
l3=$!
{sec} timeout 40 "$TACTILE" record $TACTILE_IF --enclave /listener rec --topics /tactile/object --max-messages 5 --duration 30 --reliable > record.log 2>&1 || true &
rp=$!
sleep 1
timeout 30 "$F" feed 8 {feeder} > feed.log 2>&1 || true
{sec} timeout 30 "$TACTILE" echo $TACTILE_IF --enclave /listener /diagnostics --json --count 1 --timeout 25 > diag_after.jsonl
wait $l1 $l2 $l3 $rp || true
kill -INT $pid; wait $pid || true
sleep 0.5; kill $tp; wait $tp || true
"$TACTILE" bag info rec > rec_info.log 2>&1 || true
for f in *.log *.jsonl run.err; do echo "=== $f"; cat "$f"; done
printf '=== wire.strings\n'; cat wire.pcap wire2.pcap | tr -c '[:print:]' '\n' | grep -aE 'TACTILE-PLAINTEXT-MARKER|powder_can|allegro-uskin' | sort | uniq -c || true
printf '=== wire2.topics\n'; tr -c '[:print:]' '\n' < wire2.pcap | grep -aE 'xServTopic' | sort | uniq -c || true
"#,
        bin = bin.display(),
        obj = obj.display(),
        props = props.display(),
        feeder = enc("feeder"),
        listener = enc("listener"),
        rogue_feeder = if secure {
            rogue.join("enclaves/feeder").display().to_string()
        } else {
            String::new()
        },
        rogue_listener = if secure {
            rogue.join("enclaves/listener").display().to_string()
        } else {
            String::new()
        },
    );
    let (ok, out, err) = run_isolated(&script, dir);
    assert!(ok, "script failed:\n{err}\n{out}");
    let mut files = std::collections::HashMap::new();
    let mut name = String::new();
    for line in out.lines() {
        if let Some(n) = line.strip_prefix("=== ") {
            name = n.to_string();
            files.entry(name.clone()).or_insert_with(String::new);
        } else if !name.is_empty() {
            let f = files.get_mut(&name).unwrap();
            f.push_str(line);
            f.push('\n');
        }
    }
    Run { files }
}

#[test]
fn the_daemon_serves_a_secured_graph_and_nobody_else() {
    require_netns();
    let dir = tempfile::tempdir().unwrap();
    let ks = make_keystore(
        dir.path(),
        "ks",
        &["--profile", "tactile"],
        &["/tactile", "/feeder", "/listener"],
    );
    let rogue = make_keystore(
        dir.path(),
        "rogue",
        &["--profile", "tactile", "--ca-name", "rogueCA"],
        &["/feeder", "/listener"],
    );
    let run = secured_graph(dir.path(), &ks, &rogue, true);
    let all = || format!("{:#?}", run.files);
    for log in [
        "feed.log",
        "listen.log",
        "plain_listen.log",
        "rogue_listen.log",
        "plain_feed.log",
        "plain_cyclone_feed.log",
        "rogue_feed.log",
        "record.log",
    ] {
        eprintln!("{log}: {}", run.get(log).lines().last().unwrap_or(""));
    }
    assert!(
        run.get("run.err")
            .contains("DDS security on: enclave /tactile"),
        "{}",
        all()
    );

    // The unsecured peers (Fast DDS and Cyclone DDS) and the one of another CA fed nothing.
    let before = run.diagnostics("diag_before.jsonl");
    assert_eq!(before["security"], "enabled", "{before:?}");
    assert_eq!(before["security_enclave"], "/tactile");
    assert_eq!(before["security_strategy"], "Enforce");
    assert_eq!(before["tactile_messages"], "0", "{}", all());
    // The one authenticated peer is the `tactile echo` that read this status.
    assert_eq!(before["security_peers_authenticated"], "1", "{before:?}");
    assert_eq!(before["joint_messages"], "0", "{}", all());
    for log in ["plain_feed.log", "rogue_feed.log"] {
        assert!(count(run.get(log), "feed", "sent") > 0, "{log}: {}", all());
        assert_eq!(
            count(run.get(log), "feed", "matched_tactile"),
            0,
            "{log}: {}",
            all()
        );
    }

    // The secured feeder did, and the secured listener and recorder got the results.
    let after = run.diagnostics("diag_after.jsonl");
    // ... then the feeder, the listener, the recorder and the second echo.
    let peers: u64 = after["security_peers_authenticated"].parse().unwrap();
    assert!((4..=5).contains(&peers), "{after:?}");
    assert!(
        after["tactile_messages"].parse::<u64>().unwrap() > 100,
        "{after:?}"
    );
    assert!(
        after["frames_published"].parse::<u64>().unwrap() > 50,
        "{after:?}"
    );
    assert!(
        count(run.get("listen.log"), "listen", "received") > 50,
        "{}",
        all()
    );
    assert!(
        run.get("listen.log").contains("layout=\"allegro-uskin\""),
        "{}",
        all()
    );
    assert!(
        run.get("rec_info.log")
            .contains("vision_msgs/msg/Classification"),
        "{}",
        all()
    );
    // Nobody else.
    assert_eq!(
        count(run.get("plain_listen.log"), "listen", "received"),
        0,
        "{}",
        all()
    );
    assert_eq!(
        count(run.get("rogue_listen.log"), "listen", "received"),
        0,
        "{}",
        all()
    );

    // No payload crossed the wire in the clear: not the feeder's marker (a JointState
    // frame_id), nor a class label or the layout name of the results; nor, from the secured
    // participants, a topic name (rtps_protection_kind ENCRYPT seals discovery too).
    assert!(
        run.get("wire.strings").trim().is_empty(),
        "cleartext on the wire:\n{}",
        run.get("wire.strings")
    );
    assert!(
        run.get("wire2.topics").trim().is_empty(),
        "topic names on the wire:\n{}",
        run.get("wire2.topics")
    );
}

#[test]
fn without_security_the_capture_shows_the_payloads() {
    // The control of the capture above: the same graph unsecured puts every marker on the
    // wire, so the capture and its search do see payloads when there are any.
    require_netns();
    let dir = tempfile::tempdir().unwrap();
    let run = secured_graph(dir.path(), dir.path(), dir.path(), false);
    let strings = format!("{}{}", run.get("wire.strings"), run.get("wire2.topics"));
    for marker in [
        "TACTILE-PLAINTEXT-MARKER",
        "powder_can",
        "allegro-uskin",
        "xServTopic",
    ] {
        assert!(
            strings.contains(marker),
            "{marker} not seen:\n{strings}\n{:#?}",
            run.files
        );
    }
    assert_eq!(run.diagnostics("diag_after.jsonl")["security"], "disabled");
    // ... and the feeders that the secured run keeps out do reach an unsecured daemon.
    for log in ["plain_feed.log", "plain_cyclone_feed.log", "rogue_feed.log"] {
        assert!(
            count(run.get(log), "feed", "matched_tactile") >= 1,
            "{log}: {:#?}",
            run.files
        );
    }
}

#[test]
fn the_demo_runs_secured_and_loses_nothing() {
    // The demo's three participants in one process, secured: every trial's messages reach
    // the daemon (one set of replay writers for all trials, and the secured settle time
    // before the first sample) and every output reaches the demo's reader.
    require_netns();
    let dir = tempfile::tempdir().unwrap();
    let ks = make_keystore(dir.path(), "ks", &["--profile", "tactile"], &["/tactile"]);
    let (obj, props) = random_models(dir.path());
    let script = format!(
        r#"
ROS_SECURITY_KEYSTORE={ks} ROS_SECURITY_ENABLE=true ROS_SECURITY_STRATEGY=Enforce TACTILE_LOG=info,rustdds=off,ros2_client=error timeout 150 "$TACTILE" demo --enclave /tactile --object-model {obj} --properties-model {props} --rate 3 --json --domain-id 0
"#,
        ks = ks.display(),
        obj = obj.display(),
        props = props.display()
    );
    let (ok, out, err) = run_isolated(&script, dir.path());
    assert!(ok, "demo failed:\n{err}\n{out}");
    assert!(err.contains("DDS security on: enclave /tactile"), "{err}");
    let report = last_json(&out);
    let total = netns::demo_tactile_messages(None);
    assert_eq!(report["node"]["tactile_messages"], total, "{out}");
    assert_eq!(report["node"]["published"], report["frames"], "{out}");
    for t in report["trials"].as_array().unwrap() {
        assert!(
            t["frames"].as_u64().unwrap() > 0,
            "a trial without outputs: {t}"
        );
    }
}
