//! Which interface versions a host admits: an artifact whose manifest names an unknown major, a
//! newer minor than the host's newest of that major, or an older minor the host dropped is
//! refused naming both sides; a supported one (any patch) runs. The rule itself is
//! [`hymes_runtime::is_supported_by`]; this module words the refusal.

use hymes_runtime::{PACKAGE, Version, is_supported_by};

/// Why an interface version is refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum InterfaceError {
    /// No supported version has this major.
    #[error(
        "the artifact implements {PACKAGE}@{found}, an unknown major version; this host supports {supported}"
    )]
    UnknownMajor { found: Version, supported: String },
    /// Same major, newer minor than any supported.
    #[error(
        "the artifact implements {PACKAGE}@{found}, newer than this host's {newest}; this host supports {supported}"
    )]
    NewerMinor {
        found: Version,
        newest: String,
        supported: String,
    },
    /// An older minor that is no longer supported.
    #[error(
        "the artifact implements {PACKAGE}@{found}, which this host no longer supports; it supports {supported}"
    )]
    Dropped { found: Version, supported: String },
}

/// Admit `found` when `supported` lists its major.minor; otherwise say how it differs.
pub fn check_interface(found: Version, supported: &[Version]) -> Result<(), InterfaceError> {
    if is_supported_by(found, supported) {
        return Ok(());
    }
    let list = || {
        supported
            .iter()
            .map(minor_series)
            .collect::<Vec<_>>()
            .join(", ")
    };
    let newest_same_major = supported
        .iter()
        .filter(|s| s.major == found.major)
        .max_by_key(|s| s.minor);
    Err(match newest_same_major {
        None => InterfaceError::UnknownMajor {
            found,
            supported: list(),
        },
        Some(newest) if found.minor > newest.minor => InterfaceError::NewerMinor {
            found,
            newest: minor_series(newest),
            supported: list(),
        },
        Some(_) => InterfaceError::Dropped {
            found,
            supported: list(),
        },
    })
}

/// `hymes:program@0.1.x`.
fn minor_series(v: &Version) -> String {
    format!("{PACKAGE}@{}.{}.x", v.major, v.minor)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(major: u32, minor: u32, patch: u32) -> Version {
        Version {
            major,
            minor,
            patch,
        }
    }

    #[test]
    fn older_supported_runs_newer_minor_and_unknown_major_are_refused_naming_both() {
        let host = [v(1, 2, 0), v(1, 3, 0)];
        assert_eq!(
            check_interface(v(1, 2, 5), &host),
            Ok(()),
            "older supported"
        );
        assert_eq!(check_interface(v(1, 3, 0), &host), Ok(()));

        let e = check_interface(v(1, 4, 0), &host).unwrap_err().to_string();
        assert!(e.contains("hymes:program@1.4.0"), "{e}");
        assert!(
            e.contains("newer than this host's hymes:program@1.3.x"),
            "{e}"
        );

        let e = check_interface(v(2, 0, 0), &host).unwrap_err().to_string();
        assert!(e.contains("hymes:program@2.0.0, an unknown major"), "{e}");
        assert!(
            e.contains("hymes:program@1.2.x, hymes:program@1.3.x"),
            "{e}"
        );

        let e = check_interface(v(1, 1, 0), &host).unwrap_err();
        assert!(matches!(e, InterfaceError::Dropped { .. }), "{e}");
    }

    #[test]
    fn todays_host_runs_0_1_to_0_4() {
        let host = hymes_runtime::SUPPORTED;
        assert_eq!(check_interface(v(0, 1, 3), host), Ok(()));
        assert_eq!(check_interface(v(0, 2, 0), host), Ok(()));
        assert_eq!(check_interface(v(0, 3, 1), host), Ok(()));
        assert_eq!(check_interface(v(0, 4, 0), host), Ok(()));
        assert!(check_interface(v(0, 5, 0), host).is_err());
        assert!(check_interface(v(1, 0, 0), host).is_err());
    }
}
