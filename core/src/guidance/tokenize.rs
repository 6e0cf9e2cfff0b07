//! CLIP's byte-level BPE tokenizer (the text encoder of Stable Diffusion), read from a bundle's
//! `tokenizer/vocab.json` and `tokenizer/merges.txt` as Hugging Face writes them.
//!
//! Written here rather than through the `tokenizers` crate: CLIP's scheme is small (clean and lower-case the text,
//! split it with CLIP's pattern, map bytes to printable symbols, merge by rank with `</w>` ending a word), and the
//! crate costs minutes of build on the booth's 2 cores. Not done: ftfy's mojibake repair, which Hugging Face applies
//! only when the Python package is installed (prompts here are built from plain ASCII answers).

use std::collections::HashMap;
use std::path::Path;

use serde::Deserialize;

use crate::error::{Error, Result};

pub const START: &str = "<|startoftext|>";
pub const END: &str = "<|endoftext|>";

#[derive(Debug, Clone)]
pub struct ClipTokenizer {
    vocab: HashMap<String, i64>,
    ranks: HashMap<(String, String), usize>,
    byte_symbol: [char; 256],
    pub bos: i64,
    pub eos: i64,
    pub pad: i64,
    /// Tokens per prompt including BOS and EOS (77 for CLIP).
    pub max_length: usize,
}

#[derive(Deserialize, Default)]
struct TokenizerConfig {
    model_max_length: Option<usize>,
    pad_token: Option<serde_json::Value>,
}

/// GPT-2's reversible map from bytes to printable characters, which CLIP uses.
fn bytes_to_unicode() -> [char; 256] {
    let mut printable: Vec<u32> = (b'!' as u32..=b'~' as u32).chain(0xA1..=0xAC).chain(0xAE..=0xFF).collect();
    let mut symbols = [char::MAX; 256];
    for &b in &printable {
        symbols[b as usize] = char::from_u32(b).expect("latin-1");
    }
    let mut n = 0;
    for b in 0..256u32 {
        if !printable.contains(&b) {
            symbols[b as usize] = char::from_u32(256 + n).expect("valid");
            n += 1;
        }
    }
    printable.clear();
    symbols
}

impl ClipTokenizer {
    pub fn from_files(vocab: &Path, merges: &Path, config: Option<&Path>) -> Result<Self> {
        let text = std::fs::read_to_string(vocab).map_err(|e| Error::io(vocab, e))?;
        let vocab_map: HashMap<String, i64> =
            serde_json::from_str(&text).map_err(|e| Error::asset(vocab, format!("not a token -> id map: {e}")))?;
        let text = std::fs::read_to_string(merges).map_err(|e| Error::io(merges, e))?;
        let mut ranks = HashMap::new();
        for (i, line) in text.lines().filter(|l| !l.starts_with("#version") && !l.trim().is_empty()).enumerate() {
            let mut parts = line.split(' ');
            match (parts.next(), parts.next(), parts.next()) {
                (Some(a), Some(b), None) => {
                    ranks.entry((a.to_string(), b.to_string())).or_insert(i);
                }
                _ => return Err(Error::asset(merges, format!("line {:?} is not a merge \"a b\"", line))),
            }
        }
        let cfg: TokenizerConfig = match config {
            Some(p) => {
                let t = std::fs::read_to_string(p).map_err(|e| Error::io(p, e))?;
                serde_json::from_str(&t).map_err(|e| Error::asset(p, format!("malformed: {e}")))?
            }
            None => TokenizerConfig::default(),
        };
        let id = |tok: &str| {
            vocab_map.get(tok).copied().ok_or_else(|| Error::asset(vocab, format!("the vocabulary has no {tok:?}")))
        };
        let (bos, eos) = (id(START)?, id(END)?);
        // SD 1.5 pads with <|endoftext|>, SD 2 with "!"; a config may give the token as a string or an object.
        let pad = match cfg.pad_token.as_ref() {
            Some(serde_json::Value::String(s)) => id(s)?,
            Some(serde_json::Value::Object(o)) => match o.get("content").and_then(|c| c.as_str()) {
                Some(s) => id(s)?,
                None => eos,
            },
            _ => eos,
        };
        let byte_symbol = bytes_to_unicode();
        for (b, s) in byte_symbol.iter().enumerate() {
            if !vocab_map.contains_key(&s.to_string()) {
                return Err(Error::asset(vocab, format!("the vocabulary lacks the symbol of byte {b}")));
            }
        }
        let max_length = cfg.model_max_length.filter(|&n| (2..=4096).contains(&n)).unwrap_or(77);
        Ok(ClipTokenizer { vocab: vocab_map, ranks, byte_symbol, bos, eos, pad, max_length })
    }

    /// CLIP's pre-tokenisation: `<|startoftext|>|<|endoftext|>|'s|'t|'re|'ve|'m|'ll|'d|[\p{L}]+|[\p{N}]|[^\s\p{L}\p{N}]+`
    /// on the cleaned, lower-cased text (Rust's alphabetic/numeric classes stand in for \p{L}/\p{N}).
    pub fn pieces(text: &str) -> Vec<String> {
        let clean = text.split_whitespace().collect::<Vec<_>>().join(" ").to_lowercase();
        let chars: Vec<char> = clean.chars().collect();
        let mut out = Vec::new();
        let mut i = 0;
        let starts = |i: usize, s: &str| chars[i..].iter().take(s.chars().count()).copied().eq(s.chars());
        while i < chars.len() {
            let c = chars[i];
            if c.is_whitespace() {
                i += 1;
            } else if let Some(s) = [START, END].into_iter().find(|s| starts(i, s)) {
                out.push(s.to_string());
                i += s.chars().count();
            } else if let Some(s) = ["'s", "'t", "'re", "'ve", "'m", "'ll", "'d"].into_iter().find(|s| starts(i, s)) {
                out.push(s.to_string());
                i += s.len();
            } else if c.is_alphabetic() {
                let j = (i..chars.len()).find(|&j| !chars[j].is_alphabetic()).unwrap_or(chars.len());
                out.push(chars[i..j].iter().collect());
                i = j;
            } else if c.is_numeric() {
                out.push(c.to_string());
                i += 1;
            } else {
                let other = |c: char| !c.is_whitespace() && !c.is_alphabetic() && !c.is_numeric();
                let j = (i..chars.len()).find(|&j| !other(chars[j])).unwrap_or(chars.len());
                out.push(chars[i..j].iter().collect());
                i = j;
            }
        }
        out
    }

    fn bpe(&self, piece: &str) -> Vec<String> {
        let symbols: Vec<char> = piece.bytes().map(|b| self.byte_symbol[b as usize]).collect();
        let mut word: Vec<String> = symbols.iter().map(|c| c.to_string()).collect();
        if let Some(last) = word.last_mut() {
            last.push_str("</w>");
        }
        while word.len() > 1 {
            let best = word
                .windows(2)
                .filter_map(|w| self.ranks.get(&(w[0].clone(), w[1].clone())).map(|&r| (r, w[0].clone(), w[1].clone())))
                .min();
            let Some((_, a, b)) = best else { break };
            let mut merged = Vec::with_capacity(word.len());
            let mut i = 0;
            while i < word.len() {
                if i + 1 < word.len() && word[i] == a && word[i + 1] == b {
                    merged.push(format!("{a}{b}"));
                    i += 2;
                } else {
                    merged.push(word[i].clone());
                    i += 1;
                }
            }
            word = merged;
        }
        word
    }

    /// The token ids of `text` without BOS/EOS.
    pub fn encode(&self, text: &str) -> Vec<i64> {
        let mut ids = Vec::new();
        for piece in Self::pieces(text) {
            if piece == START || piece == END {
                ids.push(if piece == START { self.bos } else { self.eos });
                continue;
            }
            for tok in self.bpe(&piece) {
                match self.vocab.get(&tok) {
                    Some(&id) => ids.push(id),
                    // A merge result missing from the vocabulary: fall back to its byte symbols, which all exist.
                    None => ids.extend(tok.trim_end_matches("</w>").chars().map(|c| self.vocab[&c.to_string()])),
                }
            }
        }
        ids
    }

    /// What the text encoder is fed: BOS, the tokens (truncated), EOS, padded to `max_length`.
    pub fn encode_padded(&self, text: &str) -> Vec<i64> {
        let mut ids = vec![self.bos];
        ids.extend(self.encode(text).into_iter().take(self.max_length - 2));
        ids.push(self.eos);
        ids.resize(self.max_length, self.pad);
        ids
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixture() -> ClipTokenizer {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/fixtures/diffusion/tokenizer");
        ClipTokenizer::from_files(
            &dir.join("vocab.json"),
            &dir.join("merges.txt"),
            Some(&dir.join("tokenizer_config.json")),
        )
        .unwrap()
    }

    /// Against CLIP's real vocabulary (not shipped: `LIFELIKE_CLIP_TOKENIZER` names a folder with vocab.json and
    /// merges.txt made from open_clip's `bpe_simple_vocab_16e6.txt.gz`, the layout Hugging Face writes). The ids
    /// are CLIP's: "a photo of a cat" is 49406 320 1125 539 320 2368 49407.
    #[test]
    #[ignore = "needs CLIP's vocabulary in LIFELIKE_CLIP_TOKENIZER"]
    fn clips_own_vocabulary_gives_clips_ids() {
        let dir = std::path::PathBuf::from(std::env::var_os("LIFELIKE_CLIP_TOKENIZER").expect("the folder"));
        let t = ClipTokenizer::from_files(&dir.join("vocab.json"), &dir.join("merges.txt"), None).unwrap();
        let ids = t.encode_padded("a photo of a cat");
        assert_eq!(&ids[..7], [49406, 320, 1125, 539, 320, 2368, 49407]);
        assert_eq!((t.pad, ids.len()), (49407, 77));
        for text in [
            "a sks woman, brown long hair, sks white t-shirt, front view",
            "a detailed sculpture of the face of a sks man",
        ] {
            println!("{text:?}: {:?}", t.encode(text));
        }
    }

    #[test]
    fn pieces_follow_clips_pattern() {
        let cases: [(&str, &[&str]); 4] = [
            ("a sks Man, front view", &["a", "sks", "man", ",", "front", "view"]),
            ("it's 42nd", &["it", "'s", "4", "2", "nd"]),
            ("t-shirt!!  ok", &["t", "-", "shirt", "!!", "ok"]),
            ("<|startoftext|>hi", &["<|startoftext|>", "hi"]),
        ];
        for (text, want) in cases {
            assert_eq!(ClipTokenizer::pieces(text), want, "{text:?}");
        }
    }

    #[test]
    fn merges_apply_by_rank_and_words_end_in_w() {
        let t = fixture();
        // The fixture's merges: a</w>, sk, sks</w>, ma, man</w>, vi, ew</w>, view</w>.
        assert_eq!(t.bpe("sks"), ["sks</w>"]);
        assert_eq!(t.bpe("man"), ["man</w>"]);
        assert_eq!(t.bpe("view"), ["view</w>"]);
        assert_eq!(t.bpe("mat"), ["ma", "t</w>"]);
        assert_eq!(t.bpe("x"), ["x</w>"]);
        let ids = t.encode_padded("a sks man");
        assert_eq!(ids.len(), 77);
        assert_eq!((ids[0], ids[4]), (t.bos, t.eos));
        assert!(ids[5..].iter().all(|&i| i == t.pad));
        assert_eq!(t.encode_padded(&"word ".repeat(200)).len(), 77, "long prompts are truncated");
    }
}
