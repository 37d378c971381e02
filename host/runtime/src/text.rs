//! Text a program wrote (an error string, a log line, a panic message), made safe to keep and show.
//!
//! Such text reaches a terminal (`hymes check`, `hymes run`), a report (JSON, JUnit) and a trace.
//! Verbatim, it could clear a screen or retitle it (terminal escapes), forge lines (newlines,
//! carriage returns), reorder what a reader sees (Unicode bidirectional overrides), or annotate a
//! CI run (a GitHub Actions `::error::` or an Azure `##vso[` at the start of a line). So every such
//! text is cut to a byte bound and escaped:
//!
//! - control characters (C0, DEL, C1) and the invisible format characters that reorder or hide
//!   text become `\u{..}` escapes (`\n`, `\r`, `\t` keep their short forms); nothing of the result
//!   spans two lines;
//! - a leading `::` or `##` (after any spaces) gets its first character escaped, so no workflow
//!   command can start the line;
//! - past `max_bytes` of the result the rest is dropped, saying how many bytes were cut.
//!
//! Only the first `max_bytes` or so of the input are looked at, and the result is a fresh
//! allocation of its own size: a 20 MB error string costs the host a few KiB once cut.

use std::fmt::Write as _;

/// `text`, escaped and cut to at most `max_bytes`, plus at most 34 bytes for the note that says
/// how much was cut (`... (18446744073709551615 bytes cut)`).
pub(crate) fn bounded(text: &str, max_bytes: usize) -> String {
    let mut out = String::with_capacity(text.len().min(max_bytes));
    let leading = text.len() - text.trim_start_matches(' ').len();
    let annotation = text[leading..].starts_with("::") || text[leading..].starts_with("##");
    let mut piece = String::new();
    for (at, c) in text.char_indices() {
        piece.clear();
        if needs_escape(c) || (annotation && at == leading) {
            match c {
                '\n' => piece.push_str("\\n"),
                '\r' => piece.push_str("\\r"),
                '\t' => piece.push_str("\\t"),
                _ => {
                    let _ = write!(piece, "\\u{{{:x}}}", u32::from(c));
                }
            }
        } else {
            piece.push(c);
        }
        if out.len() + piece.len() > max_bytes {
            let _ = write!(out, "... ({} bytes cut)", text.len() - at);
            return out;
        }
        out.push_str(&piece);
    }
    out
}

/// Whether `c` must not reach a terminal as it is: a control character, or an invisible one that
/// reorders or hides text (bidirectional overrides and isolates, zero-width marks, the BOM).
fn needs_escape(c: char) -> bool {
    c.is_control()
        || matches!(
            c,
            '\u{200b}'..='\u{200f}'
                | '\u{2028}'..='\u{202e}'
                | '\u{2060}'..='\u{2069}'
                | '\u{feff}'
        )
}

/// Whether `text` is what [`bounded`] leaves as it is (so a check need not copy it).
pub(crate) fn is_clean(text: &str, max_bytes: usize) -> bool {
    if text.len() > max_bytes {
        return false;
    }
    let start = text.trim_start_matches(' ');
    !start.starts_with("::") && !start.starts_with("##") && !text.chars().any(needs_escape)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Longest note [`bounded`] appends after cutting.
    const CUT_SUFFIX_MAX: usize = 34;

    #[test]
    fn plain_text_is_kept() {
        assert_eq!(
            bounded("stage 2: press the button", 64),
            "stage 2: press the button"
        );
        assert!(is_clean("stage 2: press the button", 64));
        assert_eq!(bounded("", 0), "");
        // `::` inside a line is harmless (Rust paths in panic messages).
        assert_eq!(bounded("core::panicking", 64), "core::panicking");
    }

    #[test]
    fn control_and_invisible_characters_are_escaped() {
        let text = "a\nb\r\x1b[2Jc\u{202e}d\te\u{7f}\u{85}";
        let out = bounded(text, 256);
        assert_eq!(out, "a\\nb\\r\\u{1b}[2Jc\\u{202e}d\\te\\u{7f}\\u{85}");
        assert!(!out.chars().any(needs_escape));
        assert!(!is_clean(text, 256));
    }

    #[test]
    fn a_leading_workflow_command_is_defused() {
        assert_eq!(bounded("::error::boom", 64), "\\u{3a}:error::boom");
        assert_eq!(bounded("  ::warning::x", 64), "  \\u{3a}:warning::x");
        assert_eq!(
            bounded("##vso[task.complete]", 64),
            "\\u{23}#vso[task.complete]"
        );
        assert!(!is_clean("::error::boom", 64));
    }

    #[test]
    fn long_text_is_cut_saying_how_much_and_owns_only_what_it_keeps() {
        let text = "é".repeat(10_000); // 20,000 bytes, two per char
        let out = bounded(&text, 101);
        assert!(out.starts_with(&"é".repeat(50)), "{out}");
        assert!(out.ends_with("... (19900 bytes cut)"), "{out}");
        assert!(out.len() <= 101 + CUT_SUFFIX_MAX);
        assert!(out.capacity() <= 256, "{}", out.capacity());
        assert!(!is_clean(&text, 101));
    }
}
