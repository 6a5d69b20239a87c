//! Line framing of a byte stream (any split), with the line length limit.

#[allow(unused_imports)]
use super::*;

/// Splits a byte stream into lines of at most `max` bytes. A longer line is reported once and
/// skipped up to its newline, so the stream carries on after it; memory stays bounded.
#[derive(Debug)]
pub struct LineFramer {
    buf: Vec<u8>,
    max: usize,
    /// Bytes of an overlong line skipped so far (None: not skipping).
    skipping: Option<usize>,
}

/// One framed line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Framed {
    /// A line without its `\n` (and `\r`).
    Line(Vec<u8>),
    /// A line longer than the limit (its length so far, in bytes): refused.
    TooLong(usize),
}

impl LineFramer {
    pub fn new(max: usize) -> LineFramer {
        LineFramer {
            buf: Vec::new(),
            max: max.max(1),
            skipping: None,
        }
    }

    pub fn push(&mut self, mut data: &[u8], out: &mut Vec<Framed>) {
        while !data.is_empty() {
            let nl = data.iter().position(|&b| b == b'\n');
            let (chunk, rest, ended) = match nl {
                Some(i) => (&data[..i], &data[i + 1..], true),
                None => (data, &data[data.len()..], false),
            };
            data = rest;
            if let Some(skipped) = self.skipping.as_mut() {
                *skipped += chunk.len();
                if ended {
                    self.skipping = None;
                }
                continue;
            }
            if self.buf.len() + chunk.len() > self.max {
                out.push(Framed::TooLong(self.buf.len() + chunk.len()));
                self.buf.clear();
                if !ended {
                    self.skipping = Some(0);
                }
                continue;
            }
            self.buf.extend_from_slice(chunk);
            if ended {
                let mut line = std::mem::take(&mut self.buf);
                if line.last() == Some(&b'\r') {
                    line.pop();
                }
                out.push(Framed::Line(line));
            }
        }
    }

    /// The end of the stream: a last line without a newline is still a line.
    pub fn finish(&mut self, out: &mut Vec<Framed>) {
        if self.skipping.take().is_none() && !self.buf.is_empty() {
            let mut line = std::mem::take(&mut self.buf);
            if line.last() == Some(&b'\r') {
                line.pop();
            }
            out.push(Framed::Line(line));
        }
        self.buf.clear();
    }
}
