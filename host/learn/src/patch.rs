//! Unified diffs, as a chat model writes them: `--- a/src/lib.rs`, `+++ b/src/lib.rs`, hunks
//! `@@ -l,s +l,s @@`. A hunk applies where its old lines (context and removals) match, at the
//! line it names or the nearest place they match (models miscount lines); one that matches
//! nowhere refuses the whole diff, naming the file and the hunk. Paths stay inside the
//! workspace: absolute paths and `..` are refused.

use std::path::{Component, Path, PathBuf};

/// One hunk: where it starts in the old file (1-based) and its lines, each with its tag
/// (`' '` context, `'-'` removed, `'+'` added).
#[derive(Debug, Clone, PartialEq)]
struct Hunk {
    old_start: usize,
    header: String,
    lines: Vec<(char, String)>,
}

/// One file's part of a diff.
#[derive(Debug, Clone, PartialEq)]
struct FilePatch {
    /// The path the diff writes (its `+++` side; the `---` side when that is /dev/null).
    path: String,
    /// Created (`--- /dev/null`).
    new_file: bool,
    hunks: Vec<Hunk>,
}

fn strip_prefix(path: &str) -> &str {
    // `--- a/src/lib.rs\t2024-...`: the path ends at a tab.
    let path = path.split('\t').next().unwrap_or(path).trim();
    path.strip_prefix("a/")
        .or_else(|| path.strip_prefix("b/"))
        .unwrap_or(path)
}

fn parse(text: &str) -> Result<Vec<FilePatch>, String> {
    let lines: Vec<&str> = text.lines().collect();
    let mut files: Vec<FilePatch> = Vec::new();
    let mut i = 0;
    while i < lines.len() {
        let line = lines[i];
        if let (Some(old), Some(new)) = (
            line.strip_prefix("--- "),
            lines.get(i + 1).and_then(|l| l.strip_prefix("+++ ")),
        ) {
            let (old, new) = (strip_prefix(old), strip_prefix(new));
            if new == "/dev/null" {
                return Err(format!(
                    "the diff deletes {old}: deleting files is not allowed"
                ));
            }
            files.push(FilePatch {
                path: new.to_string(),
                new_file: old == "/dev/null",
                hunks: Vec::new(),
            });
            i += 2;
            continue;
        }
        if let Some(rest) = line.strip_prefix("@@ ") {
            let file = files
                .last_mut()
                .ok_or_else(|| format!("hunk {line:?} before any `---`/`+++` file header"))?;
            let (old_start, old_len, new_len) = hunk_header(rest)
                .ok_or_else(|| format!("{}: unreadable hunk header {line:?}", file.path))?;
            let mut hunk = Hunk {
                old_start,
                header: line.to_string(),
                lines: Vec::new(),
            };
            let (mut old_seen, mut new_seen) = (0, 0);
            i += 1;
            while i < lines.len() && (old_seen < old_len || new_seen < new_len) {
                let l = lines[i];
                let (tag, body) = match l.chars().next() {
                    Some(c @ (' ' | '-' | '+')) => (c, &l[1..]),
                    // A blank line inside a hunk is a context line whose space was trimmed.
                    None => (' ', ""),
                    Some('\\') => {
                        i += 1;
                        continue;
                    }
                    Some(_) => {
                        return Err(format!(
                            "{}: hunk {:?} ends early at {l:?} (its header counts {old_len} old \
                             and {new_len} new lines)",
                            file.path, hunk.header
                        ));
                    }
                };
                if tag != '+' {
                    old_seen += 1;
                }
                if tag != '-' {
                    new_seen += 1;
                }
                hunk.lines.push((tag, body.to_string()));
                i += 1;
            }
            if old_seen < old_len || new_seen < new_len {
                return Err(format!(
                    "{}: hunk {:?} is cut short",
                    file.path, hunk.header
                ));
            }
            file.hunks.push(hunk);
            continue;
        }
        i += 1;
    }
    if files.is_empty() {
        return Err("no `--- `/`+++ ` file header: not a unified diff".into());
    }
    if let Some(f) = files.iter().find(|f| f.hunks.is_empty()) {
        return Err(format!("{}: a file header with no hunk", f.path));
    }
    Ok(files)
}

/// `-l,s +l,s @@ ...` -> (old start, old length, new length); a missing length is 1.
fn hunk_header(rest: &str) -> Option<(usize, usize, usize)> {
    let mut parts = rest.split_whitespace();
    let range = |p: &str, sign: char| -> Option<(usize, usize)> {
        let p = p.strip_prefix(sign)?;
        match p.split_once(',') {
            Some((a, b)) => Some((a.parse().ok()?, b.parse().ok()?)),
            None => Some((p.parse().ok()?, 1)),
        }
    };
    let (old_start, old_len) = range(parts.next()?, '-')?;
    let (_, new_len) = range(parts.next()?, '+')?;
    Some((old_start, old_len, new_len))
}

/// A diff's path as a path under `root`, refusing one that would leave it.
pub(crate) fn inside(root: &Path, path: &str) -> Result<PathBuf, String> {
    let p = Path::new(path);
    if path.is_empty()
        || p.components()
            .any(|c| !matches!(c, Component::Normal(_) | Component::CurDir))
    {
        return Err(format!(
            "{path:?}: a path outside the workspace (absolute or with ..)"
        ));
    }
    Ok(root.join(p))
}

/// Where the old lines of `hunk` match in `file`, nearest to where it says.
fn locate(file: &[String], hunk: &Hunk, offset: isize) -> Option<usize> {
    let old: Vec<&str> = hunk
        .lines
        .iter()
        .filter(|(t, _)| *t != '+')
        .map(|(_, l)| l.as_str())
        .collect();
    let matches_at = |at: usize| {
        at + old.len() <= file.len()
            && old
                .iter()
                .zip(&file[at..])
                .all(|(a, b)| a.trim_end() == b.trim_end())
    };
    let wanted = (hunk.old_start.saturating_sub(1) as isize + offset).max(0) as usize;
    // An empty old side (a pure insertion) goes where the header says.
    if old.is_empty() {
        return (wanted <= file.len()).then_some(wanted);
    }
    (0..=file.len()).find_map(|d| {
        [wanted.checked_sub(d), Some(wanted + d)]
            .into_iter()
            .flatten()
            .find(|&at| matches_at(at))
    })
}

/// Apply `diff` to the files under `root`; `allowed` says which paths it may write. Nothing is
/// written unless every hunk of every file applies. Returns the files written.
pub fn apply(
    root: &Path,
    diff: &str,
    allowed: impl Fn(&str) -> bool,
) -> Result<Vec<PathBuf>, String> {
    let files = parse(diff)?;
    let mut out: Vec<(PathBuf, String)> = Vec::new();
    for f in &files {
        let path = inside(root, &f.path)?;
        if !allowed(&f.path) {
            return Err(format!("{}: the diff may not write this file", f.path));
        }
        let text = if f.new_file {
            String::new()
        } else {
            std::fs::read_to_string(&path).map_err(|e| format!("{}: cannot read: {e}", f.path))?
        };
        let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
        let mut offset: isize = 0;
        for h in &f.hunks {
            let at = locate(&lines, h, offset).ok_or_else(|| {
                format!(
                    "{}: hunk {:?} does not match the file anywhere",
                    f.path, h.header
                )
            })?;
            let old_len = h.lines.iter().filter(|(t, _)| *t != '+').count();
            let new: Vec<String> = h
                .lines
                .iter()
                .filter(|(t, _)| *t != '-')
                .map(|(_, l)| l.clone())
                .collect();
            // Where the next hunk should be: this one's drift plus the lines it added.
            offset = at as isize - h.old_start.saturating_sub(1) as isize + new.len() as isize
                - old_len as isize;
            lines.splice(at..at + old_len, new);
        }
        let mut text = lines.join("\n");
        text.push('\n');
        out.push((path, text));
    }
    let mut written = Vec::new();
    for (path, text) in out {
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)
                .map_err(|e| format!("{}: cannot create: {e}", parent.display()))?;
        }
        std::fs::write(&path, text)
            .map_err(|e| format!("{}: cannot write: {e}", path.display()))?;
        written.push(path);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn root(name: &str, lib: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("hymes-learn-patch-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("src")).unwrap();
        std::fs::write(dir.join("src/lib.rs"), lib).unwrap();
        dir
    }

    const LIB: &str = "fn a() {}\nfn b() {\n    1\n}\nfn c() {}\n";

    #[test]
    fn a_hunk_applies_even_where_the_model_miscounted_lines() {
        let dir = root("ok", LIB);
        // The header says line 7; the lines are at 2.
        let diff =
            "--- a/src/lib.rs\n+++ b/src/lib.rs\n@@ -7,3 +7,3 @@\n fn b() {\n-    1\n+    2\n }\n";
        let written = apply(&dir, diff, |_| true).unwrap();
        assert_eq!(written, vec![dir.join("src/lib.rs")]);
        assert_eq!(
            std::fs::read_to_string(dir.join("src/lib.rs")).unwrap(),
            "fn a() {}\nfn b() {\n    2\n}\nfn c() {}\n"
        );
    }

    #[test]
    fn two_hunks_and_a_new_file() {
        let dir = root("two", LIB);
        let diff = "--- src/lib.rs\n+++ src/lib.rs\n@@ -1,1 +1,2 @@\n fn a() {}\n+fn a2() {}\n@@ -5 +6 @@\n-fn c() {}\n+fn c2() {}\n--- /dev/null\n+++ b/src/extra.rs\n@@ -0,0 +1 @@\n+pub fn x() {}\n";
        apply(&dir, diff, |_| true).unwrap();
        assert_eq!(
            std::fs::read_to_string(dir.join("src/lib.rs")).unwrap(),
            "fn a() {}\nfn a2() {}\nfn b() {\n    1\n}\nfn c2() {}\n"
        );
        assert_eq!(
            std::fs::read_to_string(dir.join("src/extra.rs")).unwrap(),
            "pub fn x() {}\n"
        );
    }

    #[test]
    fn bad_diffs_are_refused_naming_what_is_wrong_and_write_nothing() {
        let dir = root("bad", LIB);
        let cases = [
            ("just some text", "not a unified diff"),
            (
                "--- a/src/lib.rs\n+++ b/src/lib.rs\n@@ -1 +1 @@\n-fn zzz() {}\n+fn y() {}\n",
                "does not match",
            ),
            (
                "--- a/../../etc/passwd\n+++ b/../../etc/passwd\n@@ -1 +1 @@\n-x\n+y\n",
                "outside the workspace",
            ),
            (
                "--- a/build.rs\n+++ b/build.rs\n@@ -0,0 +1 @@\n+fn main() {}\n",
                "may not write",
            ),
            (
                "--- a/src/lib.rs\n+++ b/src/lib.rs\n@@ -1,3 +1,3 @@\n fn a() {}\n",
                "cut short",
            ),
            ("--- a/src/lib.rs\n+++ /dev/null\n", "deleting"),
            (
                "--- a/src/lib.rs\n+++ b/src/lib.rs\n@@ nonsense @@\n",
                "unreadable hunk header",
            ),
        ];
        for (diff, expected) in cases {
            let e = apply(&dir, diff, |p| p.starts_with("src/") || p.contains("..")).unwrap_err();
            assert!(e.contains(expected), "{diff:?}: {e}");
        }
        assert_eq!(
            std::fs::read_to_string(dir.join("src/lib.rs")).unwrap(),
            LIB
        );
    }
}
