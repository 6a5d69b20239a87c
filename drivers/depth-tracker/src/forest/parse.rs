//! The ASCII tree format PCL publishes: the depth, then one line of five integers per split
//! node in heap order, then one leaf label per line. Errors name the line (and node or leaf).

use super::{Node, Tree, MAX_DEPTH};
use crate::parts::PART_COUNT;

/// What went wrong in a tree file; line numbers count from 1, nodes and leaves from 0.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ParseError {
    #[error("line {line}: expected the tree depth (an integer 0..={MAX_DEPTH}), found {found}")]
    Depth { line: usize, found: String },
    #[error("line {line}: tree depth {depth} refused (at most {MAX_DEPTH})")]
    DepthTooLarge { line: usize, depth: String },
    #[error("node {node} (line {line}): expected 5 integers, found {found}")]
    Node {
        node: usize,
        line: usize,
        found: String,
    },
    #[error("node {node} (line {line}): {found} does not fit in int16")]
    NodeRange {
        node: usize,
        line: usize,
        found: String,
    },
    #[error("leaf {leaf} (line {line}): expected one label 0..24, found {found}")]
    Leaf {
        leaf: usize,
        line: usize,
        found: String,
    },
    #[error("leaf {leaf} (line {line}): label {found} is outside 0..24")]
    LeafRange {
        leaf: usize,
        line: usize,
        found: String,
    },
    #[error("the file ends after {found} of the {expected} {what} of a depth-{depth} tree")]
    Truncated {
        what: &'static str,
        found: usize,
        expected: usize,
        depth: u32,
    },
    #[error("line {line}: unexpected {found} after the {leaves} leaves")]
    Trailing {
        line: usize,
        leaves: usize,
        found: String,
    },
}

/// Non-blank lines with their 1-based numbers.
struct Lines<'a> {
    rest: &'a [u8],
    line: usize,
}

impl<'a> Lines<'a> {
    fn next_line(&mut self) -> Option<(usize, &'a [u8])> {
        while !self.rest.is_empty() {
            let end = self
                .rest
                .iter()
                .position(|&b| b == b'\n')
                .unwrap_or(self.rest.len());
            let line = &self.rest[..end];
            self.rest = &self.rest[(end + 1).min(self.rest.len())..];
            self.line += 1;
            if line.iter().any(|b| !b.is_ascii_whitespace()) {
                return Some((self.line, line));
            }
        }
        None
    }
}

fn tokens(line: &[u8]) -> impl Iterator<Item = &[u8]> {
    line.split(|b| b.is_ascii_whitespace())
        .filter(|t| !t.is_empty())
}

/// How a token is shown in an error: quoted, cut to 20 characters.
fn show(token: &[u8]) -> String {
    let s = String::from_utf8_lossy(token);
    if s.chars().count() > 20 {
        format!("'{}…'", s.chars().take(20).collect::<String>())
    } else {
        format!("'{s}'")
    }
}

enum Parsed {
    Int(i64),
    /// Digits, but more than any i16/label could hold.
    TooLarge,
    NotInt,
}

fn parse_int(t: &[u8]) -> Parsed {
    let (neg, digits) = match t.first() {
        Some(b'-') => (true, &t[1..]),
        Some(b'+') => (false, &t[1..]),
        _ => (false, t),
    };
    if digits.is_empty() || !digits.iter().all(u8::is_ascii_digit) {
        return Parsed::NotInt;
    }
    let mut v: i64 = 0;
    for &d in digits {
        v = v * 10 + (d - b'0') as i64;
        if v > 1 << 40 {
            return Parsed::TooLarge;
        }
    }
    Parsed::Int(if neg { -v } else { v })
}

pub(super) fn parse_tree(text: &[u8]) -> Result<Tree, ParseError> {
    let mut lines = Lines {
        rest: text,
        line: 0,
    };
    let (line, first) = lines.next_line().ok_or(ParseError::Depth {
        line: 1,
        found: "an empty file".into(),
    })?;
    let mut toks = tokens(first);
    let tok = toks.next().unwrap_or_default();
    if let Some(extra) = toks.next() {
        return Err(ParseError::Depth {
            line,
            found: format!("{} then {}", show(tok), show(extra)),
        });
    }
    let depth = match parse_int(tok) {
        Parsed::Int(d) if (0..=MAX_DEPTH as i64).contains(&d) => d as u32,
        Parsed::Int(d) if d > MAX_DEPTH as i64 => {
            return Err(ParseError::DepthTooLarge {
                line,
                depth: d.to_string(),
            })
        }
        Parsed::TooLarge if !tok.starts_with(b"-") => {
            return Err(ParseError::DepthTooLarge {
                line,
                depth: String::from_utf8_lossy(tok).into_owned(),
            })
        }
        _ => {
            return Err(ParseError::Depth {
                line,
                found: show(tok),
            })
        }
    };
    let node_count = (1usize << depth) - 1;
    let leaf_count = 1usize << depth;
    // Capacity bounded by the input so a lying header cannot make us allocate 160 MB.
    let mut nodes = Vec::with_capacity(node_count.min(text.len() / 10));
    for node in 0..node_count {
        let (line, l) = lines.next_line().ok_or(ParseError::Truncated {
            what: "nodes",
            found: node,
            expected: node_count,
            depth,
        })?;
        let mut vals = [0i16; 5];
        let mut count = 0;
        for tok in tokens(l) {
            if count == 5 {
                return Err(ParseError::Node {
                    node,
                    line,
                    found: format!("{} values", tokens(l).count()),
                });
            }
            vals[count] = match parse_int(tok) {
                Parsed::Int(x) => i16::try_from(x).map_err(|_| ParseError::NodeRange {
                    node,
                    line,
                    found: show(tok),
                })?,
                Parsed::TooLarge => {
                    return Err(ParseError::NodeRange {
                        node,
                        line,
                        found: show(tok),
                    })
                }
                Parsed::NotInt => {
                    return Err(ParseError::Node {
                        node,
                        line,
                        found: show(tok),
                    })
                }
            };
            count += 1;
        }
        if count < 5 {
            return Err(ParseError::Node {
                node,
                line,
                found: format!("{count} values"),
            });
        }
        let [du1, dv1, du2, dv2, thresh] = vals;
        nodes.push(Node {
            du1,
            dv1,
            du2,
            dv2,
            thresh,
        });
    }
    let mut leaves = Vec::with_capacity(leaf_count.min(text.len() / 2));
    for leaf in 0..leaf_count {
        let (line, l) = lines.next_line().ok_or(ParseError::Truncated {
            what: "leaves",
            found: leaf,
            expected: leaf_count,
            depth,
        })?;
        let mut toks = tokens(l);
        let tok = toks.next().unwrap_or_default();
        if toks.next().is_some() {
            return Err(ParseError::Leaf {
                leaf,
                line,
                found: format!("{} values", tokens(l).count()),
            });
        }
        match parse_int(tok) {
            Parsed::Int(x) if (0..PART_COUNT as i64).contains(&x) => leaves.push(x as u8),
            Parsed::Int(_) | Parsed::TooLarge => {
                return Err(ParseError::LeafRange {
                    leaf,
                    line,
                    found: show(tok),
                })
            }
            Parsed::NotInt => {
                return Err(ParseError::Leaf {
                    leaf,
                    line,
                    found: show(tok),
                })
            }
        }
    }
    if let Some((line, l)) = lines.next_line() {
        return Err(ParseError::Trailing {
            line,
            leaves: leaf_count,
            found: show(tokens(l).next().unwrap_or_default()),
        });
    }
    Ok(Tree {
        depth,
        nodes,
        leaves,
    })
}
