//! BERT's uncased WordPiece tokenizer (BLIP's text side), read from a bundle's `vocab.txt` (one token per line,
//! the line number its id).
//!
//! BERT's basic tokenizer: drop control characters, lower-case, split on whitespace and around punctuation; then
//! each word greedily into the longest vocabulary pieces, continuations prefixed with "##", a word that cannot
//! be split becoming [UNK]. Not done: stripping accents (NFD needs Unicode tables) and splitting CJK characters;
//! the questions here are the fixed English table.

use std::collections::HashMap;

#[derive(Debug, Clone)]
pub struct WordPiece {
    ids: HashMap<String, i64>,
    tokens: Vec<String>,
    pub unk: i64,
    pub cls: i64,
    pub sep: i64,
}

/// BERT's punctuation: every non-alphanumeric printable ASCII character, and Unicode punctuation.
fn is_punctuation(c: char) -> bool {
    c.is_ascii_punctuation() || (!c.is_ascii() && !c.is_alphanumeric() && !c.is_whitespace() && !c.is_control())
}

impl WordPiece {
    /// From the vocabulary's tokens in id order; None when it lacks [UNK], [CLS] or [SEP].
    pub fn new(tokens: Vec<String>) -> Option<Self> {
        let ids: HashMap<String, i64> = tokens.iter().enumerate().map(|(i, t)| (t.clone(), i as i64)).collect();
        let (unk, cls, sep) = (*ids.get("[UNK]")?, *ids.get("[CLS]")?, *ids.get("[SEP]")?);
        Some(WordPiece { ids, tokens, unk, cls, sep })
    }

    /// The basic tokenizer's words.
    pub fn words(text: &str) -> Vec<String> {
        let mut out = Vec::new();
        let mut word = String::new();
        for c in text.chars().filter(|c| !c.is_control() || c.is_whitespace()).flat_map(char::to_lowercase) {
            if c.is_whitespace() || is_punctuation(c) {
                if !word.is_empty() {
                    out.push(std::mem::take(&mut word));
                }
                if is_punctuation(c) {
                    out.push(c.to_string());
                }
            } else {
                word.push(c);
            }
        }
        if !word.is_empty() {
            out.push(word);
        }
        out
    }

    fn pieces(&self, word: &str) -> Vec<i64> {
        let chars: Vec<char> = word.chars().collect();
        if chars.len() > 100 {
            return vec![self.unk];
        }
        let mut out = Vec::new();
        let mut start = 0;
        while start < chars.len() {
            let mut end = chars.len();
            let mut found = None;
            while end > start {
                let piece: String = chars[start..end].iter().collect();
                let key = if start > 0 { format!("##{piece}") } else { piece };
                if let Some(&id) = self.ids.get(&key) {
                    found = Some(id);
                    break;
                }
                end -= 1;
            }
            match found {
                Some(id) => {
                    out.push(id);
                    start = end;
                }
                None => return vec![self.unk],
            }
        }
        out
    }

    /// [CLS] tokens [SEP], as BLIP's processor feeds a question.
    pub fn encode_question(&self, text: &str) -> Vec<i64> {
        let mut ids = vec![self.cls];
        for w in Self::words(text) {
            ids.extend(self.pieces(&w));
        }
        ids.push(self.sep);
        ids
    }

    /// Token ids back to text: special tokens ("[...]") dropped, "##" pieces joined to the word before.
    pub fn decode(&self, ids: &[i64]) -> String {
        let mut out = String::new();
        for &id in ids {
            let Some(t) = self.tokens.get(id as usize) else { continue };
            if t.starts_with('[') && t.ends_with(']') {
                continue;
            }
            match t.strip_prefix("##") {
                Some(rest) => out.push_str(rest),
                None => {
                    if !out.is_empty() {
                        out.push(' ');
                    }
                    out.push_str(t);
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vocab() -> WordPiece {
        let toks = [
            "[PAD]", "[UNK]", "[CLS]", "[SEP]", "what", "is", "the", "color", "of", "t", "-", "shirt", "?", "sh",
            "##irt", "blu", "##e", ".",
        ];
        WordPiece::new(toks.iter().map(|s| s.to_string()).collect()).unwrap()
    }

    #[test]
    fn words_split_on_whitespace_and_punctuation() {
        let cases: [(&str, &[&str]); 3] = [
            ("What is the color of the t-shirt?", &["what", "is", "the", "color", "of", "the", "t", "-", "shirt", "?"]),
            ("  Describe\tthe pose.", &["describe", "the", "pose", "."]),
            ("", &[]),
        ];
        for (text, want) in cases {
            assert_eq!(WordPiece::words(text), want, "{text:?}");
        }
    }

    #[test]
    fn words_become_the_longest_pieces_or_unk() {
        let v = vocab();
        // (text, ids after [CLS] and before [SEP])
        let cases: [(&str, &[i64]); 4] =
            [("the t-shirt?", &[6, 9, 10, 11, 12]), ("blue", &[15, 16]), ("shirt", &[11]), ("xyz", &[1])];
        for (text, want) in cases {
            let ids = v.encode_question(text);
            assert_eq!((ids[0], *ids.last().unwrap()), (v.cls, v.sep));
            assert_eq!(&ids[1..ids.len() - 1], want, "{text:?}");
        }
        assert_eq!(v.decode(&[2, 15, 16, 11, 3]), "blue shirt");
    }
}
