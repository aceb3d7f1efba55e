//! The codec's error type: what went wrong, in which section, at which byte offset.

use std::fmt;

/// An error while encoding or decoding a stream.
#[derive(Debug, Clone, PartialEq)]
pub struct CodecError {
    kind: ErrorKind,
    section: String,
    offset: usize,
}

/// What went wrong. Kept non-exhaustive so that new checks do not break callers.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum ErrorKind {
    BadMagic,
    UnsupportedVersion { major: u8, minor: u8 },
    Truncated { needed: usize, available: usize },
    TrailingBytes { count: usize },
    MissingSection { expected: String, found: Option<String> },
    LimitExceeded { what: &'static str, value: u64, limit: u64 },
    Corrupt(String),
    /// The input animation cannot be encoded (bad shape, values).
    InvalidInput(String),
}

impl CodecError {
    pub fn new(kind: ErrorKind, section: &str, offset: usize) -> Self {
        CodecError { kind, section: section.to_string(), offset }
    }

    pub fn corrupt(section: &str, offset: usize, what: impl Into<String>) -> Self {
        Self::new(ErrorKind::Corrupt(what.into()), section, offset)
    }

    pub fn invalid_input(what: impl Into<String>) -> Self {
        Self::new(ErrorKind::InvalidInput(what.into()), "input", 0)
    }

    pub fn kind(&self) -> &ErrorKind {
        &self.kind
    }

    pub fn section(&self) -> &str {
        &self.section
    }

    pub fn offset(&self) -> usize {
        self.offset
    }
}

impl fmt::Display for CodecError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let ErrorKind::InvalidInput(s) = &self.kind {
            return write!(f, "cannot encode: {s}");
        }
        write!(f, "stream section {} at byte {}: ", self.section, self.offset)?;
        match &self.kind {
            ErrorKind::BadMagic => write!(f, "not a Coddyac stream (bad magic)"),
            ErrorKind::UnsupportedVersion { major, minor } => write!(
                f,
                "stream version {major}.{minor} is not supported (this decoder reads {}.0 to {}.{})",
                super::stream::VERSION_MAJOR,
                super::stream::VERSION_MAJOR,
                super::stream::VERSION_MINOR
            ),
            ErrorKind::Truncated { needed, available } => {
                write!(f, "truncated: {needed} bytes needed, {available} available")
            }
            ErrorKind::TrailingBytes { count } => write!(f, "{count} trailing bytes"),
            ErrorKind::MissingSection { expected, found } => match found {
                Some(t) => write!(f, "expected section {expected}, found {t}"),
                None => write!(f, "expected section {expected}, found end of stream"),
            },
            ErrorKind::LimitExceeded { what, value, limit } => {
                write!(f, "{what} = {value} exceeds the limit {limit}")
            }
            ErrorKind::Corrupt(s) => write!(f, "corrupt: {s}"),
            ErrorKind::InvalidInput(s) => write!(f, "{s}"),
        }
    }
}

impl std::error::Error for CodecError {}
