//! The compiled-code cache with real components: a second load is a hit and compiles nothing, a
//! damaged entry is compiled anew, and code from the cache behaves as freshly compiled code.
//! Every cache here lives in a scratch directory, never in the user's.

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used)]

use std::path::PathBuf;

use hymes_runtime::{CacheStats, CodeCache, Limits, Program, Sandbox, smoke};
use hymes_tests::fixtures;

fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join("code-cache-tests")
        .join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// The first plan stage's instruction a program's `init` gives on the smoke scene.
fn first_stage(program: &mut Program) -> String {
    program
        .init(smoke::INSTRUCTION, &smoke::observation(0))
        .unwrap()
        .plan[0]
        .instruction
        .clone()
}

fn stats(hits: u64, misses: u64, discarded: u64, written: u64) -> CacheStats {
    CacheStats {
        hits,
        misses,
        discarded,
        written,
    }
}

#[test]
fn a_second_load_is_a_hit_across_caches_and_sandboxes() {
    let dir = scratch("hit");
    let bytes = fixtures().bytes("counting");
    let sandbox = Sandbox::new(Limits::default()).unwrap();
    let cache = CodeCache::open(&dir).unwrap();
    let mut compiled = sandbox.load_cached(&bytes, &cache).unwrap();
    assert_eq!(cache.stats(), stats(0, 1, 0, 1));
    let mut cached = sandbox.load_cached(&bytes, &cache).unwrap();
    assert_eq!(cache.stats(), stats(1, 1, 0, 1));
    assert_eq!(first_stage(&mut compiled), first_stage(&mut cached));
    assert_eq!(compiled.info(), cached.info());

    // Another process's view: a new cache on the same directory, a new sandbox (other limits
    // that do not change the code).
    let again = CodeCache::open(&dir).unwrap();
    let other = Sandbox::new(Limits {
        fuel: 1_000_000_000,
        ..Limits::default()
    })
    .unwrap();
    assert_eq!(other.cache_key(&bytes), sandbox.cache_key(&bytes));
    let mut program = other.load_from_cache(&bytes, &again).unwrap().unwrap();
    assert_eq!(again.stats(), stats(1, 0, 0, 0));
    assert_eq!(first_stage(&mut program), first_stage(&mut compiled));
}

#[test]
fn a_miss_compiles_nothing_until_asked() {
    let dir = scratch("miss");
    let bytes = fixtures().bytes("counting");
    let sandbox = Sandbox::new(Limits::default()).unwrap();
    let cache = CodeCache::open(&dir).unwrap();
    assert!(sandbox.load_from_cache(&bytes, &cache).unwrap().is_none());
    assert_eq!(cache.stats(), stats(0, 1, 0, 0));
    // What a compiling child does: compile and write, nothing instantiated.
    sandbox.precompile_into(&bytes, &cache).unwrap();
    assert!(cache.entry_path(&sandbox.cache_key(&bytes)).is_file());
    let mut program = sandbox.load_from_cache(&bytes, &cache).unwrap().unwrap();
    assert_eq!(cache.stats(), stats(1, 1, 0, 1));
    assert!(!first_stage(&mut program).is_empty());
    // Bytes the sandbox refuses before compiling are refused before the cache is looked at.
    let e = sandbox.load_from_cache(b"nothing", &cache).unwrap_err();
    assert!(e.to_string().starts_with("malformed component"), "{e}");
    assert_eq!(cache.stats().misses, 1);
}

#[test]
fn a_damaged_entry_is_removed_and_compiled_anew() {
    let dir = scratch("damaged");
    let bytes = fixtures().bytes("counting");
    let sandbox = Sandbox::new(Limits::default()).unwrap();
    let cache = CodeCache::open(&dir).unwrap();
    let mut compiled = sandbox.load_cached(&bytes, &cache).unwrap();
    let entry = cache.entry_path(&sandbox.cache_key(&bytes));
    let whole = std::fs::read(&entry).unwrap();

    // One flipped bit in the code, then the entry cut short: each detected, never deserialized.
    let mut flipped = whole.clone();
    let middle = flipped.len() / 2;
    flipped[middle] ^= 0x10;
    for (n, damaged) in [flipped, whole[..whole.len() - 100].to_vec()]
        .into_iter()
        .enumerate()
    {
        std::fs::write(&entry, damaged).unwrap();
        let mut program = sandbox.load_cached(&bytes, &cache).unwrap();
        let n = n as u64;
        assert_eq!(cache.stats(), stats(0, 2 + n, 1 + n, 2 + n));
        assert_eq!(
            std::fs::read(&entry).unwrap(),
            whole,
            "the entry is whole again"
        );
        assert_eq!(first_stage(&mut program), first_stage(&mut compiled));
    }
    sandbox.load_cached(&bytes, &cache).unwrap();
    assert_eq!(cache.stats().hits, 1);
}

#[test]
fn a_component_that_does_not_load_writes_no_entry() {
    let dir = scratch("refused");
    let sandbox = Sandbox::new(Limits::default()).unwrap();
    let cache = CodeCache::open(&dir).unwrap();
    let bytes = fixtures().bytes("wasi-fs");
    let e = sandbox.precompile_into(&bytes, &cache).unwrap_err();
    assert!(e.to_string().starts_with("forbidden import"), "{e}");
    assert!(sandbox.load_cached(&bytes, &cache).is_err());
    assert_eq!(cache.stats().written, 0);
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0);
}
