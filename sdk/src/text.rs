//! Reading counts from text: "press the button three times", a cue card saying "2".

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

#[cfg(test)]
mod tests {
    use super::parse_count;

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
