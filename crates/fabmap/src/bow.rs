//! Bag-of-words: the set of vocabulary words present in an image, and the
//! text format of the fixtures (`train_bow.txt`, `test_bow.txt`):
//!
//! ```text
//! # V=<V> images=<n>
//! <ascending word indices of image 0, separated by single spaces>
//! ...
//! ```
//!
//! Line k + 1 is image k; an empty line is an image with no words.
//! openFABMAP read such data as 0/1 float rows; only presence matters.

use std::fmt::Write as _;

use crate::FabmapError;

/// Index of a vocabulary word (0-based).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct WordId(pub u32);

impl WordId {
    /// The index as `usize`, for indexing per-word tables.
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

/// The words present in one image: strictly ascending, no repeats.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct BagOfWords {
    words: Vec<WordId>,
}

impl BagOfWords {
    /// A bag from strictly ascending words; `None` if they are not.
    pub fn from_sorted(words: Vec<WordId>) -> Option<Self> {
        words
            .windows(2)
            .all(|w| w[0] < w[1])
            .then_some(Self { words })
    }

    /// A bag from words in any order, repeats allowed (they are merged).
    pub fn from_unsorted(mut words: Vec<WordId>) -> Self {
        words.sort_unstable();
        words.dedup();
        Self { words }
    }

    /// The words, ascending.
    pub fn words(&self) -> &[WordId] {
        &self.words
    }

    /// Number of distinct words present.
    pub fn len(&self) -> usize {
        self.words.len()
    }

    /// True if the image holds no word.
    pub fn is_empty(&self) -> bool {
        self.words.is_empty()
    }

    /// True if `word` is present.
    pub fn contains(&self, word: WordId) -> bool {
        self.words.binary_search(&word).is_ok()
    }

    /// The largest word present, if any.
    pub fn max_word(&self) -> Option<WordId> {
        self.words.last().copied()
    }

    /// Error unless every word is below `vocabulary_size`.
    pub fn check_vocabulary(&self, vocabulary_size: usize) -> Result<(), FabmapError> {
        match self.max_word() {
            Some(word) if word.index() >= vocabulary_size => {
                Err(FabmapError::ImageWordOutOfRange {
                    word: word.0,
                    vocabulary_size,
                })
            }
            _ => Ok(()),
        }
    }
}

/// A sequence of images over one vocabulary of `vocabulary_size` words.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BowSet {
    vocabulary_size: usize,
    images: Vec<BagOfWords>,
}

impl BowSet {
    /// A set; error if an image holds a word `>= vocabulary_size`.
    pub fn new(vocabulary_size: usize, images: Vec<BagOfWords>) -> Result<Self, FabmapError> {
        for image in &images {
            image.check_vocabulary(vocabulary_size)?;
        }
        Ok(Self {
            vocabulary_size,
            images,
        })
    }

    /// The vocabulary size V.
    pub fn vocabulary_size(&self) -> usize {
        self.vocabulary_size
    }

    /// The images, in order.
    pub fn images(&self) -> &[BagOfWords] {
        &self.images
    }

    /// Parses the fixture text format (see the module docs). Errors name
    /// the 1-based line: empty text, missing or malformed header, word
    /// index >= V, unsorted or repeated indices, image count differing
    /// from the header.
    pub fn parse(text: &str) -> Result<Self, FabmapError> {
        if text.trim().is_empty() {
            return Err(FabmapError::EmptyBowText);
        }
        let mut lines = text.lines();
        let header = lines.next().ok_or(FabmapError::EmptyBowText)?;
        let (vocabulary_size, expected_images) =
            parse_header(header).ok_or_else(|| FabmapError::BadBowHeader {
                line: 1,
                found: header.to_owned(),
            })?;
        if vocabulary_size > MAX_VOCABULARY {
            return Err(FabmapError::HeaderTooLarge {
                line: 1,
                field: "V",
                found: vocabulary_size,
                max: MAX_VOCABULARY,
            });
        }
        // Never more images than the text has lines (a header's count is
        // checked against the lines below, not trusted for allocation).
        let mut images = Vec::with_capacity(expected_images.min(text.lines().count()));
        for (k, line_text) in lines.enumerate() {
            let line = k + 2;
            if k >= expected_images {
                return Err(FabmapError::ImageCountMismatch {
                    line,
                    expected: expected_images,
                    found: k + 1 + text.lines().skip(line).count(),
                });
            }
            images.push(parse_image_line(line_text, line, vocabulary_size)?);
        }
        if images.len() != expected_images {
            return Err(FabmapError::ImageCountMismatch {
                line: 1,
                expected: expected_images,
                found: images.len(),
            });
        }
        Ok(Self {
            vocabulary_size,
            images,
        })
    }

    /// Error unless the set's vocabulary size is `expected`; `what` names
    /// the file in the error, which points at its header (line 1).
    pub fn expect_vocabulary_size(
        &self,
        what: &'static str,
        expected: usize,
    ) -> Result<(), FabmapError> {
        if self.vocabulary_size == expected {
            Ok(())
        } else {
            Err(FabmapError::BowVocabularyMismatch {
                what,
                line: 1,
                expected,
                found: self.vocabulary_size,
            })
        }
    }

    /// Writes the fixture text format; [`BowSet::parse`] reads it back.
    pub fn to_text(&self) -> String {
        let mut out = format!(
            "# V={} images={}\n",
            self.vocabulary_size,
            self.images.len()
        );
        for image in &self.images {
            for (n, word) in image.words().iter().enumerate() {
                if n > 0 {
                    out.push(' ');
                }
                write!(out, "{}", word.0).expect("writing to a String cannot fail");
            }
            out.push('\n');
        }
        out
    }
}

/// The largest vocabulary a bag-of-words file may declare (word ids are
/// u32; openFABMAP's vocabularies hold thousands of words).
pub const MAX_VOCABULARY: usize = 1 << 24;

/// `# V=<V> images=<n>` -> (V, n).
fn parse_header(line: &str) -> Option<(usize, usize)> {
    let rest = line.strip_prefix('#')?;
    let mut tokens = rest.split_whitespace();
    let vocabulary_size = tokens.next()?.strip_prefix("V=")?.parse().ok()?;
    let images = tokens.next()?.strip_prefix("images=")?.parse().ok()?;
    tokens.next().is_none().then_some((vocabulary_size, images))
}

fn parse_image_line(
    text: &str,
    line: usize,
    vocabulary_size: usize,
) -> Result<BagOfWords, FabmapError> {
    let mut words: Vec<WordId> = Vec::new();
    for token in text.split_whitespace() {
        let word: u64 = token.parse().map_err(|_| FabmapError::BadWordToken {
            line,
            token: token.to_owned(),
        })?;
        if word >= vocabulary_size as u64 {
            return Err(FabmapError::WordOutOfRange {
                line,
                word,
                vocabulary_size,
            });
        }
        let word = WordId(u32::try_from(word).expect("word < V <= MAX_VOCABULARY < 2^32"));
        if let Some(&previous) = words.last() {
            if word == previous {
                return Err(FabmapError::DuplicateWord { line, word: word.0 });
            }
            if word < previous {
                return Err(FabmapError::UnsortedWords {
                    line,
                    previous: previous.0,
                    word: word.0,
                });
            }
        }
        words.push(word);
    }
    Ok(BagOfWords { words })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn oversized_headers_are_refused_before_allocating() {
        // A count of images beyond the file's lines is a count mismatch,
        // not a terabyte allocation.
        for header in [
            "# V=300 images=18446744073709551615",
            "# V=5 images=1000000000000",
        ] {
            assert!(matches!(
                BowSet::parse(&format!("{header}\n0\n")),
                Err(FabmapError::ImageCountMismatch { .. })
            ));
        }
        // A vocabulary beyond u32 words (whose word 2^32 panicked) or beyond
        // what the file format accepts.
        for header in ["# V=99999999999 images=1", "# V=2000000000 images=1"] {
            assert!(matches!(
                BowSet::parse(&format!("{header}\n4294967296\n")),
                Err(FabmapError::HeaderTooLarge { field: "V", .. })
            ));
        }
        let big = BowSet::parse("# V=30000 images=1\n0 29999\n").expect("parses");
        assert!(matches!(
            crate::train_chow_liu(&big, 0.0),
            Err(FabmapError::TreeTooLarge { found: 30000, .. })
        ));
    }

    #[test]
    fn parses_and_writes_back() {
        let text = "# V=5 images=3\n0 3 4\n\n2\n";
        let set = BowSet::parse(text).expect("valid text");
        assert_eq!(set.vocabulary_size(), 5);
        assert_eq!(set.images().len(), 3);
        assert_eq!(set.images()[0].words(), &[WordId(0), WordId(3), WordId(4)]);
        assert!(set.images()[1].is_empty());
        assert!(set.images()[2].contains(WordId(2)));
        assert_eq!(set.to_text(), text);
    }

    #[test]
    fn malformed_files_name_the_line() {
        assert_eq!(BowSet::parse(""), Err(FabmapError::EmptyBowText));
        assert_eq!(BowSet::parse(" \n\n"), Err(FabmapError::EmptyBowText));
        assert_eq!(
            BowSet::parse("1 2 3\n"),
            Err(FabmapError::BadBowHeader {
                line: 1,
                found: "1 2 3".into()
            })
        );
        assert!(matches!(
            BowSet::parse("# V=x images=1\n0\n"),
            Err(FabmapError::BadBowHeader { line: 1, .. })
        ));
        assert_eq!(
            BowSet::parse("# V=5 images=2\n0 1\n2 5\n"),
            Err(FabmapError::WordOutOfRange {
                line: 3,
                word: 5,
                vocabulary_size: 5
            })
        );
        assert_eq!(
            BowSet::parse("# V=5 images=2\n0 3 1\n2\n"),
            Err(FabmapError::UnsortedWords {
                line: 2,
                previous: 3,
                word: 1
            })
        );
        assert_eq!(
            BowSet::parse("# V=5 images=2\n0\n2 2\n"),
            Err(FabmapError::DuplicateWord { line: 3, word: 2 })
        );
        assert_eq!(
            BowSet::parse("# V=5 images=2\n0\n1 a\n"),
            Err(FabmapError::BadWordToken {
                line: 3,
                token: "a".into()
            })
        );
        assert_eq!(
            BowSet::parse("# V=5 images=3\n0\n1\n"),
            Err(FabmapError::ImageCountMismatch {
                line: 1,
                expected: 3,
                found: 2
            })
        );
        assert_eq!(
            BowSet::parse("# V=5 images=1\n0\n1\n2\n"),
            Err(FabmapError::ImageCountMismatch {
                line: 3,
                expected: 1,
                found: 3
            })
        );
    }

    #[test]
    fn bag_invariants() {
        assert!(BagOfWords::from_sorted(vec![WordId(1), WordId(1)]).is_none());
        assert!(BagOfWords::from_sorted(vec![WordId(2), WordId(1)]).is_none());
        let bag = BagOfWords::from_unsorted(vec![WordId(4), WordId(1), WordId(4)]);
        assert_eq!(bag.words(), &[WordId(1), WordId(4)]);
        assert_eq!(
            bag.check_vocabulary(4),
            Err(FabmapError::ImageWordOutOfRange {
                word: 4,
                vocabulary_size: 4
            })
        );
    }
}
