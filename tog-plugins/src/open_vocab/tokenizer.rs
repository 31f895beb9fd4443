//! A minimal BERT WordPiece tokenizer (`bert-base-uncased` rules), enough to turn a
//! Grounding DINO prompt into `input_ids`.
//!
//! Basic tokenisation lower-cases the text, drops control characters, splits on
//! whitespace and makes every punctuation character (ASCII punctuation, and any other
//! character that is neither alphanumeric nor whitespace) a token of its own. Each word
//! is then split greedily, longest match first, into vocabulary pieces, the pieces
//! after the first carrying the `##` prefix; a word that cannot be split (or is longer
//! than 100 characters) becomes `[UNK]`, as in Hugging Face's `BertTokenizer`.
//!
//! Not done (the `bert-base-uncased` vocabulary would need it for non-ASCII text only):
//! accent stripping (NFD) and the spacing around CJK ideographs.

use std::collections::HashMap;
use std::io;
use std::path::{Path, PathBuf};

use tog_core::{Error, Result};

/// Words longer than this many characters become `[UNK]` (BERT's `max_input_chars_per_word`).
pub const MAX_CHARS_PER_WORD: usize = 100;

const HOW_TO_GET: &str = "the vocabulary is the `vocab.txt` of the detector's text encoder \
     (for Grounding DINO: bert-base-uncased, in the Hugging Face model folder next to \
     the weights); set `vocab` in the config to its path";

/// One encoded text: the WordPiece tokens and their ids, `[CLS]` first and `[SEP]` last.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Encoding {
    /// The tokens, `[CLS] ... [SEP]`.
    pub tokens: Vec<String>,
    /// Their vocabulary ids (the line number in `vocab.txt`, from 0).
    pub ids: Vec<i64>,
}

/// A WordPiece vocabulary with BERT's special tokens.
#[derive(Clone, Debug)]
pub struct WordPiece {
    vocab: HashMap<String, i64>,
    unk: i64,
    cls: i64,
    sep: i64,
    pad: i64,
    origin: PathBuf,
}

impl WordPiece {
    /// Reads a `vocab.txt` (one token a line; the line number, from 0, is its id).
    /// A missing file is [`Error::Io`]; a vocabulary without `[UNK]`, `[CLS]` or
    /// `[SEP]` is [`Error::Format`].
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::io(path, io::Error::new(e.kind(), format!("{e}; {HOW_TO_GET}"))))?;
        Self::from_vocab_text(&text, path)
    }

    /// Parses the text of a `vocab.txt`; `origin` names it in errors.
    pub fn from_vocab_text(text: &str, origin: &Path) -> Result<Self> {
        let mut vocab = HashMap::new();
        for (i, line) in text.lines().enumerate() {
            let token = line.trim_end_matches('\r');
            if token.is_empty() {
                continue;
            }
            // A later duplicate wins, as in Hugging Face's `load_vocab`.
            vocab.insert(token.to_string(), i as i64);
        }
        let special = |name: &str| {
            vocab.get(name).copied().ok_or_else(|| {
                Error::format(
                    origin,
                    format!("the vocabulary has no `{name}` token; is this a BERT vocab.txt?"),
                )
            })
        };
        let (unk, cls, sep) = (special("[UNK]")?, special("[CLS]")?, special("[SEP]")?);
        // BERT vocabularies have `[PAD]` at id 0; it is only ever fed with a zero
        // attention mask, so any id would do without one.
        let pad = vocab.get("[PAD]").copied().unwrap_or(0);
        Ok(Self {
            vocab,
            unk,
            cls,
            sep,
            pad,
            origin: origin.to_path_buf(),
        })
    }

    /// The file (or name) the vocabulary came from.
    pub fn origin(&self) -> &Path {
        &self.origin
    }

    /// Number of tokens.
    pub fn len(&self) -> usize {
        self.vocab.len()
    }

    /// Whether the vocabulary is empty (never, for one that loaded).
    pub fn is_empty(&self) -> bool {
        self.vocab.is_empty()
    }

    /// The id of `token`, if it is in the vocabulary.
    pub fn id(&self, token: &str) -> Option<i64> {
        self.vocab.get(token).copied()
    }

    /// Id of `[CLS]`.
    pub fn cls_id(&self) -> i64 {
        self.cls
    }

    /// Id of `[SEP]`.
    pub fn sep_id(&self) -> i64 {
        self.sep
    }

    /// Id of `[UNK]`.
    pub fn unk_id(&self) -> i64 {
        self.unk
    }

    /// Id of `[PAD]` (0 when the vocabulary has none).
    pub fn pad_id(&self) -> i64 {
        self.pad
    }

    /// The WordPiece tokens of `text`, without `[CLS]` and `[SEP]`.
    pub fn tokenize(&self, text: &str) -> Vec<String> {
        basic_tokens(text)
            .iter()
            .flat_map(|w| self.word_pieces(w))
            .collect()
    }

    /// `[CLS]`, the tokens of `text`, `[SEP]`, with their ids.
    pub fn encode(&self, text: &str) -> Encoding {
        let mut tokens = vec!["[CLS]".to_string()];
        tokens.extend(self.tokenize(text));
        tokens.push("[SEP]".to_string());
        let ids = tokens
            .iter()
            .map(|t| self.vocab.get(t).copied().unwrap_or(self.unk))
            .collect();
        Encoding { tokens, ids }
    }

    /// Greedy longest-match-first split of one basic token.
    fn word_pieces(&self, word: &str) -> Vec<String> {
        let chars: Vec<char> = word.chars().collect();
        if chars.len() > MAX_CHARS_PER_WORD {
            return vec!["[UNK]".to_string()];
        }
        let mut pieces = Vec::new();
        let mut start = 0;
        while start < chars.len() {
            let mut end = chars.len();
            let mut found = None;
            while end > start {
                let mut piece: String = chars[start..end].iter().collect();
                if start > 0 {
                    piece.insert_str(0, "##");
                }
                if self.vocab.contains_key(&piece) {
                    found = Some(piece);
                    break;
                }
                end -= 1;
            }
            match found {
                Some(piece) => pieces.push(piece),
                None => return vec!["[UNK]".to_string()],
            }
            start = end;
        }
        pieces
    }
}

fn is_punctuation(c: char) -> bool {
    c.is_ascii_punctuation() || !(c.is_alphanumeric() || c.is_whitespace() || c.is_control())
}

/// BERT's basic tokenisation (lower-cased): words and single punctuation characters.
pub fn basic_tokens(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut word = String::new();
    for c in text.chars().flat_map(char::to_lowercase) {
        if c.is_whitespace() {
            if !word.is_empty() {
                out.push(std::mem::take(&mut word));
            }
        } else if c.is_control() || c == '\u{fffd}' {
            continue;
        } else if is_punctuation(c) {
            if !word.is_empty() {
                out.push(std::mem::take(&mut word));
            }
            out.push(c.to_string());
        } else {
            word.push(c);
        }
    }
    if !word.is_empty() {
        out.push(word);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const VOCAB: &str =
        "[PAD]\n[UNK]\n[CLS]\n[SEP]\n.\n,\nthe\nred\nbox\nmug\n##s\nun\n##believ\n##able\nbelie\n";

    fn vocab() -> (tempfile::TempDir, WordPiece) {
        let dir = tempfile::tempdir().expect("a temp dir");
        let path = dir.path().join("vocab.txt");
        std::fs::write(&path, VOCAB).expect("writable temp dir");
        let wp = WordPiece::from_file(&path).expect("a valid vocab");
        (dir, wp)
    }

    #[test]
    fn basic_tokens_lower_case_and_split_punctuation() {
        assert_eq!(
            basic_tokens("  The RED box,\tplease.  "),
            ["the", "red", "box", ",", "please", "."]
        );
        assert_eq!(basic_tokens("mug's"), ["mug", "'", "s"]);
        assert!(basic_tokens(" \n ").is_empty());
    }

    #[test]
    fn greedy_longest_match_with_continuations() {
        let (_dir, wp) = vocab();
        assert_eq!(wp.tokenize("Mugs"), ["mug", "##s"]);
        assert_eq!(wp.tokenize("unbelievable"), ["un", "##believ", "##able"]);
        // "belie" then nothing matches "##vable": the whole word is unknown
        assert_eq!(wp.tokenize("believable"), ["[UNK]"]);
        assert_eq!(wp.tokenize("banana"), ["[UNK]"]);
        let long = "a".repeat(MAX_CHARS_PER_WORD + 1);
        assert_eq!(wp.tokenize(&long), ["[UNK]"]);
    }

    #[test]
    fn encode_adds_cls_and_sep_and_maps_ids_to_lines() {
        let (_dir, wp) = vocab();
        let e = wp.encode("the red mugs .");
        assert_eq!(
            e.tokens,
            ["[CLS]", "the", "red", "mug", "##s", ".", "[SEP]"]
        );
        assert_eq!(e.ids, [2, 6, 7, 9, 10, 4, 3]);
        assert_eq!(wp.encode("").ids, [2, 3]);
        assert_eq!((wp.pad_id(), wp.unk_id()), (0, 1));
        assert_eq!(wp.encode("kiwi").ids, [2, 1, 3]);
    }

    #[test]
    fn vocab_errors_are_typed() {
        let dir = tempfile::tempdir().expect("a temp dir");
        let missing = dir.path().join("nope.txt");
        match WordPiece::from_file(&missing) {
            Err(Error::Io { path, source }) => {
                assert_eq!(path, missing);
                assert!(source.to_string().contains("vocab.txt"));
            }
            other => panic!("want Error::Io, got {other:?}"),
        }
        let no_cls = WordPiece::from_vocab_text("[UNK]\n[SEP]\nthe\n", Path::new("v.txt"));
        assert!(matches!(no_cls, Err(Error::Format { .. })));
    }
}
