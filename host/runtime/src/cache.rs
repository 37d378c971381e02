//! The compiled-code cache: a component compiled once is kept as wasmtime's serialized code, so a
//! big program (a Python component takes 12-19 s to compile) is compiled once per machine, not
//! at every `hymes check`, `run`, `bench`, `validate`, `replay` or `inspect`.
//!
//! ```text
//! <dir>/<key>.cwasm     key = sha256("hymes code cache" | format | hymes version |
//!                                    wasmtime's precompile compatibility hash of the engine |
//!                                    sha256 of the component's bytes)
//!
//! entry = code | MAGIC (8) | key (32) | sha256(key | code) (32) | code length, u64 LE (8)
//! ```
//!
//! The code comes first so that wasmtime maps the entry file as it is (`deserialize_file`: no
//! copy of a Python program's 40 MiB of code, and its memory image mapped from the file instead
//! of copied); the trailer after it is bytes the code's ELF image does not refer to.
//!
//! Deserializing compiled code is `unsafe` in wasmtime (it is machine code run as is), so this
//! cache deserializes only what it wrote itself, and checks that first:
//! - the directory is the user's alone: created 0700, and refused (the caller compiles without
//!   it) when it is group- or world-writable or owned by someone else, and so is a directory with
//!   a parent another user could write to or owned by someone but root or this user (as ssh's
//!   `StrictModes` checks a key's path; a parent with the sticky bit, like `/tmp`, is allowed:
//!   others cannot rename or remove what is this user's in it). Whoever can write a parent can
//!   put another directory in the cache's place;
//! - an entry is written to a temporary file in the directory and renamed into place, so a reader
//!   sees a whole entry or none, and an entry is never written in place (a process that mapped
//!   it keeps the file it mapped);
//! - an entry names its own key and carries a digest of its key and code: a truncated, corrupted
//!   or misplaced entry is detected before anything is deserialized, removed and compiled anew,
//!   and so is one that wasmtime itself refuses (another build's code);
//! - the entry is checked through an open file, and the code deserialized is that same file
//!   ([`Entry`]: on Linux wasmtime maps it through `/proc/self/fd`, elsewhere the bytes checked
//!   are read through the handle), so a file swapped in at the path after the check is never
//!   the one loaded.
//!
//! The key covers everything compiled code depends on: the component's bytes, the engine's
//! target, compiler flags, tunables and wasm features (wasmtime's hash, which also names its own
//! version) and hymes's version. The sandbox's [`crate::Limits`] do not change code generation
//! (the stack bound is checked at run time), so they are not part of it.
//!
//! Where: `$HYMES_CACHE_DIR`, else `$XDG_CACHE_HOME/hymes`, else `~/.cache/hymes`
//! (`%LOCALAPPDATA%\hymes` on Windows); `HYMES_NO_CACHE=1` turns it off. The directory is kept
//! within [`MAX_CACHE_BYTES`]: after each write the least recently used entries (a hit touches
//! its entry) are removed until the rest fit, and so are temporary files a writer left behind an
//! hour ago or more. Deleting the directory empties it.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use sha2::{Digest, Sha256};
use wasmtime::Engine;

/// The environment variable naming the cache directory.
pub const CACHE_DIR_ENV: &str = "HYMES_CACHE_DIR";
/// The environment variable that turns the cache off (any value but empty or `0`).
pub const NO_CACHE_ENV: &str = "HYMES_NO_CACHE";

/// The first bytes of every entry's trailer (the last one is the entry format's version: 1 put
/// the header first).
const MAGIC: &[u8; 8] = b"hymesc\0\x02";
/// Magic, key, digest and length.
const TRAILER_BYTES: usize = 8 + 32 + 32 + 8;
/// Largest entry read back, bytes: far above the code of the largest component accepted.
const MAX_ENTRY_BYTES: u64 = 4 << 30;
/// The most the cache directory holds, bytes: the least recently used entries go first beyond
/// it. A bundled program's code is about 1-3 MiB and a Python program's some 40 MiB, so this keeps
/// dozens of the largest.
pub const MAX_CACHE_BYTES: u64 = 2 << 30;
/// A writer's temporary file this old is left from a process that died mid-write.
const STALE_WRITE: std::time::Duration = std::time::Duration::from_secs(3600);

/// Why the cache cannot be used. The caller compiles without it (saying so).
#[derive(Debug, thiserror::Error)]
pub enum CacheError {
    /// The directory is not the user's alone.
    #[error("refusing the code cache {}: {reason}", .path.display())]
    Unsafe { path: PathBuf, reason: String },
    /// The file system refused.
    #[error("cannot use the code cache {}: cannot {action}: {source}", .path.display())]
    Io {
        path: PathBuf,
        action: &'static str,
        source: std::io::Error,
    },
    /// Neither `HYMES_CACHE_DIR`, `XDG_CACHE_HOME` nor `HOME` says where it goes.
    #[error("no directory for the code cache: set {CACHE_DIR_ENV} (or HOME)")]
    NoDirectory,
}

/// What a cache did, counted since it was opened.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CacheStats {
    /// Loads served from an entry.
    pub hits: u64,
    /// Loads that found no usable entry.
    pub misses: u64,
    /// Entries found damaged or refused by wasmtime, and removed.
    pub discarded: u64,
    /// Entries written.
    pub written: u64,
}

/// The key of one component under one engine configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CacheKey([u8; 32]);

impl std::fmt::Display for CacheKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.iter().try_for_each(|b| write!(f, "{b:02x}"))
    }
}

impl CacheKey {
    /// The key of `component` compiled by `engine`.
    pub fn new(engine: &Engine, component: &[u8]) -> CacheKey {
        /// Feeds what `Hash` writes into a sha256 (so the key is a digest, not a 64-bit hash).
        struct Feed(Sha256);
        impl std::hash::Hasher for Feed {
            fn finish(&self) -> u64 {
                0
            }
            fn write(&mut self, bytes: &[u8]) {
                self.0.update(bytes);
            }
        }
        let mut feed = Feed(Sha256::new());
        feed.0.update(b"hymes code cache");
        feed.0.update(MAGIC);
        feed.0.update(env!("CARGO_PKG_VERSION").as_bytes());
        feed.0.update([0]);
        std::hash::Hash::hash(&engine.precompile_compatibility_hash(), &mut feed);
        feed.0.update(Sha256::digest(component));
        CacheKey(feed.0.finalize().into())
    }
}

/// A directory of compiled components (see the module docs).
#[derive(Debug)]
pub struct CodeCache {
    dir: PathBuf,
    /// A one-shot directory, removed when the cache is dropped.
    _temporary: Option<tempfile::TempDir>,
    /// The bound on the entries' bytes in all ([`MAX_CACHE_BYTES`] unless set).
    max_bytes: u64,
    hits: AtomicU64,
    misses: AtomicU64,
    discarded: AtomicU64,
    written: AtomicU64,
}

impl CodeCache {
    /// The cache in `dir`, created (0700) if missing; refused unless only this user can write it.
    pub fn open(dir: impl Into<PathBuf>) -> Result<CodeCache, CacheError> {
        let dir = dir.into();
        create_private(&dir)?;
        check_private(&dir)?;
        Ok(CodeCache::at(dir, None))
    }

    /// A private cache in a fresh temporary directory, removed when the cache is dropped: how a
    /// compiled component travels from a compiling child process when the user's cache is off.
    pub fn temporary() -> Result<CodeCache, CacheError> {
        let temp = tempfile::Builder::new()
            .prefix("hymes-code-")
            .tempdir()
            .map_err(|source| CacheError::Io {
                path: std::env::temp_dir(),
                action: "make a temporary directory",
                source,
            })?;
        let dir = temp.path().to_path_buf();
        check_private(&dir)?;
        Ok(CodeCache::at(dir, Some(temp)))
    }

    /// The user's cache as the environment says: `Ok(None)` when `HYMES_NO_CACHE` turns it off.
    pub fn from_env() -> Result<Option<CodeCache>, CacheError> {
        if std::env::var_os(NO_CACHE_ENV).is_some_and(|v| !v.is_empty() && v != "0") {
            return Ok(None);
        }
        let dir = default_dir().ok_or(CacheError::NoDirectory)?;
        CodeCache::open(dir).map(Some)
    }

    fn at(dir: PathBuf, temporary: Option<tempfile::TempDir>) -> CodeCache {
        CodeCache {
            dir,
            _temporary: temporary,
            max_bytes: MAX_CACHE_BYTES,
            hits: AtomicU64::new(0),
            misses: AtomicU64::new(0),
            discarded: AtomicU64::new(0),
            written: AtomicU64::new(0),
        }
    }

    /// The same cache kept within `max_bytes` instead of [`MAX_CACHE_BYTES`].
    pub fn with_max_bytes(mut self, max_bytes: u64) -> CodeCache {
        self.max_bytes = max_bytes;
        self
    }

    /// The directory entries live in.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// What this cache did so far.
    pub fn stats(&self) -> CacheStats {
        CacheStats {
            hits: self.hits.load(Ordering::Relaxed),
            misses: self.misses.load(Ordering::Relaxed),
            discarded: self.discarded.load(Ordering::Relaxed),
            written: self.written.load(Ordering::Relaxed),
        }
    }

    /// Where the entry of `key` lives.
    pub fn entry_path(&self, key: &CacheKey) -> PathBuf {
        self.dir.join(format!("{key}.cwasm"))
    }

    /// `key`'s entry, open, if there is one and it is whole (its digest holds); a damaged entry
    /// is removed. Counts a miss when there is none; the caller counts the hit
    /// ([`CodeCache::hit`]) once wasmtime accepted the code.
    pub(crate) fn get(&self, key: &CacheKey) -> Option<Entry> {
        let path = self.entry_path(key);
        match check_entry(&path, key) {
            Ok(Some(file)) => return Some(Entry { file }),
            Ok(None) => {}
            Err(why) => self.discard(key, &why),
        }
        self.miss(key);
        None
    }

    /// Count a load that found no usable entry.
    pub(crate) fn miss(&self, key: &CacheKey) {
        self.misses.fetch_add(1, Ordering::Relaxed);
        tracing::debug!("code cache miss: {}", self.entry_path(key).display());
    }

    /// Count a load served from the cache.
    pub(crate) fn hit(&self, key: &CacheKey) {
        self.hits.fetch_add(1, Ordering::Relaxed);
        // Recently used: the trim removes entries by age of last use.
        let touched = std::fs::File::options()
            .write(true)
            .open(self.entry_path(key))
            .and_then(|f| f.set_modified(std::time::SystemTime::now()));
        if let Err(e) = touched {
            tracing::debug!("cannot touch {}: {e}", self.entry_path(key).display());
        }
        tracing::debug!("code cache hit: {}", self.entry_path(key).display());
    }

    /// Remove `key`'s entry, saying why (damaged, or refused by wasmtime).
    pub(crate) fn discard(&self, key: &CacheKey, why: &str) {
        let path = self.entry_path(key);
        tracing::warn!(
            "code cache entry {} is unusable ({why}): removed, compiling anew",
            path.display()
        );
        let _ = std::fs::remove_file(&path);
        self.discarded.fetch_add(1, Ordering::Relaxed);
    }

    /// Write `code` as `key`'s entry: to a temporary file in the directory, then renamed into
    /// place (a concurrent reader sees the old entry, the new one or none; never part of one).
    pub(crate) fn put(&self, key: &CacheKey, code: &[u8]) -> Result<(), CacheError> {
        let io = |action, source| CacheError::Io {
            path: self.dir.clone(),
            action,
            source,
        };
        let mut file = tempfile::Builder::new()
            .prefix(".writing-")
            .tempfile_in(&self.dir)
            .map_err(|e| io("create an entry", e))?;
        let length = u64::try_from(code.len()).unwrap_or(u64::MAX);
        file.write_all(code)
            .and_then(|()| file.write_all(MAGIC))
            .and_then(|()| file.write_all(&key.0))
            .and_then(|()| file.write_all(&digest(key, code)))
            .and_then(|()| file.write_all(&length.to_le_bytes()))
            .and_then(|()| file.flush())
            .map_err(|e| io("write an entry", e))?;
        file.persist(self.entry_path(key))
            .map_err(|e| io("move an entry into place", e.error))?;
        self.written.fetch_add(1, Ordering::Relaxed);
        tracing::debug!("code cache wrote {}", self.entry_path(key).display());
        self.trim(key);
        Ok(())
    }

    /// Remove the least recently used entries until the rest fit in the bound (never `keep`, the
    /// entry just written), and writers' temporary files left [`STALE_WRITE`] ago or more. What
    /// cannot be listed or removed is left (the cache stays usable; a later trim tries again).
    fn trim(&self, keep: &CacheKey) {
        let Ok(listing) = std::fs::read_dir(&self.dir) else {
            return;
        };
        let kept = format!("{keep}.cwasm");
        let now = std::time::SystemTime::now();
        let mut entries = Vec::new();
        let mut total = 0u64;
        for entry in listing.flatten() {
            let name = entry.file_name();
            let name = name.to_string_lossy();
            let Ok(meta) = entry.metadata() else { continue };
            let modified = meta.modified().unwrap_or(now);
            if name.starts_with(".writing-") {
                if now
                    .duration_since(modified)
                    .is_ok_and(|age| age >= STALE_WRITE)
                {
                    let _ = std::fs::remove_file(entry.path());
                }
                continue;
            }
            if !meta.is_file() || !name.ends_with(".cwasm") {
                continue;
            }
            total = total.saturating_add(meta.len());
            if name != kept {
                entries.push((modified, meta.len(), entry.path()));
            }
        }
        entries.sort_by_key(|(modified, _, _)| *modified);
        for (_, bytes, path) in entries {
            if total <= self.max_bytes {
                break;
            }
            if std::fs::remove_file(&path).is_ok() {
                total = total.saturating_sub(bytes);
                tracing::debug!("code cache evicted {}", path.display());
            }
        }
    }
}

/// The user's cache directory as the environment says (`HYMES_CACHE_DIR`, then the platform's
/// cache directory), without creating it.
pub fn default_dir() -> Option<PathBuf> {
    let var = |name| {
        std::env::var_os(name)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    };
    if let Some(dir) = var(CACHE_DIR_ENV) {
        return Some(dir);
    }
    if cfg!(windows) {
        return var("LOCALAPPDATA").map(|d| d.join("hymes"));
    }
    var("XDG_CACHE_HOME")
        .filter(|d| d.is_absolute())
        .or_else(|| var("HOME").map(|h| h.join(".cache")))
        .map(|d| d.join("hymes"))
}

/// An entry whose contents were checked, held open: what is deserialized is this file, whatever
/// has happened at its path since.
#[derive(Debug)]
pub(crate) struct Entry {
    file: std::fs::File,
}

impl Entry {
    /// Everything in the checked file, read through the handle.
    fn bytes(&self) -> std::io::Result<Vec<u8>> {
        use std::io::{Read, Seek, SeekFrom};
        let mut file = &self.file;
        file.seek(SeekFrom::Start(0))?;
        let mut bytes = Vec::new();
        file.read_to_end(&mut bytes)?;
        Ok(bytes)
    }

    /// The compiled component in the checked file.
    ///
    /// # Safety
    ///
    /// As [`wasmtime::component::Component::deserialize_file`]: the file must hold code that
    /// wasmtime serialized. The cache checked it is whole and its own (see the module docs).
    #[allow(unsafe_code)]
    pub(crate) unsafe fn deserialize(
        &self,
        engine: &Engine,
    ) -> wasmtime::Result<wasmtime::component::Component> {
        #[cfg(target_os = "linux")]
        {
            use std::os::fd::AsRawFd;
            // The open file itself, not whatever the path names now: mapped, not copied.
            let fd = PathBuf::from(format!("/proc/self/fd/{}", self.file.as_raw_fd()));
            if fd.exists() {
                // SAFETY: the caller's contract; `fd` is the very file that was checked.
                return unsafe { wasmtime::component::Component::deserialize_file(engine, &fd) };
            }
        }
        let bytes = self.bytes()?;
        // SAFETY: the caller's contract; these are the checked file's bytes.
        unsafe { wasmtime::component::Component::deserialize(engine, &bytes) }
    }
}

/// sha256 of an entry's key and code.
fn digest(key: &CacheKey, code: &[u8]) -> [u8; 32] {
    let mut h = Sha256::new();
    h.update(key.0);
    h.update(code);
    h.finalize().into()
}

/// `path`'s file, open, when it is a whole entry of `key`: `Ok(None)` when there is none,
/// `Err(why)` when it is not whole. The code is hashed as it streams past (a Python program's is
/// some 40 MiB: no copy of it is kept; wasmtime maps the file).
fn check_entry(path: &Path, key: &CacheKey) -> Result<Option<std::fs::File>, String> {
    use std::io::{Read, Seek, SeekFrom};
    let cannot = |e: std::io::Error| format!("cannot read it: {e}");
    let mut file = match std::fs::File::open(path) {
        Ok(file) => file,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(cannot(e)),
    };
    let meta = file.metadata().map_err(cannot)?;
    if !meta.is_file() {
        return Err("not a file".into());
    }
    let size = meta.len();
    if size > MAX_ENTRY_BYTES {
        return Err(format!("{size} bytes, more than any entry"));
    }
    let Some(code_len) = size.checked_sub(TRAILER_BYTES as u64) else {
        return Err(format!("{size} bytes, shorter than its trailer"));
    };
    let mut trailer = [0u8; TRAILER_BYTES];
    file.seek(SeekFrom::Start(code_len))
        .and_then(|_| file.read_exact(&mut trailer))
        .map_err(cannot)?;
    let (magic, rest) = trailer.split_at(8);
    let (stored_key, rest) = rest.split_at(32);
    let (stored_digest, length) = rest.split_at(32);
    if magic != MAGIC {
        return Err("not an entry of this cache format".into());
    }
    if stored_key != key.0 {
        return Err("it holds another key's code".into());
    }
    let mut le = [0; 8];
    le.copy_from_slice(length);
    if u64::from_le_bytes(le) != code_len {
        return Err(format!(
            "{code_len} bytes of code where it says {} (truncated?)",
            u64::from_le_bytes(le)
        ));
    }
    let mut hash = Sha256::new();
    hash.update(key.0);
    file.seek(SeekFrom::Start(0)).map_err(cannot)?;
    let mut code = (&file).take(code_len);
    let mut buffer = vec![0u8; 1 << 20];
    let mut read = 0u64;
    loop {
        let n = code.read(&mut buffer).map_err(cannot)?;
        if n == 0 {
            break;
        }
        hash.update(&buffer[..n]);
        read += n as u64;
    }
    if read != code_len {
        return Err(format!(
            "{read} bytes of code where it says {code_len} (truncated?)"
        ));
    }
    if stored_digest != hash.finalize().as_slice() {
        return Err("its digest does not match its contents".into());
    }
    Ok(Some(file))
}

/// Create `dir` (and missing parents) readable and writable by its owner only.
fn create_private(dir: &Path) -> Result<(), CacheError> {
    let mut builder = std::fs::DirBuilder::new();
    builder.recursive(true);
    #[cfg(unix)]
    std::os::unix::fs::DirBuilderExt::mode(&mut builder, 0o700);
    builder.create(dir).map_err(|source| CacheError::Io {
        path: dir.to_path_buf(),
        action: "create it",
        source,
    })
}

/// Refuse a directory another user could write to (entries there could be anyone's code).
fn check_private(dir: &Path) -> Result<(), CacheError> {
    let meta = std::fs::metadata(dir).map_err(|source| CacheError::Io {
        path: dir.to_path_buf(),
        action: "read its metadata",
        source,
    })?;
    let unsafe_dir = |reason: String| CacheError::Unsafe {
        path: dir.to_path_buf(),
        reason,
    };
    if !meta.is_dir() {
        return Err(unsafe_dir("not a directory".into()));
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        let me = rustix::process::geteuid().as_raw();
        if meta.uid() != me {
            return Err(unsafe_dir(format!(
                "owned by user {}, not by this user ({me})",
                meta.uid()
            )));
        }
        let mode = meta.mode() & 0o7777;
        if mode & 0o022 != 0 {
            return Err(unsafe_dir(format!(
                "mode {mode:04o}: others can write to it (chmod 700 it, or choose another with \
                 {CACHE_DIR_ENV})"
            )));
        }
        check_parents(dir, me).map_err(unsafe_dir)?;
    }
    Ok(())
}

/// Refuse a directory with a parent someone else could write to or own (ssh's `StrictModes`):
/// each parent of its real path must be owned by root or `me`, and writable by no one else
/// unless its sticky bit keeps others from renaming or removing what is not theirs.
#[cfg(unix)]
fn check_parents(dir: &Path, me: u32) -> Result<(), String> {
    use std::os::unix::fs::MetadataExt;
    let real = std::fs::canonicalize(dir).map_err(|e| format!("cannot resolve its path: {e}"))?;
    for parent in real.ancestors().skip(1) {
        let meta = std::fs::metadata(parent)
            .map_err(|e| format!("cannot read its parent {}: {e}", parent.display()))?;
        let (owner, mode) = (meta.uid(), meta.mode() & 0o7777);
        if owner != 0 && owner != me {
            return Err(format!(
                "its parent {} is owned by user {owner}, not by root or this user ({me}); \
                 choose another with {CACHE_DIR_ENV}",
                parent.display()
            ));
        }
        if mode & 0o022 != 0 && mode & 0o1000 == 0 {
            return Err(format!(
                "its parent {} has mode {mode:04o}: others can write to it and put another \
                 directory in the cache's place (chmod go-w it, or choose another with \
                 {CACHE_DIR_ENV})",
                parent.display()
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir()
            .join(format!("hymes-cache-test-{}", std::process::id()))
            .join(name);
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    fn key(byte: u8) -> CacheKey {
        CacheKey([byte; 32])
    }

    /// The code of `key`'s entry, if the cache serves it.
    fn code(cache: &CodeCache, key: &CacheKey) -> Option<Vec<u8>> {
        let bytes = cache.get(key)?.bytes().unwrap();
        Some(bytes[..bytes.len() - TRAILER_BYTES].to_vec())
    }

    #[test]
    fn an_entry_reads_back_as_written() {
        let cache = CodeCache::open(scratch("roundtrip")).unwrap();
        assert_eq!(code(&cache, &key(1)), None);
        cache.put(&key(1), b"some code").unwrap();
        assert_eq!(code(&cache, &key(1)).as_deref(), Some(&b"some code"[..]));
        assert_eq!(
            cache.stats(),
            CacheStats {
                misses: 1,
                written: 1,
                ..CacheStats::default()
            }
        );
        // Nothing but the entry is left behind (the temporary file was renamed).
        let names: Vec<_> = std::fs::read_dir(cache.dir())
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        assert_eq!(names, [format!("{}.cwasm", key(1))]);
    }

    #[test]
    fn the_least_recently_used_entries_go_when_the_cache_is_full() {
        // Room for two 100-byte entries and their trailers.
        let cache = CodeCache::open(scratch("trim"))
            .unwrap()
            .with_max_bytes(2 * (100 + TRAILER_BYTES as u64));
        let code = [7u8; 100];
        let old = std::time::SystemTime::now() - std::time::Duration::from_secs(60);
        for k in 1..=2 {
            cache.put(&key(k), &code).unwrap();
            // Distinct ages on any file system's clock: 1 the oldest.
            let age = old + std::time::Duration::from_secs(u64::from(k));
            std::fs::File::options()
                .write(true)
                .open(cache.entry_path(&key(k)))
                .and_then(|f| f.set_modified(age))
                .unwrap();
        }
        // Using 1 makes 2 the least recently used.
        assert!(cache.get(&key(1)).is_some());
        cache.hit(&key(1));
        // A writer that died an hour ago left this.
        let stale = cache.dir().join(".writing-dead");
        std::fs::write(&stale, b"half an entry").unwrap();
        std::fs::File::options()
            .write(true)
            .open(&stale)
            .and_then(|f| f.set_modified(old - STALE_WRITE))
            .unwrap();
        cache.put(&key(3), &code).unwrap();
        assert!(cache.get(&key(1)).is_some(), "used last: kept");
        assert!(cache.get(&key(3)).is_some(), "just written: kept");
        assert!(
            !cache.entry_path(&key(2)).exists(),
            "least recently used: evicted"
        );
        assert!(!stale.exists(), "a dead writer's file is removed");
        // An entry larger than the whole bound is still kept (it was just written).
        let tiny = CodeCache::open(scratch("trim-tiny"))
            .unwrap()
            .with_max_bytes(10);
        tiny.put(&key(4), &code).unwrap();
        assert!(tiny.get(&key(4)).is_some());
    }

    #[test]
    fn a_damaged_entry_is_detected_and_removed() {
        let cache = CodeCache::open(scratch("damaged")).unwrap();
        let path = cache.entry_path(&key(2));
        let code = vec![7u8; 1000];
        type Spoil = fn(&mut Vec<u8>);
        let damage: [(&str, Spoil); 6] = [
            ("a flipped code byte", |b| b[10] ^= 1),
            ("truncated", |b| b.truncate(b.len() - 1)),
            ("cut inside the trailer", |b| b.truncate(20)),
            ("a longer length", |b| {
                let at = b.len() - 8;
                b[at] += 1
            }),
            ("another magic", |b| {
                let at = b.len() - TRAILER_BYTES;
                b[at] = b'X'
            }),
            ("a byte appended", |b| b.push(0)),
        ];
        for (i, (what, spoil)) in damage.iter().enumerate() {
            cache.put(&key(2), &code).unwrap();
            let mut bytes = std::fs::read(&path).unwrap();
            spoil(&mut bytes);
            std::fs::write(&path, bytes).unwrap();
            assert!(cache.get(&key(2)).is_none(), "{what}");
            assert!(!path.exists(), "{what}: the entry is removed");
            assert_eq!(cache.stats().discarded, i as u64 + 1, "{what}");
        }
        // An entry moved under another key's name is not that key's code.
        cache.put(&key(3), &code).unwrap();
        std::fs::rename(cache.entry_path(&key(3)), &path).unwrap();
        assert!(cache.get(&key(2)).is_none());
    }

    #[test]
    fn an_entry_swapped_after_its_check_is_not_what_is_read() {
        let cache = CodeCache::open(scratch("swapped")).unwrap();
        cache.put(&key(5), b"the checked code").unwrap();
        let entry = cache.get(&key(5)).expect("a whole entry");
        // Another file renamed into the entry's place after the check (what a writer of the
        // directory could do between a check by path and a load by path).
        let other = cache.dir().join("other");
        std::fs::write(&other, b"someone else's code, not checked").unwrap();
        std::fs::rename(&other, cache.entry_path(&key(5))).unwrap();
        let bytes = entry.bytes().unwrap();
        assert_eq!(&bytes[..bytes.len() - TRAILER_BYTES], b"the checked code");
        #[cfg(target_os = "linux")]
        {
            use std::os::fd::AsRawFd;
            let through_fd =
                std::fs::read(format!("/proc/self/fd/{}", entry.file.as_raw_fd())).unwrap();
            assert_eq!(through_fd, bytes, "what wasmtime maps is the checked file");
        }
    }

    #[cfg(unix)]
    #[test]
    fn a_directory_under_a_parent_others_can_write_is_refused() {
        use std::os::unix::fs::PermissionsExt;
        let parent = scratch("open-parent");
        std::fs::create_dir_all(&parent).unwrap();
        let dir = parent.join("cache");
        for (mode, refused) in [
            (0o777, true),
            (0o775, true),
            (0o1777, false),
            (0o755, false),
        ] {
            std::fs::set_permissions(&parent, std::fs::Permissions::from_mode(mode)).unwrap();
            let opened = CodeCache::open(&dir);
            match (refused, opened) {
                (true, Err(e)) => assert!(
                    e.to_string().contains(&format!(
                        "its parent {} has mode {mode:04o}: others can write to it",
                        std::fs::canonicalize(&parent).unwrap().display()
                    )),
                    "{e}"
                ),
                (false, Ok(_)) => {}
                (true, Ok(_)) => panic!("a cache under a {mode:04o} parent was accepted"),
                (false, Err(e)) => panic!("a cache under a {mode:04o} parent was refused: {e}"),
            }
        }
        // Through a symbolic link the real parents are checked.
        std::fs::set_permissions(&parent, std::fs::Permissions::from_mode(0o777)).unwrap();
        let link = scratch("link-to-open");
        std::fs::create_dir_all(link.parent().unwrap()).unwrap();
        std::os::unix::fs::symlink(&dir, &link).unwrap();
        assert!(CodeCache::open(&link).is_err());
        std::fs::set_permissions(&parent, std::fs::Permissions::from_mode(0o755)).unwrap();
    }

    #[cfg(unix)]
    #[test]
    fn a_directory_others_can_write_is_refused() {
        use std::os::unix::fs::PermissionsExt;
        let dir = scratch("shared");
        let cache = CodeCache::open(&dir).unwrap();
        // Created for this user alone.
        let mode = std::fs::metadata(cache.dir()).unwrap().permissions().mode();
        assert_eq!(mode & 0o777, 0o700);
        for mode in [0o777, 0o770, 0o722] {
            std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(mode)).unwrap();
            let e = CodeCache::open(&dir).unwrap_err();
            assert!(
                e.to_string()
                    .contains(&format!("mode {mode:04o}: others can write to it")),
                "{e}"
            );
        }
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).unwrap();
        CodeCache::open(&dir).unwrap();
        // A file is no cache directory.
        let file = dir.join("file");
        std::fs::write(&file, b"").unwrap();
        assert!(CodeCache::open(&file).is_err());
    }

    #[test]
    fn the_key_follows_the_bytes_and_the_engine_configuration() {
        let engine = |nan: bool| {
            let mut config = wasmtime::Config::new();
            config.cranelift_nan_canonicalization(nan);
            Engine::new(&config).unwrap()
        };
        let (a, b) = (engine(true), engine(false));
        assert_eq!(
            CacheKey::new(&a, b"bytes"),
            CacheKey::new(&engine(true), b"bytes")
        );
        assert_ne!(CacheKey::new(&a, b"bytes"), CacheKey::new(&a, b"bytez"));
        assert_ne!(CacheKey::new(&a, b"bytes"), CacheKey::new(&b, b"bytes"));
        let fuel = Engine::new(wasmtime::Config::new().consume_fuel(true)).unwrap();
        assert_ne!(
            CacheKey::new(&Engine::default(), b"bytes"),
            CacheKey::new(&fuel, b"bytes")
        );
    }

    #[test]
    fn a_temporary_cache_is_private_and_removed_when_dropped() {
        let cache = CodeCache::temporary().unwrap();
        let dir = cache.dir().to_path_buf();
        cache.put(&key(4), b"code").unwrap();
        assert!(dir.exists());
        drop(cache);
        assert!(!dir.exists());
    }
}
