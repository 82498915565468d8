//! The text lexer the readers share: numbered lines, whitespace tokens,
//! numbers parsed with errors that name the file and the line.

use std::path::Path;

use super::{ImportError, Place};

/// Lines of a text file (`\n` or `\r\n`), numbered from 1, without terminators.
pub(super) struct Lines<'a> {
    data: &'a [u8],
    pos: usize,
    number: u64,
}

impl<'a> Lines<'a> {
    pub(super) fn new(data: &'a [u8]) -> Self {
        Lines::resume(data, 0, 0)
    }

    /// Lines from byte `pos`, where `number` lines have been read already.
    pub(super) fn resume(data: &'a [u8], pos: usize, number: u64) -> Self {
        Lines { data, pos, number }
    }

    /// Byte offset of the next line.
    pub(super) fn pos(&self) -> usize {
        self.pos
    }

    /// Number of the line returned last (once exhausted: the last line).
    pub(super) fn number(&self) -> u64 {
        self.number
    }
}

impl<'a> Iterator for Lines<'a> {
    type Item = (u64, &'a [u8]);

    fn next(&mut self) -> Option<(u64, &'a [u8])> {
        let rest = self.data.get(self.pos..).filter(|r| !r.is_empty())?;
        let (line, advance) = match rest.iter().position(|&b| b == b'\n') {
            Some(i) => (&rest[..i], i + 1),
            None => (rest, rest.len()),
        };
        self.pos += advance;
        self.number += 1;
        Some((self.number, line.strip_suffix(b"\r").unwrap_or(line)))
    }
}

/// The byte offset in `data` just past `part`, a slice of it (a line just
/// read): how far a reader has come.
pub(super) fn end_of(data: &[u8], part: &[u8]) -> u64 {
    let at = part.as_ptr().addr().saturating_sub(data.as_ptr().addr());
    (at + part.len()) as u64
}

/// Whitespace-separated tokens of a line.
pub(super) fn tokens(line: &[u8]) -> impl Iterator<Item = &[u8]> {
    line.split(|b| b.is_ascii_whitespace())
        .filter(|t| !t.is_empty())
}

/// A token for an error message: lossy UTF-8, escaped, at most 40 characters.
pub(super) fn show(tok: &[u8]) -> String {
    let text = String::from_utf8_lossy(tok);
    let mut out: String = text.chars().take(40).flat_map(char::escape_debug).collect();
    if text.chars().nth(40).is_some() {
        out.push_str("...");
    }
    out
}

pub(super) fn parse_f64(path: &Path, line: u64, tok: &[u8]) -> Result<f64, ImportError> {
    std::str::from_utf8(tok)
        .ok()
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| {
            let msg = format!("cannot parse `{}` as a number", show(tok));
            ImportError::invalid(path, Place::Line(line), msg)
        })
}

pub(super) fn parse_int(path: &Path, line: u64, tok: &[u8]) -> Result<i64, ImportError> {
    std::str::from_utf8(tok)
        .ok()
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| {
            let msg = format!("cannot parse `{}` as an integer", show(tok));
            ImportError::invalid(path, Place::Line(line), msg)
        })
}
