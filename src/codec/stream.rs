//! The container of a Coddyac stream: magic, version, and tagged sections with lengths.
//!
//! ```text
//! magic "CDYC" | major u8 | minor u8 | section count u8 | reserved u8
//! then per section: tag [u8; 4] | byte length u32 LE | payload
//! ```
//! Wire values never change within a major version; a decoder refuses a newer major or
//! a newer minor, unknown or missing sections, truncated input and trailing bytes.

use super::error::{CodecError, ErrorKind};

pub const MAGIC: &[u8; 4] = b"CDYC";
pub const VERSION_MAJOR: u8 = 1;
/// 1.1: lag prediction of the basis signals (BASE); 1.2: the feature vectors' prediction
/// inside a cluster mixes in the neighbours' mean (FEAT). A decoder decodes every earlier minor.
pub const VERSION_MINOR: u8 = 2;
const PREAMBLE: usize = 8;

/// Section tags, in the order they appear.
pub mod tag {
    pub const HEADER: [u8; 4] = *b"HEAD";
    pub const TIMES: [u8; 4] = *b"TIME";
    pub const CONNECTIVITY: [u8; 4] = *b"CONN";
    pub const LABELS: [u8; 4] = *b"LABL";
    pub const BASIS: [u8; 4] = *b"BASE";
    pub const FEATURES: [u8; 4] = *b"FEAT";
    pub const DEBLOCK: [u8; 4] = *b"DBLK";
}

pub fn tag_name(t: [u8; 4]) -> String {
    String::from_utf8_lossy(&t).into_owned()
}

/// Assembles a stream section by section.
#[derive(Default)]
pub struct StreamWriter {
    sections: Vec<([u8; 4], Vec<u8>)>,
}

impl StreamWriter {
    pub fn section(&mut self, tag: [u8; 4], payload: Vec<u8>) {
        self.sections.push((tag, payload));
    }

    pub fn finish(self) -> Vec<u8> {
        let mut out = Vec::new();
        out.extend_from_slice(MAGIC);
        out.push(VERSION_MAJOR);
        out.push(VERSION_MINOR);
        out.push(self.sections.len() as u8);
        out.push(0);
        for (t, p) in self.sections {
            out.extend_from_slice(&t);
            out.extend_from_slice(&(p.len() as u32).to_le_bytes());
            out.extend_from_slice(&p);
        }
        out
    }
}

/// One section of a parsed stream.
#[derive(Clone, Copy, Debug)]
pub struct Section<'a> {
    pub tag: [u8; 4],
    /// Offset of the payload from the start of the stream (for error messages).
    pub offset: usize,
    pub payload: &'a [u8],
}

/// Splits a stream into its sections; checks magic, version and lengths.
pub fn parse(bytes: &[u8]) -> Result<Vec<Section<'_>>, CodecError> {
    parse_versioned(bytes).map(|(_, sections)| sections)
}

/// [`parse`], with the stream's minor version (where the formats of 1.0, 1.1 and 1.2 differ).
pub fn parse_versioned(bytes: &[u8]) -> Result<(u8, Vec<Section<'_>>), CodecError> {
    let err = |kind, offset| CodecError::new(kind, "preamble", offset);
    if bytes.len() < PREAMBLE {
        return Err(err(ErrorKind::Truncated { needed: PREAMBLE, available: bytes.len() }, 0));
    }
    if &bytes[..4] != MAGIC {
        return Err(err(ErrorKind::BadMagic, 0));
    }
    let (major, minor) = (bytes[4], bytes[5]);
    if major != VERSION_MAJOR || minor > VERSION_MINOR {
        return Err(err(ErrorKind::UnsupportedVersion { major, minor }, 4));
    }
    let count = bytes[6] as usize;
    let mut sections = Vec::with_capacity(count);
    let mut pos = PREAMBLE;
    for _ in 0..count {
        if bytes.len() - pos < 8 {
            return Err(err(ErrorKind::Truncated { needed: 8, available: bytes.len() - pos }, pos));
        }
        let t: [u8; 4] = bytes[pos..pos + 4].try_into().expect("4 bytes");
        let len = u32::from_le_bytes(bytes[pos + 4..pos + 8].try_into().expect("4 bytes")) as usize;
        pos += 8;
        if bytes.len() - pos < len {
            return Err(CodecError::new(
                ErrorKind::Truncated { needed: len, available: bytes.len() - pos },
                &tag_name(t),
                pos,
            ));
        }
        sections.push(Section { tag: t, offset: pos, payload: &bytes[pos..pos + len] });
        pos += len;
    }
    if pos != bytes.len() {
        return Err(err(ErrorKind::TrailingBytes { count: bytes.len() - pos }, pos));
    }
    Ok((minor, sections))
}

/// Reads little-endian fixed-width values from a section payload, with offsets in errors.
pub struct ByteReader<'a> {
    data: &'a [u8],
    pos: usize,
    section: &'static str,
    base: usize,
}

impl<'a> ByteReader<'a> {
    pub fn new(section: &Section<'a>, name: &'static str) -> Self {
        ByteReader { data: section.payload, pos: 0, section: name, base: section.offset }
    }

    pub fn error(&self, kind: ErrorKind) -> CodecError {
        CodecError::new(kind, self.section, self.base + self.pos)
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], CodecError> {
        if self.data.len() - self.pos < n {
            return Err(self.error(ErrorKind::Truncated { needed: n, available: self.data.len() - self.pos }));
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    pub fn u8(&mut self) -> Result<u8, CodecError> {
        Ok(self.take(1)?[0])
    }

    pub fn u32(&mut self) -> Result<u32, CodecError> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().expect("4 bytes")))
    }

    pub fn f32(&mut self) -> Result<f32, CodecError> {
        Ok(f32::from_le_bytes(self.take(4)?.try_into().expect("4 bytes")))
    }

    /// The bytes not read yet.
    pub fn rest(&mut self) -> &'a [u8] {
        let s = &self.data[self.pos..];
        self.pos = self.data.len();
        s
    }

    pub fn offset(&self) -> usize {
        self.base + self.pos
    }

    pub fn finish(&self) -> Result<(), CodecError> {
        if self.pos != self.data.len() {
            return Err(self.error(ErrorKind::TrailingBytes { count: self.data.len() - self.pos }));
        }
        Ok(())
    }
}

/// Appends little-endian values.
pub fn put_u32(out: &mut Vec<u8>, v: u32) {
    out.extend_from_slice(&v.to_le_bytes());
}

pub fn put_f32(out: &mut Vec<u8>, v: f32) {
    out.extend_from_slice(&v.to_le_bytes());
}
