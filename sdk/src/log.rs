//! Logging through the host's `log` import, the one capability a program has.

use crate::Level;
use crate::bindings::hymes::program::host;

/// Log a debug line on the host.
pub fn debug(message: &str) {
    host::log(Level::Debug, message);
}

/// Log an info line on the host.
pub fn info(message: &str) {
    host::log(Level::Info, message);
}

/// Log a warning on the host.
pub fn warn(message: &str) {
    host::log(Level::Warn, message);
}

/// Log an error on the host.
pub fn error(message: &str) {
    host::log(Level::Error, message);
}
