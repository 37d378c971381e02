//! Interface versions and what a component says about itself: which `hymes:program` version it
//! exports, what it imports. The host refuses a component before instantiating it when either is
//! wrong.

use std::fmt;

use wasmtime::Engine;
use wasmtime::component::Component;

use crate::ProgramError;

/// The WIT package every program implements.
pub const PACKAGE: &str = "hymes:program";

/// A `MAJOR.MINOR.PATCH` interface version.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
pub struct Version {
    pub major: u32,
    pub minor: u32,
    pub patch: u32,
}

impl Version {
    /// Parse `1.2.3`.
    pub fn parse(text: &str) -> Option<Version> {
        let mut parts = text.split('.').map(|p| p.parse::<u32>().ok());
        let v = Version {
            major: parts.next()??,
            minor: parts.next()??,
            patch: parts.next()??,
        };
        parts.next().is_none().then_some(v)
    }
}

impl fmt::Display for Version {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{}.{}", self.major, self.minor, self.patch)
    }
}

/// The interface versions this host runs, newest last. Each has a frozen WIT in `wit/vX.Y.Z` and
/// its own bindings; a component runs when its major.minor equals one of these.
pub const SUPPORTED: &[Version] = &[
    Version {
        major: 0,
        minor: 1,
        patch: 0,
    },
    Version {
        major: 0,
        minor: 2,
        patch: 0,
    },
    Version {
        major: 0,
        minor: 3,
        patch: 0,
    },
    Version {
        major: 0,
        minor: 4,
        patch: 0,
    },
];

/// Whether a component implementing `version` runs on a host supporting `supported`: its
/// major.minor must be one of the list's (patches are compatible). [`SUPPORTED`] is the usual list.
pub fn is_supported_by(version: Version, supported: &[Version]) -> bool {
    supported
        .iter()
        .any(|s| s.major == version.major && s.minor == version.minor)
}

/// "hymes:program@0.1.x" for messages.
pub fn supported_list() -> String {
    SUPPORTED
        .iter()
        .map(|v| format!("{PACKAGE}@{}.{}.x", v.major, v.minor))
        .collect::<Vec<_>>()
        .join(", ")
}

/// What a component declares: its interface version, exports and imports.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ProgramInfo {
    /// The `hymes:program` version the component implements.
    pub interface: Version,
    /// Every export name, sorted.
    pub exports: Vec<String>,
    /// Every import name, sorted.
    pub imports: Vec<String>,
    /// Whether it exports the optional `reward` interface.
    pub has_reward: bool,
}

/// Split "hymes:program/program@0.1.0" into ("hymes:program/program", Some("0.1.0")).
fn split_version(name: &str) -> (&str, Option<&str>) {
    match name.rsplit_once('@') {
        Some((base, version)) => (base, Some(version)),
        None => (name, None),
    }
}

/// Read a compiled component's declared interface and check it against [`SUPPORTED`] and the
/// import allow-list (our own `host` and `types` interfaces of the same version, nothing else).
pub fn inspect(engine: &Engine, component: &Component) -> Result<ProgramInfo, ProgramError> {
    let ty = component.component_type();
    let mut exports: Vec<String> = ty.exports(engine).map(|(n, _)| n.to_string()).collect();
    let mut imports: Vec<String> = ty.imports(engine).map(|(n, _)| n.to_string()).collect();
    exports.sort();
    imports.sort();

    let program_export = format!("{PACKAGE}/program");
    let found: Vec<&str> = exports
        .iter()
        .filter_map(|e| match split_version(e) {
            (base, Some(v)) if base == program_export => Some(v),
            _ => None,
        })
        .collect();
    let [version_text] = found.as_slice() else {
        let found = if found.is_empty() {
            format!(
                "no `{program_export}` export (exports: {})",
                list_or_none(&exports)
            )
        } else {
            format!("several versions ({})", found.join(", "))
        };
        return Err(ProgramError::InterfaceMismatch {
            found,
            supported: supported_list(),
        });
    };
    let interface =
        Version::parse(version_text).ok_or_else(|| ProgramError::InterfaceMismatch {
            found: format!("{PACKAGE}@{version_text} (not a MAJOR.MINOR.PATCH version)"),
            supported: supported_list(),
        })?;
    if !is_supported_by(interface, SUPPORTED) {
        return Err(ProgramError::InterfaceMismatch {
            found: format!("{PACKAGE}@{interface}"),
            supported: supported_list(),
        });
    }

    let forbidden: Vec<String> = imports
        .iter()
        .filter(|i| grant(i, interface).is_none())
        .cloned()
        .collect();
    if !forbidden.is_empty() {
        return Err(ProgramError::ForbiddenImport { imports: forbidden });
    }

    let reward_export = format!("{PACKAGE}/reward@{version_text}");
    let has_reward = exports.contains(&reward_export);
    Ok(ProgramInfo {
        interface,
        exports,
        imports,
        has_reward,
    })
}

/// How the sandbox satisfies an import a program may have.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Grant {
    /// Our own interfaces of the program's version: `host` (logging) and `types`.
    Hymes,
    /// Plumbing that Rust's standard library for wasm32-wasip2 always imports (environment, exit,
    /// stdio, streams). Linked to stubs that trap when called: present, but no authority.
    TrapStub,
    /// `wasi:random`, virtualised: a deterministic stream, reset before every call (so `HashMap`
    /// works and a program stays a pure function).
    Deterministic,
}

/// std's wasm32-wasip2 plumbing, see [`Grant::TrapStub`].
const STD_PLUMBING: &[&str] = &[
    "wasi:cli/environment",
    "wasi:cli/exit",
    "wasi:cli/stdin",
    "wasi:cli/stdout",
    "wasi:cli/stderr",
    "wasi:cli/terminal-input",
    "wasi:cli/terminal-output",
    "wasi:cli/terminal-stdin",
    "wasi:cli/terminal-stdout",
    "wasi:cli/terminal-stderr",
    "wasi:io/error",
    "wasi:io/poll",
    "wasi:io/streams",
];

/// The WASI 0.2 random interfaces, see [`Grant::Deterministic`].
pub(crate) const RANDOM: &[&str] = &[
    "wasi:random/random",
    "wasi:random/insecure",
    "wasi:random/insecure-seed",
];

/// How `import` is granted to a program implementing `interface`; `None` when it is forbidden
/// (files, sockets, clocks, HTTP, anything unknown).
pub fn grant(import: &str, interface: Version) -> Option<Grant> {
    let (base, Some(version)) = split_version(import) else {
        return None;
    };
    let version = Version::parse(version)?;
    if base == format!("{PACKAGE}/host") || base == format!("{PACKAGE}/types") {
        return (version.major == interface.major && version.minor == interface.minor)
            .then_some(Grant::Hymes);
    }
    let wasi_0_2 = version.major == 0 && version.minor == 2;
    if wasi_0_2 && STD_PLUMBING.contains(&base) {
        return Some(Grant::TrapStub);
    }
    if wasi_0_2 && RANDOM.contains(&base) {
        return Some(Grant::Deterministic);
    }
    None
}

fn list_or_none(items: &[String]) -> String {
    if items.is_empty() {
        "none".to_string()
    } else {
        items.join(", ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn versions_parse_strictly() {
        assert_eq!(
            Version::parse("0.1.0"),
            Some(Version {
                major: 0,
                minor: 1,
                patch: 0
            })
        );
        assert_eq!(Version::parse("0.1"), None);
        assert_eq!(Version::parse("0.1.0.1"), None);
        assert_eq!(Version::parse("a.b.c"), None);
        assert_eq!(
            split_version("hymes:program/program@0.1.0"),
            ("hymes:program/program", Some("0.1.0"))
        );
    }

    #[test]
    fn support_is_by_major_and_minor() {
        let v = |major, minor, patch| Version {
            major,
            minor,
            patch,
        };
        let list = [v(0, 1, 0), v(0, 2, 0), v(1, 0, 0)];
        assert!(is_supported_by(v(0, 1, 7), &list));
        assert!(is_supported_by(v(0, 2, 0), &list));
        assert!(is_supported_by(v(1, 0, 3), &list));
        assert!(!is_supported_by(v(0, 3, 0), &list), "a newer minor");
        assert!(!is_supported_by(v(1, 1, 0), &list), "a newer minor");
        assert!(!is_supported_by(v(2, 0, 0), &list), "an unknown major");
        assert!(
            !is_supported_by(v(0, 0, 9), &list),
            "an older, unlisted minor"
        );
        assert!(is_supported_by(SUPPORTED[0], SUPPORTED));
    }

    #[test]
    fn only_granted_imports_pass() {
        let v = SUPPORTED[0];
        assert_eq!(grant("hymes:program/host@0.1.0", v), Some(Grant::Hymes));
        assert_eq!(grant("hymes:program/host@0.2.0", v), None);
        let v2 = SUPPORTED[1];
        assert_eq!(grant("hymes:program/host@0.2.0", v2), Some(Grant::Hymes));
        assert_eq!(grant("hymes:program/host@0.1.0", v2), None);
        assert_eq!(grant("wasi:cli/stderr@0.2.6", v), Some(Grant::TrapStub));
        assert_eq!(
            grant("wasi:random/random@0.2.0", v),
            Some(Grant::Deterministic)
        );
        for forbidden in [
            "wasi:filesystem/types@0.2.6",
            "wasi:filesystem/preopens@0.2.6",
            "wasi:sockets/tcp@0.2.6",
            "wasi:clocks/wall-clock@0.2.6",
            "wasi:http/outgoing-handler@0.2.6",
            "wasi:cli/stderr@0.3.0",
            "wasi:cli/stderr",
            "my:own/thing@1.0.0",
        ] {
            assert_eq!(grant(forbidden, v), None, "{forbidden}");
        }
    }
}
