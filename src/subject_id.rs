//! A subject's id, checked once: ASCII letters, digits, `-`, `_` and `.`, 1 to 64 characters,
//! not starting with `.`. Ids name files (recordings) and appear in logs, so anything else
//! (newlines, NUL, bidi controls, `/`) is refused where an id comes in: the protocol's
//! `select_subject`, `[daemon] subject`, `sesc record --subject`, a recording's header.

use std::fmt;

/// Longest id, in characters (ASCII: also bytes).
pub const MAX_SUBJECT_ID_CHARS: usize = 64;

/// A valid subject id (see the module's doc); only [`SubjectId::parse`] makes one.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize)]
#[serde(transparent)]
pub struct SubjectId(String);

/// Why a string is not a subject id; the message names the character and its position.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SubjectIdError {
    #[error("a subject id must not be empty")]
    Empty,
    #[error("a subject id is at most {MAX_SUBJECT_ID_CHARS} characters, this one has {0}")]
    TooLong(usize),
    #[error(
        "subject id {escaped}: character {position} is {found} ({code}); allowed are ASCII \
         letters, digits, '-', '_' and '.'"
    )]
    BadCharacter {
        /// The id as a quoted, escaped string (safe to log).
        escaped: String,
        /// 1-based, in characters.
        position: usize,
        found: String,
        code: String,
    },
    #[error("subject id {0:?}: must not start with '.'")]
    LeadingDot(String),
}

fn allowed(c: char) -> bool {
    c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.')
}

impl SubjectId {
    pub fn parse(s: &str) -> Result<SubjectId, SubjectIdError> {
        if s.is_empty() {
            return Err(SubjectIdError::Empty);
        }
        if let Some((i, c)) = s.chars().enumerate().find(|(_, c)| !allowed(*c)) {
            let escaped: String = s.chars().take(80).flat_map(char::escape_debug).collect();
            return Err(SubjectIdError::BadCharacter {
                escaped: format!("\"{escaped}\""),
                position: i + 1,
                found: format!("'{}'", c.escape_debug()),
                code: format!("U+{:04X}", u32::from(c)),
            });
        }
        // only ASCII is left: characters are bytes
        if s.len() > MAX_SUBJECT_ID_CHARS {
            return Err(SubjectIdError::TooLong(s.len()));
        }
        if s.starts_with('.') {
            return Err(SubjectIdError::LeadingDot(s.to_string()));
        }
        Ok(SubjectId(s.to_string()))
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for SubjectId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // nothing to escape: the character set is safe in logs and file names
        f.write_str(&self.0)
    }
}

impl std::str::FromStr for SubjectId {
    type Err = SubjectIdError;
    fn from_str(s: &str) -> Result<SubjectId, SubjectIdError> {
        SubjectId::parse(s)
    }
}

impl<'de> serde::Deserialize<'de> for SubjectId {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<SubjectId, D::Error> {
        let s = String::deserialize(d)?;
        SubjectId::parse(&s).map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn safe_ids_pass_and_the_refusal_names_the_character() {
        for ok in ["p017", "sim-1", "A.b_c-9", &"x".repeat(64)] {
            assert_eq!(SubjectId::parse(ok).unwrap().as_str(), ok);
        }
        let e = SubjectId::parse("p01\nINFO forged")
            .unwrap_err()
            .to_string();
        assert!(e.contains("character 4 is '\\n' (U+000A)"), "{e}");
        assert!(
            !e.contains('\n'),
            "the message itself is one safe line: {e}"
        );
        let e = SubjectId::parse("ab\u{202e}cd").unwrap_err().to_string();
        assert!(e.contains("character 3") && e.contains("U+202E"), "{e}");
        let e = SubjectId::parse("a\0").unwrap_err().to_string();
        assert!(e.contains("U+0000"), "{e}");
        assert!(SubjectId::parse("../etc").is_err());
        assert!(SubjectId::parse(".hidden")
            .unwrap_err()
            .to_string()
            .contains("start"));
        assert_eq!(SubjectId::parse(""), Err(SubjectIdError::Empty));
        assert_eq!(
            SubjectId::parse(&"x".repeat(65)),
            Err(SubjectIdError::TooLong(65))
        );
        let id: SubjectId = serde_json::from_str("\"p017\"").unwrap();
        assert_eq!(serde_json::to_string(&id).unwrap(), "\"p017\"");
        assert!(serde_json::from_str::<SubjectId>("\"a b\"").is_err());
    }
}
