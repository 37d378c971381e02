//! Words for the policy: the tokenizer and the vocabulary a language-conditioned policy carries.
//!
//! An instruction becomes a fixed number of token ids: the text is lower-cased and split on every
//! character that is not a letter or a digit, so "Pour the sauce twice, then..." is `pour`, `the`,
//! `sauce`, `twice`, `then`; numbers ("2") and number words ("twice", "three") are tokens like any
//! other word. A word outside the vocabulary is [`UNK`]; the ids are padded with [`PAD`] (id 0) to
//! `max_tokens` and cut there. The encoder graph embeds the ids and mean-pools the non-pad ones
//! (POLICY_FORMAT.md, `[language]`).
//!
//! The vocabulary file (`vocab.txt`) holds one token a line: [`PAD`] first, [`UNK`] second, then
//! the words; a token's id is its line number from 0.

use std::collections::HashMap;

/// The padding token: id 0, never embedded (the pooling skips it).
pub const PAD: &str = "<pad>";
/// The unknown word: id 1.
pub const UNK: &str = "<unk>";
/// Id of [`PAD`].
pub const PAD_ID: i64 = 0;
/// Id of [`UNK`].
pub const UNK_ID: i64 = 1;
/// The most tokens a vocabulary may hold.
pub const MAX_VOCABULARY: usize = 1 << 16;

/// Why a vocabulary could not be read or made.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum VocabularyError {
    #[error("line {line}: expected `{expected}`, found `{found}`")]
    Reserved {
        line: usize,
        expected: &'static str,
        found: String,
    },
    #[error(
        "line {line}: `{token}` is not a word the tokenizer makes (lower-case letters and digits)"
    )]
    NotAWord { line: usize, token: String },
    #[error("line {line}: `{token}` appears twice")]
    Duplicate { line: usize, token: String },
    #[error("{0} tokens, at most {MAX_VOCABULARY} allowed")]
    TooLarge(usize),
}

/// The words of `text` as the tokenizer sees them: lower-cased, split on anything that is not a
/// letter or a digit.
pub fn words(text: &str) -> Vec<String> {
    text.split(|c: char| !c.is_alphanumeric())
        .filter(|w| !w.is_empty())
        .map(str::to_lowercase)
        .collect()
}

/// Token ids of a fixed vocabulary.
#[derive(Debug, Clone, PartialEq)]
pub struct Vocabulary {
    tokens: Vec<String>,
    ids: HashMap<String, i64>,
}

impl Vocabulary {
    /// The vocabulary of every word in `texts`, sorted, after [`PAD`] and [`UNK`].
    pub fn from_texts<'a>(
        texts: impl IntoIterator<Item = &'a str>,
    ) -> Result<Self, VocabularyError> {
        let mut found: Vec<String> = texts.into_iter().flat_map(words).collect();
        found.sort();
        found.dedup();
        let mut tokens = vec![PAD.to_string(), UNK.to_string()];
        tokens.extend(found);
        Self::from_tokens(tokens)
    }

    /// Reads a vocabulary file's text (module docs).
    pub fn parse(text: &str) -> Result<Self, VocabularyError> {
        Self::from_tokens(text.lines().map(|l| l.trim().to_string()).collect())
    }

    fn from_tokens(tokens: Vec<String>) -> Result<Self, VocabularyError> {
        if tokens.len() > MAX_VOCABULARY {
            return Err(VocabularyError::TooLarge(tokens.len()));
        }
        for (line, expected) in [(1, PAD), (2, UNK)] {
            let found = tokens.get(line - 1).map_or("", String::as_str);
            if found != expected {
                return Err(VocabularyError::Reserved {
                    line,
                    expected,
                    found: found.to_string(),
                });
            }
        }
        let mut ids = HashMap::with_capacity(tokens.len());
        for (i, token) in tokens.iter().enumerate() {
            let line = i + 1;
            if i >= 2 && words(token) != [token.clone()] {
                return Err(VocabularyError::NotAWord {
                    line,
                    token: token.clone(),
                });
            }
            if ids.insert(token.clone(), i as i64).is_some() {
                return Err(VocabularyError::Duplicate {
                    line,
                    token: token.clone(),
                });
            }
        }
        Ok(Self { tokens, ids })
    }

    /// The vocabulary file's text: one token a line.
    pub fn to_text(&self) -> String {
        let mut text = self.tokens.join("\n");
        text.push('\n');
        text
    }

    /// Number of tokens, [`PAD`] and [`UNK`] included.
    pub fn len(&self) -> usize {
        self.tokens.len()
    }

    /// Always false: a vocabulary holds at least [`PAD`] and [`UNK`].
    pub fn is_empty(&self) -> bool {
        self.tokens.is_empty()
    }

    /// The token of `id`, if there is one.
    pub fn token(&self, id: i64) -> Option<&str> {
        usize::try_from(id)
            .ok()
            .and_then(|i| self.tokens.get(i))
            .map(String::as_str)
    }

    /// The id of one word ([`UNK_ID`] when it is not in the vocabulary).
    pub fn id(&self, word: &str) -> i64 {
        self.ids.get(word).copied().unwrap_or(UNK_ID)
    }

    /// `text` as exactly `max_tokens` ids: its words' ids, cut at `max_tokens`, then [`PAD_ID`]s.
    pub fn encode(&self, text: &str, max_tokens: usize) -> Vec<i64> {
        let mut ids: Vec<i64> = words(text)
            .iter()
            .take(max_tokens)
            .map(|w| self.id(w))
            .collect();
        ids.resize(max_tokens, PAD_ID);
        ids
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arena_like() -> Vocabulary {
        Vocabulary::from_texts([
            "pour the tomato sauce over the cookies twice, then put the tomato sauce in the bowl drainer",
            "press 2",
            "pick butter",
        ])
        .expect("valid")
    }

    #[test]
    fn words_are_lower_case_and_split_on_punctuation() {
        assert_eq!(
            words("Pour it TWICE, then: press-2!"),
            ["pour", "it", "twice", "then", "press", "2"]
        );
        assert!(words("  ,. ").is_empty());
    }

    #[test]
    fn encoding_pads_cuts_and_marks_unknown_words() {
        let v = arena_like();
        let ids = v.encode("Press 2 twice", 5);
        assert_eq!(ids.len(), 5);
        assert_eq!(v.token(ids[0]), Some("press"));
        assert_eq!(v.token(ids[1]), Some("2"));
        assert_eq!(v.token(ids[2]), Some("twice"));
        assert_eq!(&ids[3..], [PAD_ID, PAD_ID]);
        assert_eq!(v.encode("press 3", 2), [v.id("press"), UNK_ID]);
        assert_eq!(v.encode("pick butter and more", 2).len(), 2);
    }

    #[test]
    fn the_file_round_trips() {
        let v = arena_like();
        let text = v.to_text();
        assert!(text.starts_with("<pad>\n<unk>\n"));
        assert_eq!(Vocabulary::parse(&text).expect("parses"), v);
    }

    #[test]
    fn bad_files_say_which_line_is_wrong() {
        let err = |t: &str| Vocabulary::parse(t).expect_err("refused").to_string();
        assert!(err("").contains("line 1: expected `<pad>`"), "{}", err(""));
        assert!(err("<pad>\nbutter\n").contains("line 2: expected `<unk>`"));
        assert!(err("<pad>\n<unk>\nbutter\nbutter\n").contains("line 4: `butter` appears twice"));
        assert!(err("<pad>\n<unk>\nPick up\n").contains("line 3: `Pick up` is not a word"));
    }
}
