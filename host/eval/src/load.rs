//! Trust, then load: the one place a program's bytes become a [`Program`].
//!
//! A program arrives as a [`Candidate`] (a name for reports and its bytes: a component or a packed
//! artifact). With a [`TrustPolicy`] its signatures are checked first and a refused artifact is
//! never compiled or instantiated; then a [`Compiler`] turns the bytes into a program. Compiling
//! untrusted code can hang or blow up, so the command-line program passes its bounded child
//! process (`hymes __compile`); [`InProcess`] compiles in this process, for callers that trust
//! the bytes' origin (tests, the bundled programs) or bound the process themselves.

use hymes_artifact::{Artifact, Manifest, TrustPolicy};
use hymes_loop::record::Identity;
use hymes_runtime::{Limits, Program, Sandbox};

use crate::EvalError;
use crate::report::{Check, Status};

/// A program to evaluate: its name in reports (a file name) and its bytes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Candidate {
    pub name: String,
    pub bytes: Vec<u8>,
}

impl Candidate {
    pub fn new(name: impl Into<String>, bytes: Vec<u8>) -> Candidate {
        Candidate {
            name: name.into(),
            bytes,
        }
    }

    /// The name and the sha256 of the bytes, as reports and traces name a program.
    pub fn identity(&self) -> Identity {
        Identity {
            name: self.name.clone(),
            digest: hymes_policy::policy::sha256_hex(&self.bytes),
        }
    }

    /// The artifact manifest packed into the bytes, if any (none for a bare component, or for
    /// bytes whose sections do not parse: loading says why).
    pub fn manifest(&self) -> Option<Manifest> {
        Artifact::read(&self.bytes).ok().and_then(|a| a.manifest)
    }
}

/// Turns a component's bytes into a program. `Ok(Err(line))`: it does not load, and why (one
/// line); `Err`: the compiler could not be run at all.
pub trait Compiler: Send + Sync {
    fn compile(&self, bytes: &[u8], limits: Limits) -> Result<Result<Program, String>, EvalError>;
}

/// Compiles in this process, unbounded in time and memory (wasmtime's own limits only).
#[derive(Debug, Clone, Copy, Default)]
pub struct InProcess;

impl Compiler for InProcess {
    fn compile(&self, bytes: &[u8], limits: Limits) -> Result<Result<Program, String>, EvalError> {
        let sandbox = match Sandbox::new(limits) {
            Ok(s) => s,
            Err(e) => return Ok(Err(e.to_string())),
        };
        Ok(sandbox.load(bytes).map_err(|e| e.to_string()))
    }
}

/// A loaded program and its identity.
pub struct Loaded {
    pub program: Program,
    pub identity: Identity,
}

impl std::fmt::Debug for Loaded {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Loaded")
            .field("identity", &self.identity)
            .finish_non_exhaustive()
    }
}

/// The `trust` check of `bytes`: skipped without a policy, else passed (intact and signed by a
/// trusted key) or failed with the reason.
pub fn trust_check(bytes: &[u8], trust: Option<&TrustPolicy>) -> Check {
    match trust {
        None => Check::new(
            "trust",
            Status::Skip,
            "no --trust: the artifact's signatures were not checked",
        ),
        Some(policy) => match policy.check(bytes) {
            Ok(v) => Check::new(
                "trust",
                Status::Pass,
                format!(
                    "intact (digest {}) and signed by trusted key(s) {}",
                    v.digest,
                    v.signed_by.join(", ")
                ),
            ),
            Err(e) => Check::new(
                "trust",
                Status::Fail,
                format!("refused by the trust policy ({}): {e}", e.kind()),
            ),
        },
    }
}

/// The `load` check after `trust`: skipped when trust failed (never compiled), else passed with
/// the interface version or failed with the compiler's line; the program when it loads.
pub fn load_check(
    bytes: &[u8],
    trust: &Check,
    compiler: &dyn Compiler,
) -> Result<(Check, Option<Program>), EvalError> {
    if trust.status == Status::Fail {
        return Ok((
            Check::new(
                "load",
                Status::Skip,
                "not loaded: the trust policy refused it",
            ),
            None,
        ));
    }
    Ok(match compiler.compile(bytes, Limits::default())? {
        Err(line) => (Check::new("load", Status::Fail, line), None),
        Ok(p) => (
            Check::new(
                "load",
                Status::Pass,
                format!("loads; implements hymes:program@{}", p.info().interface),
            ),
            Some(p),
        ),
    })
}

/// Admits `candidate` under `trust` (when given) and loads it; a refusal or a program that does
/// not load is an error naming the candidate.
pub fn load_trusted(
    candidate: &Candidate,
    trust: Option<&TrustPolicy>,
    compiler: &dyn Compiler,
) -> Result<Loaded, EvalError> {
    if let Some(policy) = trust
        && let Err(reason) = policy.check(&candidate.bytes)
    {
        return Err(EvalError::Refused {
            name: candidate.name.clone(),
            reason,
        });
    }
    let program = compiler
        .compile(&candidate.bytes, Limits::default())?
        .map_err(|reason| EvalError::Load {
            name: candidate.name.clone(),
            reason,
        })?;
    Ok(Loaded {
        program,
        identity: candidate.identity(),
    })
}
