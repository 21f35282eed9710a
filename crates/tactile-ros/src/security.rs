//! DDS Security (SROS2): which enclave a participant uses, chosen as rcl chooses it.
//!
//! - `ROS_SECURITY_ENABLE=true` turns security on (any other value, or none: off; rcl
//!   compares with `"true"` exactly).
//! - `ROS_SECURITY_STRATEGY=Enforce` makes a missing or unusable enclave a refusal at start;
//!   anything else is `Permissive`: the participant runs unsecured, with a warning.
//! - The enclave name is `ROS_SECURITY_ENCLAVE_OVERRIDE` when set, else `--enclave` (from
//!   `--ros-args -e NAME` or the command's `--enclave`), else `/`. It is a fully qualified
//!   name; its folder is `$ROS_SECURITY_KEYSTORE/enclaves/NAME`.
//! - The folder holds the files of `rmw_dds_common`'s `get_security_files`:
//!   `identity_ca.cert.pem`, `cert.pem`, `key.pem`, `permissions_ca.cert.pem`,
//!   `governance.p7s`, `permissions.p7s`. RustDDS's built-in plugins read them
//!   (`DomainParticipantSecurityConfigFiles::with_ros_default_names`); their contents are
//!   checked when the participant is built.
//!
//! docs/security.md says which governance settings work with which peers.

use std::collections::HashSet;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use futures::StreamExt;
use ros2_client::dds::rustdds::{DomainParticipant, DomainParticipantStatusEvent, StatusEvented};

use crate::{Result, RosError};

/// The files an SROS2 enclave folder must hold (rmw_dds_common/src/security.cpp).
pub const ENCLAVE_FILES: [&str; 6] = [
    "identity_ca.cert.pem",
    "cert.pem",
    "key.pem",
    "permissions_ca.cert.pem",
    "governance.p7s",
    "permissions.p7s",
];

/// `ROS_SECURITY_STRATEGY`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Strategy {
    /// A missing or unusable enclave refuses the start.
    Enforce,
    /// A missing or unusable enclave leaves the participant unsecured, with a warning.
    #[default]
    Permissive,
}

impl Strategy {
    /// As rcl reads it: `Enforce` exactly, anything else permissive.
    pub fn from_env_value(v: Option<&str>) -> Strategy {
        match v {
            Some("Enforce") => Strategy::Enforce,
            _ => Strategy::Permissive,
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Strategy::Enforce => "Enforce",
            Strategy::Permissive => "Permissive",
        }
    }
}

/// The security environment of the process, as rcl reads it.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SecurityEnv {
    /// `ROS_SECURITY_ENABLE`.
    pub enable: Option<String>,
    /// `ROS_SECURITY_STRATEGY`.
    pub strategy: Option<String>,
    /// `ROS_SECURITY_KEYSTORE`.
    pub keystore: Option<String>,
    /// `ROS_SECURITY_ENCLAVE_OVERRIDE`.
    pub enclave_override: Option<String>,
}

impl SecurityEnv {
    /// The process's environment.
    pub fn from_process() -> SecurityEnv {
        let var = |k: &str| std::env::var(k).ok();
        SecurityEnv {
            enable: var("ROS_SECURITY_ENABLE"),
            strategy: var("ROS_SECURITY_STRATEGY"),
            keystore: var("ROS_SECURITY_KEYSTORE"),
            enclave_override: var("ROS_SECURITY_ENCLAVE_OVERRIDE"),
        }
    }
}

/// What a participant is asked to do about security, resolved before it is built.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum Security {
    /// `ROS_SECURITY_ENABLE` is not `true`.
    #[default]
    Off,
    /// An enclave folder that holds the six files.
    Enclave(Enclave),
    /// Security was asked for under `Permissive`, but no usable enclave was found: the
    /// participant runs unsecured. `reason` says why (logged as a warning).
    Unsecured { enclave: String, reason: String },
}

/// A found enclave.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Enclave {
    /// The fully qualified enclave name, e.g. `/tactile`.
    pub name: String,
    /// Its folder in the keystore.
    pub dir: PathBuf,
    pub strategy: Strategy,
}

/// Why an enclave cannot be used (the refusal under `Enforce`, the warning otherwise).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum EnclaveProblem {
    NoKeystore,
    BadName {
        name: String,
    },
    NoFolder {
        name: String,
        dir: PathBuf,
    },
    MissingFile {
        dir: PathBuf,
        file: &'static str,
    },
    Unreadable {
        path: PathBuf,
        reason: String,
    },
    /// RustDDS refused the enclave's contents when building the participant.
    Refused {
        dir: PathBuf,
        reason: String,
    },
}

impl fmt::Display for EnclaveProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EnclaveProblem::NoKeystore => {
                write!(f, "ROS_SECURITY_KEYSTORE is not set (the keystore folder)")
            }
            EnclaveProblem::BadName { name } => write!(
                f,
                "enclave name {name:?} is not a fully qualified name (one that starts with '/' \
                 and has no '.' or '..' part, e.g. /tactile)"
            ),
            EnclaveProblem::NoFolder { name, dir } => write!(
                f,
                "enclave {name}: no folder {} in the keystore",
                dir.display()
            ),
            EnclaveProblem::MissingFile { dir, file } => {
                write!(f, "enclave folder {}: no {file}", dir.display())
            }
            EnclaveProblem::Unreadable { path, reason } => {
                write!(f, "{}: {reason}", path.display())
            }
            EnclaveProblem::Refused { dir, reason } => write!(
                f,
                "enclave folder {}: refused by DDS Security: {reason}",
                dir.display()
            ),
        }
    }
}

impl Security {
    /// Resolves the process's environment and the `--enclave` argument (rcl's rules, see
    /// the module docs). Under `Enforce`, a missing enclave is an error; under
    /// `Permissive`, [`Security::Unsecured`].
    pub fn resolve(enclave_arg: Option<&str>) -> Result<Security> {
        Security::resolve_in(&SecurityEnv::from_process(), enclave_arg)
    }

    /// [`Security::resolve`] over a given environment.
    pub fn resolve_in(env: &SecurityEnv, enclave_arg: Option<&str>) -> Result<Security> {
        if env.enable.as_deref() != Some("true") {
            return Ok(Security::Off);
        }
        let strategy = Strategy::from_env_value(env.strategy.as_deref());
        let name = env
            .enclave_override
            .as_deref()
            .filter(|s| !s.is_empty())
            .or(enclave_arg)
            .unwrap_or("/")
            .to_string();
        match find_enclave(env.keystore.as_deref(), &name) {
            Ok(dir) => Ok(Security::Enclave(Enclave {
                name,
                dir,
                strategy,
            })),
            Err(problem) => Security::downgrade(strategy, name, problem),
        }
    }

    /// Under `Enforce`, the refusal; under `Permissive`, [`Security::Unsecured`].
    pub fn downgrade(
        strategy: Strategy,
        enclave: String,
        problem: EnclaveProblem,
    ) -> Result<Security> {
        match strategy {
            Strategy::Enforce => Err(RosError::Security {
                reason: format!("{problem} (ROS_SECURITY_STRATEGY=Enforce)"),
            }),
            Strategy::Permissive => Ok(Security::Unsecured {
                enclave,
                reason: problem.to_string(),
            }),
        }
    }

    /// Whether the participant is secured.
    pub fn is_enabled(&self) -> bool {
        matches!(self, Security::Enclave(_))
    }

    /// The `/diagnostics` values: `security` (`enabled`, `disabled`, or `unsecured
    /// (permissive)`), `security_enclave`, `security_strategy`.
    pub fn diagnostics(&self) -> [(&'static str, String); 3] {
        match self {
            Security::Off => [
                ("security", "disabled".into()),
                ("security_enclave", String::new()),
                ("security_strategy", String::new()),
            ],
            Security::Enclave(e) => [
                ("security", "enabled".into()),
                ("security_enclave", e.name.clone()),
                ("security_strategy", e.strategy.as_str().into()),
            ],
            Security::Unsecured { enclave, reason } => [
                ("security", format!("unsecured (permissive): {reason}")),
                ("security_enclave", enclave.clone()),
                ("security_strategy", Strategy::Permissive.as_str().into()),
            ],
        }
    }
}

impl fmt::Display for Security {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Security::Off => write!(f, "DDS security off"),
            Security::Enclave(e) => write!(
                f,
                "DDS security on: enclave {} ({}), strategy {}",
                e.name,
                e.dir.display(),
                e.strategy.as_str()
            ),
            Security::Unsecured { enclave, reason } => write!(
                f,
                "DDS security asked for, running UNSECURED (ROS_SECURITY_STRATEGY is not Enforce): enclave {enclave}: {reason}"
            ),
        }
    }
}

/// The enclave folder of `name` in `keystore`, checked to hold the six files.
fn find_enclave(
    keystore: Option<&str>,
    name: &str,
) -> std::result::Result<PathBuf, EnclaveProblem> {
    let keystore = keystore
        .filter(|k| !k.is_empty())
        .ok_or(EnclaveProblem::NoKeystore)?;
    let relative = name
        .strip_prefix('/')
        .filter(|r| !r.split('/').any(|p| p == ".." || p == "."))
        .ok_or_else(|| EnclaveProblem::BadName { name: name.into() })?;
    let mut dir = Path::new(keystore).join("enclaves");
    for part in relative.split('/').filter(|p| !p.is_empty()) {
        dir.push(part);
    }
    if !dir.is_dir() {
        return Err(EnclaveProblem::NoFolder {
            name: name.into(),
            dir,
        });
    }
    for file in ENCLAVE_FILES {
        let path = dir.join(file);
        match std::fs::File::open(&path) {
            Ok(_) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(EnclaveProblem::MissingFile { dir, file });
            }
            Err(e) => {
                return Err(EnclaveProblem::Unreadable {
                    path,
                    reason: e.to_string(),
                });
            }
        }
    }
    Ok(dir)
}

/// How many remote participants DDS Security has authenticated, counted from the
/// participant's status events (each participant once). Peers of another CA and unsecured
/// peers are not counted: RustDDS 0.15.1 reports no event for them (measured: a Fast DDS
/// peer of another CA left the count at 0).
#[derive(Debug, Default)]
pub struct PeerAuthentication {
    authenticated: AtomicU64,
}

impl PeerAuthentication {
    /// The remote participants authenticated so far.
    pub fn authenticated(&self) -> u64 {
        self.authenticated.load(Ordering::Relaxed)
    }

    /// Counts the authentication events of `dp` until the task is aborted.
    pub fn watch(self: &Arc<Self>, dp: &DomainParticipant) -> tokio::task::JoinHandle<()> {
        let listener = dp.status_listener();
        let me = Arc::clone(self);
        tokio::spawn(async move {
            let stream = listener.as_async_status_stream();
            futures::pin_mut!(stream);
            let mut seen: HashSet<String> = HashSet::new();
            while let Some(event) = stream.next().await {
                let DomainParticipantStatusEvent::Authentication {
                    participant,
                    status,
                } = event
                else {
                    continue;
                };
                // RustDDS's AuthenticationStatus is not exported: its variant names are.
                if format!("{status:?}") == "Authenticated"
                    && seen.insert(format!("{participant:?}"))
                {
                    me.authenticated.fetch_add(1, Ordering::Relaxed);
                    tracing::info!("DDS security: participant {participant:?} authenticated");
                }
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env(enable: &str, strategy: &str, keystore: &str) -> SecurityEnv {
        SecurityEnv {
            enable: Some(enable.into()),
            strategy: Some(strategy.into()),
            keystore: Some(keystore.into()),
            enclave_override: None,
        }
    }

    fn keystore_with(enclave: &str, files: &[&str]) -> tempfile::TempDir {
        let ks = tempfile::tempdir().unwrap();
        let dir = ks
            .path()
            .join("enclaves")
            .join(enclave.trim_start_matches('/'));
        std::fs::create_dir_all(&dir).unwrap();
        for f in files {
            std::fs::write(dir.join(f), "x").unwrap();
        }
        ks
    }

    #[test]
    fn off_unless_enable_is_exactly_true() {
        for v in ["false", "TRUE", "1", ""] {
            let e = env(v, "Enforce", "/nowhere");
            assert_eq!(
                Security::resolve_in(&e, Some("/x")).unwrap(),
                Security::Off,
                "{v}"
            );
        }
        assert_eq!(
            Security::resolve_in(&SecurityEnv::default(), None).unwrap(),
            Security::Off
        );
    }

    #[test]
    fn the_enclave_folder_is_found_as_rcl_finds_it() {
        let ks = keystore_with("/robot/tactile", &ENCLAVE_FILES);
        let k = ks.path().to_str().unwrap();
        let s = Security::resolve_in(&env("true", "Enforce", k), Some("/robot/tactile")).unwrap();
        let Security::Enclave(e) = s else {
            panic!("{s:?}")
        };
        assert_eq!(e.dir, ks.path().join("enclaves/robot/tactile"));
        assert_eq!(e.strategy, Strategy::Enforce);
        // The override wins over the argument.
        let mut en = env("true", "Permissive", k);
        en.enclave_override = Some("/robot/tactile".into());
        let s = Security::resolve_in(&en, Some("/other")).unwrap();
        assert!(s.is_enabled(), "{s:?}");
        // The root enclave "/" is the enclaves folder itself.
        let root = keystore_with("/", &ENCLAVE_FILES);
        let s = Security::resolve_in(&env("true", "Enforce", root.path().to_str().unwrap()), None)
            .unwrap();
        let Security::Enclave(e) = s else {
            panic!("{s:?}")
        };
        assert_eq!(e.dir, root.path().join("enclaves"));
    }

    #[test]
    fn enforce_refuses_and_permissive_downgrades() {
        let ks = keystore_with("/tactile", &ENCLAVE_FILES[..5]);
        let k = ks.path().to_str().unwrap();
        let cases: [(SecurityEnv, Option<&str>, &str); 4] = [
            (
                env("true", "Enforce", k),
                Some("/tactile"),
                "no permissions.p7s",
            ),
            (env("true", "Enforce", k), Some("/absent"), "no folder"),
            (
                env("true", "Enforce", k),
                Some("tactile"),
                "fully qualified",
            ),
            (
                env("true", "Enforce", ""),
                Some("/tactile"),
                "ROS_SECURITY_KEYSTORE is not set",
            ),
        ];
        for (e, arg, want) in cases {
            let err = Security::resolve_in(&e, arg).unwrap_err().to_string();
            assert!(err.contains(want), "{err}");
            assert!(err.contains("Enforce"), "{err}");
            assert!(!err.contains('\n'), "{err}");
            let mut p = e.clone();
            p.strategy = Some("Permissive".into());
            let s = Security::resolve_in(&p, arg).unwrap();
            let Security::Unsecured { reason, .. } = &s else {
                panic!("{s:?}")
            };
            assert!(reason.contains(want), "{reason}");
            assert_eq!(s.diagnostics()[2].1, "Permissive");
        }
        // Unset strategy is permissive, as in rcl.
        let mut e = env("true", "", k);
        e.strategy = None;
        assert!(matches!(
            Security::resolve_in(&e, Some("/absent")).unwrap(),
            Security::Unsecured { .. }
        ));
        // ".." cannot leave the keystore.
        let err = Security::resolve_in(&env("true", "Enforce", k), Some("/../tactile"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("fully qualified"), "{err}");
    }
}
