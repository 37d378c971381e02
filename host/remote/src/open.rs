//! Opening what a `--policy` argument names: the one place a front end (`hymes run`, `bench`,
//! `robot`, `serve`) turns a [`PolicySource`] into a [`MotorPolicy`].
//!
//! | source | what opens |
//! |---|---|
//! | `ws://HOST:PORT` | a velocity server ([`RemotePolicy::open`], default timeouts) |
//! | a folder whose `policy.toml` has `[remote]` | the server it names, with its timeouts ([`RemotePolicy::from_manifest`]) |
//! | any other folder | the local ONNX policy ([`LocalPolicy`]) |

use hymes_policy::motor::RemoteManifest;
use hymes_policy::{LocalPolicy, Manifest, MotorPolicy, Policy, PolicySource, PolicySpec};

use crate::{RemotePolicy, Timeouts};

/// Why a policy could not be opened; the message names what is wrong.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("cannot open the policy {policy}: {message}")]
pub struct OpenError {
    /// The source as the user wrote it.
    pub policy: String,
    pub message: String,
}

impl OpenError {
    fn new(source: &PolicySource, message: impl ToString) -> OpenError {
        OpenError {
            policy: source.to_string(),
            message: message.to_string(),
        }
    }
}

/// The remote server `source` names, if it names one (an address, or a `[remote]` folder).
fn remote(source: &PolicySource) -> Result<Option<RemotePolicy>, OpenError> {
    let failed = |e: &dyn ToString| OpenError::new(source, e.to_string());
    match source {
        PolicySource::Url(url) => RemotePolicy::open(url, Timeouts::default())
            .map(Some)
            .map_err(|e| failed(&e)),
        PolicySource::Folder(dir) => match RemoteManifest::load(dir).map_err(|e| failed(&e))? {
            Some(m) => RemotePolicy::from_manifest(&m)
                .map(Some)
                .map_err(|e| failed(&e)),
            None => Ok(None),
        },
    }
}

/// Opens a session of the policy `source` names.
pub fn open_policy(source: &PolicySource) -> Result<Box<dyn MotorPolicy>, OpenError> {
    if let Some(r) = remote(source)? {
        return Ok(Box::new(r));
    }
    let PolicySource::Folder(dir) = source else {
        return Err(OpenError::new(source, "not a policy folder"));
    };
    let policy = Policy::load(dir).map_err(|e| OpenError::new(source, e))?;
    Ok(Box::new(LocalPolicy::new(policy)))
}

/// What the policy `source` names takes and returns, without a session where none is needed: a
/// local folder's manifest is read (no ONNX Runtime), a server is asked.
pub fn policy_spec(source: &PolicySource) -> Result<PolicySpec, OpenError> {
    if let Some(r) = remote(source)? {
        return Ok(r.spec().clone());
    }
    let PolicySource::Folder(dir) = source else {
        return Err(OpenError::new(source, "not a policy folder"));
    };
    let m = Manifest::load(dir).map_err(|e| OpenError::new(source, e))?;
    Ok(LocalPolicy::spec_of(&m))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_folder_is_named() {
        let source = PolicySource::parse("no/such/policy-folder");
        let e = open_policy(&source)
            .err()
            .expect("a missing folder does not open");
        assert_eq!(e.policy, "no/such/policy-folder");
        assert!(
            e.to_string()
                .starts_with("cannot open the policy no/such/policy-folder: "),
            "{e}"
        );
        let e = policy_spec(&source).expect_err("nor has it a spec");
        assert_eq!(e.policy, "no/such/policy-folder");
    }

    #[test]
    fn an_unreachable_server_is_named() {
        // Port 9 (discard) on loopback: nothing listens there in a test sandbox.
        let source = PolicySource::parse("ws://127.0.0.1:9");
        let e = open_policy(&source).err().expect("nothing listens there");
        assert_eq!(e.policy, "ws://127.0.0.1:9");
    }
}
