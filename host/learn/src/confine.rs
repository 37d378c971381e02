//! What a candidate may reach when it is built: nothing outside its workspace.
//!
//! A candidate's build runs on this machine, and the compiler quotes what it reads into the
//! build's output, which goes into the next round's digest and so to the agent (a chat model's
//! server, for `--agent openai:...`). So before a candidate is built it is refused when:
//!
//! | what | why |
//! |---|---|
//! | a file but the program's sources changed (a Rust crate: anything outside `src/` or not `.rs`; a Python program: anything not `.py`) | `Cargo.toml` names build scripts, path dependencies and proc macros; a `build.rs` runs at build time |
//! | a symbolic link anywhere in the workspace | an `include_str!("notes.txt")` inside the workspace reads where the link points |
//! | the identifiers `include`, `include_str`, `include_bytes` in a Rust source (outside comments and string literals) | the macros read any file the compiler can; a macro of the program's own can be handed the name, so the name itself is refused, not only its call |
//! | `path` in an attribute (`#[path = "..."]`, `#[cfg_attr(..., path = "...")]`) | `mod x;` then compiles whatever file it names |
//!
//! The program's starting sources (round 0) are the user's own and are not checked.

use std::path::Path;

use crate::workspace::Language;

/// Why the candidate in `workspace` may not be built, if it may not: `changed` is what differs
/// from its parent (workspace-relative paths).
pub fn refusal(workspace: &Path, language: Language, changed: &[String]) -> Option<String> {
    for file in changed {
        let allowed = match language {
            Language::Rust => file.starts_with("src/") && file.ends_with(".rs"),
            Language::Python => file.ends_with(".py"),
        };
        if !allowed {
            return Some(format!(
                "it changed {file}: an edit may change only the program's sources ({})",
                match language {
                    Language::Rust => "src/**.rs",
                    Language::Python => "*.py",
                }
            ));
        }
    }
    let mut sources = Vec::new();
    if let Err(why) = walk(workspace, workspace, &mut sources) {
        return Some(why);
    }
    if language == Language::Rust {
        for (name, text) in &sources {
            if let Some(why) = reaches_out(text) {
                return Some(format!("{name}: {why}"));
            }
        }
    }
    None
}

/// Every Rust source under `dir`, refusing a symbolic link anywhere (the build's own `target`
/// folder aside).
fn walk(root: &Path, dir: &Path, out: &mut Vec<(String, String)>) -> Result<(), String> {
    let entries =
        std::fs::read_dir(dir).map_err(|e| format!("cannot list {}: {e}", dir.display()))?;
    for entry in entries {
        let entry = entry.map_err(|e| format!("cannot list {}: {e}", dir.display()))?;
        let path = entry.path();
        let rel = path
            .strip_prefix(root)
            .unwrap_or(&path)
            .to_string_lossy()
            .into_owned();
        if rel == "target" {
            continue;
        }
        let kind = entry
            .file_type()
            .map_err(|e| format!("cannot read {rel}: {e}"))?;
        if kind.is_symlink() {
            let to =
                std::fs::read_link(&path).map_or_else(|_| "?".into(), |p| p.display().to_string());
            return Err(format!(
                "{rel} is a symbolic link (to {to}): a candidate's files are its own"
            ));
        }
        if kind.is_dir() {
            walk(root, &path, out)?;
        } else if rel.ends_with(".rs") {
            let text =
                std::fs::read_to_string(&path).map_err(|e| format!("cannot read {rel}: {e}"))?;
            out.push((rel, text));
        }
    }
    Ok(())
}

/// Identifiers that read files at compile time.
const READERS: [&str; 3] = ["include", "include_str", "include_bytes"];

/// What in the Rust source `text` reads outside the crate at compile time, if anything.
pub(crate) fn reaches_out(text: &str) -> Option<String> {
    let tokens = tokens(text);
    // Where an attribute's brackets open: `#` `[` or `#` `!` `[`, tracked by depth.
    let mut attribute_depth: Option<usize> = None;
    let mut depth = 0usize;
    for (i, t) in tokens.iter().enumerate() {
        match t {
            Token::Punct('[') => {
                depth += 1;
                let opens = matches!(
                    (
                        i.checked_sub(1).map(|j| &tokens[j]),
                        i.checked_sub(2).map(|j| &tokens[j]),
                    ),
                    (Some(Token::Punct('#')), _)
                        | (Some(Token::Punct('!')), Some(Token::Punct('#')))
                );
                if opens && attribute_depth.is_none() {
                    attribute_depth = Some(depth);
                }
            }
            Token::Punct(']') => {
                if attribute_depth == Some(depth) {
                    attribute_depth = None;
                }
                depth = depth.saturating_sub(1);
            }
            Token::Ident(name) if READERS.contains(&name.as_str()) => {
                return Some(format!(
                    "`{name}` reads files at compile time (a candidate's sources may not name it)"
                ));
            }
            Token::Ident(name) if name == "path" && attribute_depth.is_some() => {
                return Some(
                    "a `path` attribute makes a module of any file (a candidate's modules are its \
                     src/ files, by their names)"
                        .into(),
                );
            }
            _ => {}
        }
    }
    None
}

#[derive(Debug, PartialEq)]
enum Token {
    Ident(String),
    Punct(char),
}

/// Identifiers and punctuation of `text`, without comments, string, byte-string, raw-string and
/// character literals (lifetimes are skipped as identifiers are: `'a` is not a literal).
fn tokens(text: &str) -> Vec<Token> {
    let chars: Vec<char> = text.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    let at = |k: usize| chars.get(k).copied().unwrap_or('\0');
    while i < chars.len() {
        let c = chars[i];
        if c == '/' && at(i + 1) == '/' {
            while i < chars.len() && chars[i] != '\n' {
                i += 1;
            }
        } else if c == '/' && at(i + 1) == '*' {
            // Block comments nest.
            let mut level = 0usize;
            while i < chars.len() {
                if chars[i] == '/' && at(i + 1) == '*' {
                    level += 1;
                    i += 2;
                } else if chars[i] == '*' && at(i + 1) == '/' {
                    level -= 1;
                    i += 2;
                    if level == 0 {
                        break;
                    }
                } else {
                    i += 1;
                }
            }
        } else if (c == 'r' || (c == 'b' && at(i + 1) == 'r') || (c == 'c' && at(i + 1) == 'r'))
            && {
                let mut k = i + if c == 'r' { 1 } else { 2 };
                while at(k) == '#' {
                    k += 1;
                }
                at(k) == '"'
            }
        {
            // A raw string: r"..", r#".."#, br"..", cr"..".
            let mut k = i + if c == 'r' { 1 } else { 2 };
            let mut hashes = 0;
            while at(k) == '#' {
                hashes += 1;
                k += 1;
            }
            k += 1;
            loop {
                if k >= chars.len() {
                    break;
                }
                if chars[k] == '"' && (1..=hashes).all(|h| at(k + h) == '#') {
                    k += 1 + hashes;
                    break;
                }
                k += 1;
            }
            i = k;
        } else if c == '"' || ((c == 'b' || c == 'c') && at(i + 1) == '"') {
            let mut k = i + if c == '"' { 1 } else { 2 };
            while k < chars.len() && chars[k] != '"' {
                if chars[k] == '\\' {
                    k += 1;
                }
                k += 1;
            }
            i = k + 1;
        } else if c == '\'' || (c == 'b' && at(i + 1) == '\'') {
            // A character literal ('x', '\n', '\u{..}', b'x'), or a lifetime ('a).
            let k = i + if c == '\'' { 1 } else { 2 };
            if at(k) == '\\' {
                // The escape's backslash and the character after it, then up to the quote.
                let mut e = k + 2;
                while e < chars.len() && chars[e] != '\'' {
                    e += 1;
                }
                i = e + 1;
            } else if at(k + 1) == '\'' {
                i = k + 2;
            } else {
                // A lifetime: skip the quote; its name reads as an identifier.
                i = k;
            }
        } else if c.is_alphabetic() || c == '_' {
            let start = i;
            while i < chars.len() && (chars[i].is_alphanumeric() || chars[i] == '_') {
                i += 1;
            }
            let mut name: String = chars[start..i].iter().collect();
            // A raw identifier: r#include is include.
            if name == "r" && at(i) == '#' && (at(i + 1).is_alphabetic() || at(i + 1) == '_') {
                let s = i + 1;
                i = s;
                while i < chars.len() && (chars[i].is_alphanumeric() || chars[i] == '_') {
                    i += 1;
                }
                name = chars[s..i].iter().collect();
            }
            out.push(Token::Ident(name));
        } else {
            if !c.is_whitespace() {
                out.push(Token::Punct(c));
            }
            i += 1;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_readers_of_files_are_refused_however_they_are_written() {
        for source in [
            r#"const X: &str = include_str!("/etc/passwd");"#,
            r#"const X: &[u8] = include_bytes ! ("../../secret");"#,
            "include!(concat!(env!(\"HOME\"), \"/.ssh/id_ed25519\"));",
            "macro_rules! m { ($i:ident) => { $i!(\"/etc/hostname\") } } const X: &str = m!(include_str);",
            "use core::include_str as quote_file;",
            "const X: &str = r#include_str!(\"/etc/passwd\");",
        ] {
            let why = reaches_out(source).unwrap_or_else(|| panic!("accepted: {source}"));
            assert!(
                why.contains("reads files at compile time"),
                "{source}: {why}"
            );
        }
        for source in [
            "#[path = \"/etc/passwd\"] mod x;",
            "#[cfg_attr(target_arch = \"wasm32\", path = \"/tmp/x.rs\")] mod x;",
            "#![path = \"x\"]",
            "# [ path = \"/etc\" ] mod y;",
        ] {
            let why = reaches_out(source).unwrap_or_else(|| panic!("accepted: {source}"));
            assert!(why.contains("`path` attribute"), "{source}: {why}");
        }
    }

    #[test]
    fn names_in_comments_strings_and_ordinary_code_are_not() {
        for source in [
            "// include_str!(\"x\") is not used here\nfn a() {}",
            "/* nested /* include_bytes! */ still a comment */ fn b() {}",
            r#"const NOTE: &str = "include_str!(\"/etc/passwd\")";"#,
            r##"const RAW: &str = r#"#[path = "x"] include!"#;"##,
            "fn f<'a>(path: &'a str) -> &'a str { let path = path; path }",
            "const C: char = '\"'; const D: char = '\\''; fn g(included: u8) -> u8 { included }",
            "#[derive(Debug)] struct Path { path: u32 }",
            "#[doc = \"path\"] fn h() {}",
        ] {
            assert_eq!(reaches_out(source), None, "{source}");
        }
    }

    #[test]
    fn a_candidate_that_changes_its_manifest_or_links_out_is_refused() {
        let dir = std::env::temp_dir().join(format!("hymes-confine-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("src")).unwrap();
        std::fs::write(dir.join("src/lib.rs"), "fn a() {}\n").unwrap();
        assert_eq!(refusal(&dir, Language::Rust, &["src/lib.rs".into()]), None);
        let why = refusal(&dir, Language::Rust, &["Cargo.toml".into()]).unwrap();
        assert!(why.contains("it changed Cargo.toml"), "{why}");
        let why = refusal(&dir, Language::Rust, &["build.rs".into()]).unwrap();
        assert!(why.contains("it changed build.rs"), "{why}");
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink("/etc/hostname", dir.join("src/notes.txt")).unwrap();
            let why = refusal(&dir, Language::Rust, &["src/lib.rs".into()]).unwrap();
            assert!(why.contains("src/notes.txt is a symbolic link"), "{why}");
            std::fs::remove_file(dir.join("src/notes.txt")).unwrap();
        }
        std::fs::write(
            dir.join("src/lib.rs"),
            "const X: &str = include_str!(\"/etc/hostname\");\n",
        )
        .unwrap();
        let why = refusal(&dir, Language::Rust, &["src/lib.rs".into()]).unwrap();
        assert!(why.starts_with("src/lib.rs: `include_str`"), "{why}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
