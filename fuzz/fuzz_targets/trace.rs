//! The trace reader on arbitrary bytes as an MCAP file: the strict read and the recovery read.
//! Never a panic. The reader takes a path, so each input is written to a scratch file first.
#![no_main]

use std::path::PathBuf;
use std::sync::OnceLock;

use hymes_loop::TraceReader;
use libfuzzer_sys::fuzz_target;

/// One scratch file per fuzzing process.
fn scratch() -> &'static PathBuf {
    static PATH: OnceLock<PathBuf> = OnceLock::new();
    PATH.get_or_init(|| {
        std::env::temp_dir().join(format!("hymes-fuzz-trace-{}.mcap", std::process::id()))
    })
}

fuzz_target!(|bytes: &[u8]| {
    let path = scratch();
    std::fs::write(path, bytes).expect("write the scratch trace");
    let strict = TraceReader::open(path);
    let recovered = TraceReader::recover(path);
    // A trace that reads whole recovers whole, with no damage.
    if let Ok(trace) = strict {
        let recovered = recovered.expect("a sound trace recovers");
        assert!(recovered.damage.is_none());
        assert_eq!(recovered.trace, trace);
    }
});
