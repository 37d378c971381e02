//! Reading instructions and cues: counts ("press the button three times", a card saying "2"),
//! clauses ("from X to Y"), object lists ("the butter, then the popcorn") and the scene's names
//! mentioned in a sentence.
//!
//! Searches are ASCII case-insensitive and return slices of the original text, trimmed.

/// The first count in `text`: digits ("3", "x3", "3x") or words ("once", "twice", "three times",
/// "four"). Returns `None` when there is none or it exceeds 1000.
pub fn parse_count(text: &str) -> Option<u32> {
    const WORDS: [(&str, u32); 14] = [
        ("once", 1),
        ("twice", 2),
        ("thrice", 3),
        ("one", 1),
        ("two", 2),
        ("three", 3),
        ("four", 4),
        ("five", 5),
        ("six", 6),
        ("seven", 7),
        ("eight", 8),
        ("nine", 9),
        ("ten", 10),
        ("single", 1),
    ];
    let lower = text.to_lowercase();
    for token in lower
        .split(|c: char| !c.is_alphanumeric())
        .filter(|t| !t.is_empty())
    {
        let digits = token.trim_start_matches('x').trim_end_matches('x');
        if !digits.is_empty() && digits.chars().all(|c| c.is_ascii_digit()) {
            return digits.parse().ok().filter(|n| *n <= 1000);
        }
        if let Some((_, n)) = WORDS.iter().find(|(w, _)| *w == token) {
            return Some(*n);
        }
    }
    None
}

/// The text after the first `start` and before the next `end` (to the end of `text` when `end` is
/// empty), trimmed. `None` when `start` (or a non-empty `end` after it) is missing.
///
/// `between("move the butter from plate 1 to plate 2", "from ", " to ")` is `Some("plate 1")`.
pub fn between<'a>(text: &'a str, start: &str, end: &str) -> Option<&'a str> {
    let lower = text.to_ascii_lowercase();
    let from = lower.find(&start.to_ascii_lowercase())? + start.len();
    let to = if end.is_empty() {
        text.len()
    } else {
        from + lower[from..].find(&end.to_ascii_lowercase())?
    };
    Some(text[from..to].trim())
}

/// The text after the first `start`, trimmed (`between(text, start, "")`).
pub fn after<'a>(text: &'a str, start: &str) -> Option<&'a str> {
    between(text, start, "")
}

/// `phrase` without a leading article ("the ", "a ", "an "), trimmed.
pub fn strip_article(phrase: &str) -> &str {
    let trimmed = phrase.trim();
    let lower = trimmed.to_ascii_lowercase();
    for article in ["the ", "a ", "an "] {
        if lower.starts_with(article) {
            return trimmed[article.len()..].trim_start();
        }
    }
    trimmed
}

/// The items of an enumeration, articles dropped, in order: "the chocolate pudding, the butter and
/// the cream cheese" and "the butter, then the popcorn" both split at commas, "and" and "then".
/// Empty items are skipped.
pub fn split_list(text: &str) -> Vec<String> {
    let lower = format!(",{},", text.to_ascii_lowercase());
    let mut marked = lower;
    for separator in [
        ", and then ",
        ", then ",
        ", and ",
        " and then ",
        " and ",
        " then ",
    ] {
        marked = marked.replace(separator, ",");
    }
    marked
        .split(',')
        .map(strip_article)
        .filter(|item| !item.is_empty())
        .map(str::to_string)
        .collect()
}

/// The names from `names` that `text` mentions as whole words, in the order of their first
/// mention; where two names start at the same place the longer wins ("plate 2" over "plate").
pub fn mentions<'a>(text: &str, names: impl IntoIterator<Item = &'a str>) -> Vec<String> {
    let lower = text.to_ascii_lowercase();
    let bytes = lower.as_bytes();
    let starts_word = |at: usize| at == 0 || !bytes[at - 1].is_ascii_alphanumeric();
    let ends_word = |end: usize| end >= bytes.len() || !bytes[end].is_ascii_alphanumeric();
    let mut found: Vec<(usize, usize, String)> = Vec::new();
    for name in names {
        let needle = name.to_ascii_lowercase();
        if needle.is_empty() {
            continue;
        }
        let first = lower
            .match_indices(&needle)
            .find(|(at, _)| starts_word(*at) && ends_word(at + needle.len()));
        if let Some((at, _)) = first
            && !found.iter().any(|(_, _, n)| n == name)
        {
            found.push((at, needle.len(), name.to_string()));
        }
    }
    // Drop names that lie inside a longer mention ("plate" inside "plate 2").
    let spans: Vec<(usize, usize)> = found.iter().map(|(at, len, _)| (*at, at + len)).collect();
    found.retain(|(at, len, _)| {
        !spans
            .iter()
            .any(|(s, e)| *s <= *at && at + len <= *e && e - s > *len)
    });
    found.sort_by_key(|(at, len, _)| (*at, usize::MAX - len));
    found.into_iter().map(|(_, _, name)| name).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn between_and_after_cut_clauses() {
        let t = "move the butter and the cream cheese from plate 1 to plate 2";
        assert_eq!(
            between(t, "move ", " from "),
            Some("the butter and the cream cheese")
        );
        assert_eq!(between(t, " from ", " to "), Some("plate 1"));
        assert_eq!(after(t, " to "), Some("plate 2"));
        assert_eq!(
            between(t, "Move ", " FROM "),
            Some("the butter and the cream cheese")
        );
        assert_eq!(between(t, " into ", " to "), None);
        assert_eq!(between(t, " from ", " onto "), None);
    }

    #[test]
    fn lists_split_at_commas_and_then() {
        assert_eq!(
            split_list("the chocolate pudding, the butter and the cream cheese"),
            ["chocolate pudding", "butter", "cream cheese"]
        );
        assert_eq!(
            split_list("the butter, then the popcorn, then the cookies"),
            ["butter", "popcorn", "cookies"]
        );
        assert_eq!(split_list("the butter"), ["butter"]);
        assert_eq!(split_list(" , "), Vec::<String>::new());
        assert_eq!(strip_article("The tray"), "tray");
        assert_eq!(strip_article("an apple"), "apple");
        assert_eq!(strip_article("theatre"), "theatre");
    }

    #[test]
    fn mentions_are_whole_words_in_order_longest_first() {
        let names = [
            "plate",
            "plate 2",
            "butter",
            "tray",
            "cream cheese",
            "pad 1",
        ];
        assert_eq!(
            mentions("put the cream cheese and the butter on plate 2", names),
            ["cream cheese", "butter", "plate 2"]
        );
        // "ashtray" does not mention "tray"; "pad 10" does not mention "pad 1".
        assert_eq!(
            mentions("the ashtray on pad 10", names),
            Vec::<String>::new()
        );
        assert_eq!(mentions("the plate, the tray", names), ["plate", "tray"]);
    }

    #[test]
    fn reads_digits_and_words() {
        assert_eq!(parse_count("press the button three times"), Some(3));
        assert_eq!(
            parse_count("Pour the tomato sauce over the cookies twice"),
            Some(2)
        );
        assert_eq!(parse_count("pour x4"), Some(4));
        assert_eq!(parse_count("2"), Some(2));
        assert_eq!(parse_count("press once, then stop"), Some(1));
        assert_eq!(parse_count("press the button"), None);
        assert_eq!(parse_count("press 99999 times"), None);
        // "someone" contains "one" but is not a count word.
        assert_eq!(parse_count("someone pressed it"), None);
    }
}
