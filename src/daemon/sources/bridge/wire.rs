//! Wire messages: one JSON line parsed into a message, or a bad line with its reason.

#[allow(unused_imports)]
use super::*;

/// Why a line, or a part of one, was refused. Counted under [`BadReason::name`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum BadReason {
    // whole lines
    NotUtf8,
    NotJson,
    NotObject,
    TooLong,
    MissingType,
    UnknownType,
    UnsupportedVersion,
    UnknownMapping,
    UnknownUnits,
    UnknownAxes,
    BadField,
    NotLoopback,
    // parts of a line (the rest of the line is kept)
    UnknownJoint,
    BadCoordinate,
    /// A joint at the camera (some trackers send a lost joint as `[0, 0, 0]`).
    TooNear,
    BadConfidence,
    BadTime,
}

impl BadReason {
    pub fn name(self) -> &'static str {
        match self {
            BadReason::NotUtf8 => "not_utf8",
            BadReason::NotJson => "not_json",
            BadReason::NotObject => "not_object",
            BadReason::TooLong => "too_long",
            BadReason::MissingType => "missing_type",
            BadReason::UnknownType => "unknown_type",
            BadReason::UnsupportedVersion => "unsupported_version",
            BadReason::UnknownMapping => "unknown_mapping",
            BadReason::UnknownUnits => "unknown_units",
            BadReason::UnknownAxes => "unknown_axes",
            BadReason::BadField => "bad_field",
            BadReason::NotLoopback => "not_loopback",
            BadReason::UnknownJoint => "unknown_joint",
            BadReason::BadCoordinate => "bad_coordinate",
            BadReason::TooNear => "too_near",
            BadReason::BadConfidence => "bad_confidence",
            BadReason::BadTime => "bad_time",
        }
    }
}

/// A refused line (or part of one) and what was wrong.
#[derive(Debug, Clone, PartialEq)]
pub struct BadLine {
    pub reason: BadReason,
    pub detail: String,
}

impl BadLine {
    pub(super) fn new(reason: BadReason, detail: impl Into<String>) -> BadLine {
        BadLine {
            reason,
            detail: detail.into(),
        }
    }
}

/// Per-sender or per-message choices; None = not said.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Conventions {
    pub mapping: Option<Mapping>,
    pub units: Option<Units>,
    pub axes: Option<Axes>,
    pub swap_left_right: Option<bool>,
}

impl Conventions {
    /// `self` where said, else `fallback`.
    pub(super) fn or(&self, fallback: &Conventions) -> Conventions {
        Conventions {
            mapping: self.mapping.or(fallback.mapping),
            units: self.units.or(fallback.units),
            axes: self.axes.or(fallback.axes),
            swap_left_right: self.swap_left_right.or(fallback.swap_left_right),
        }
    }
}

/// One joint's value as sent.
#[derive(Debug, Clone, PartialEq)]
pub enum Coordinate {
    Point([f64; 3]),
    /// `null`: the tracker lost the joint (not an error).
    Lost,
    /// Not three finite numbers (why).
    Bad(String),
}

/// A parsed `skeleton` message, names still the tracker's.
#[derive(Debug, Clone, PartialEq)]
pub struct SkeletonMessage {
    pub device_t: Option<f64>,
    pub joints: Vec<(String, Coordinate)>,
    /// Confidences as sent (checked when the frame is built).
    pub confidence: Vec<(String, Value)>,
    pub conventions: Conventions,
    /// Parts of the line already refused (a bad `t`).
    pub issues: Vec<BadLine>,
}

/// A parsed line.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    Hello {
        tracker: Option<String>,
        conventions: Conventions,
    },
    Skeleton(SkeletonMessage),
}

/// Writes bare `NaN`/`Infinity`/`-Infinity` (Python's `json.dumps` default) as strings, so the
/// line parses and only the joints that carry them are refused.
pub(super) fn quote_non_finite(line: &str) -> std::borrow::Cow<'_, str> {
    if !line.contains("NaN") && !line.contains("Infinity") {
        return std::borrow::Cow::Borrowed(line);
    }
    let b = line.as_bytes();
    let mut out = String::with_capacity(line.len() + 8);
    let mut in_string = false;
    let mut i = 0;
    let mut start = 0;
    while i < b.len() {
        let c = b[i];
        if in_string {
            match c {
                b'\\' => i += 1,
                b'"' => in_string = false,
                _ => {}
            }
            i += 1;
            continue;
        }
        if c == b'"' {
            in_string = true;
            i += 1;
            continue;
        }
        let token = ["-Infinity", "Infinity", "NaN"]
            .into_iter()
            .find(|t| b[i..].starts_with(t.as_bytes()));
        if let Some(t) = token {
            // the tokens are ASCII: i and i + len are char boundaries
            out.push_str(&line[start..i]);
            out.push('"');
            out.push_str(t);
            out.push('"');
            i += t.len();
            start = i;
        } else {
            i += 1;
        }
    }
    out.push_str(&line[start.min(line.len())..]);
    std::borrow::Cow::Owned(out)
}

/// A short, printable excerpt of a line for the logs.
pub(super) fn excerpt(s: &str) -> String {
    let mut e: String = s.chars().take(80).flat_map(char::escape_debug).collect();
    if s.chars().count() > 80 {
        e.push('…');
    }
    e
}

pub(super) fn name_field<T>(
    obj: &Map<String, Value>,
    key: &str,
    parse: fn(&str) -> Option<T>,
    reason: BadReason,
    known: &str,
) -> Result<Option<T>, BadLine> {
    match obj.get(key) {
        None | Some(Value::Null) => Ok(None),
        Some(Value::String(s)) => parse(s).map(Some).ok_or_else(|| {
            BadLine::new(reason, format!("{key} {:?} unknown ({known})", excerpt(s)))
        }),
        Some(v) => Err(BadLine::new(
            BadReason::BadField,
            format!("{key} must be a string, not {}", type_name(v)),
        )),
    }
}

pub(super) fn type_name(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

pub(super) fn conventions(obj: &Map<String, Value>) -> Result<Conventions, BadLine> {
    let swap_left_right = match obj.get("swap_left_right") {
        None | Some(Value::Null) => None,
        Some(Value::Bool(b)) => Some(*b),
        Some(v) => {
            return Err(BadLine::new(
                BadReason::BadField,
                format!(
                    "swap_left_right must be true or false, not {}",
                    type_name(v)
                ),
            ))
        }
    };
    Ok(Conventions {
        mapping: name_field(
            obj,
            "mapping",
            Mapping::from_name,
            BadReason::UnknownMapping,
            "canonical, nite2, kinect_v2, azure_kinect, mediapipe",
        )?,
        units: name_field(
            obj,
            "units",
            Units::from_name,
            BadReason::UnknownUnits,
            "native, m, cm, mm",
        )?,
        axes: name_field(
            obj,
            "axes",
            Axes::from_name,
            BadReason::UnknownAxes,
            "native, camera, x_right_y_down, x_right_y_up",
        )?,
        swap_left_right,
    })
}

pub(super) fn coordinate(v: &Value) -> Coordinate {
    match v {
        Value::Null => Coordinate::Lost,
        Value::Array(a) if a.len() == 3 => {
            let mut p = [0.0; 3];
            for (k, c) in a.iter().enumerate() {
                match c.as_f64() {
                    Some(x) if x.is_finite() => p[k] = x,
                    _ => {
                        return Coordinate::Bad(format!(
                            "coordinate {k} is not a finite number ({})",
                            excerpt(&c.to_string())
                        ))
                    }
                }
            }
            Coordinate::Point(p)
        }
        Value::Array(a) => Coordinate::Bad(format!("{} coordinates, expected 3", a.len())),
        v => Coordinate::Bad(format!("expected [x, y, z], got {}", type_name(v))),
    }
}

/// Parses one line (without its newline). Never panics.
pub fn parse_line(line: &[u8]) -> Result<Message, BadLine> {
    let line = std::str::from_utf8(line)
        .map_err(|e| BadLine::new(BadReason::NotUtf8, format!("not UTF-8 ({e})")))?;
    let text = quote_non_finite(line);
    let value: Value = serde_json::from_str(&text).map_err(|e| {
        BadLine::new(
            BadReason::NotJson,
            format!("not JSON ({e}): {}", excerpt(line)),
        )
    })?;
    let Value::Object(obj) = value else {
        return Err(BadLine::new(
            BadReason::NotObject,
            format!("a line must be a JSON object, not {}", type_name(&value)),
        ));
    };
    let kind = match obj.get("type") {
        None => return Err(BadLine::new(BadReason::MissingType, "no \"type\"")),
        Some(Value::String(s)) => s.as_str(),
        Some(v) => {
            return Err(BadLine::new(
                BadReason::MissingType,
                format!("\"type\" must be a string, not {}", type_name(v)),
            ))
        }
    };
    match kind {
        "hello" => {
            match obj.get("version") {
                None => {}
                Some(v) => match v.as_u64() {
                    Some(n) if n <= WIRE_VERSION => {}
                    _ => {
                        return Err(BadLine::new(
                            BadReason::UnsupportedVersion,
                            format!(
                                "hello version {} unsupported: this daemon speaks version {WIRE_VERSION}",
                                excerpt(&v.to_string())
                            ),
                        ))
                    }
                },
            }
            let tracker = match obj.get("tracker") {
                None | Some(Value::Null) => None,
                Some(Value::String(s)) => Some(
                    s.chars()
                        .filter(|c| !c.is_control())
                        .take(MAX_TRACKER_NAME)
                        .collect::<String>(),
                ),
                Some(v) => {
                    return Err(BadLine::new(
                        BadReason::BadField,
                        format!("tracker must be a string, not {}", type_name(v)),
                    ))
                }
            };
            Ok(Message::Hello {
                tracker,
                conventions: conventions(&obj)?,
            })
        }
        "skeleton" => {
            let conventions = conventions(&obj)?;
            let joints = match obj.get("joints") {
                Some(Value::Object(j)) => j
                    .iter()
                    .map(|(name, v)| (name.clone(), coordinate(v)))
                    .collect(),
                None => return Err(BadLine::new(BadReason::BadField, "no \"joints\" object")),
                Some(v) => {
                    return Err(BadLine::new(
                        BadReason::BadField,
                        format!("joints must be an object, not {}", type_name(v)),
                    ))
                }
            };
            let mut issues = Vec::new();
            let device_t = match obj.get("t") {
                None | Some(Value::Null) => None,
                Some(v) => match v.as_f64() {
                    Some(t) if t.is_finite() => Some(t),
                    _ => {
                        issues.push(BadLine::new(
                            BadReason::BadTime,
                            format!(
                                "t is not a finite number ({}): the frame is kept without it",
                                excerpt(&v.to_string())
                            ),
                        ));
                        None
                    }
                },
            };
            let confidence = match obj.get("confidence") {
                None | Some(Value::Null) => Vec::new(),
                Some(Value::Object(c)) => c.iter().map(|(k, v)| (k.clone(), v.clone())).collect(),
                Some(v) => {
                    issues.push(BadLine::new(
                        BadReason::BadConfidence,
                        format!("confidence must be an object, not {}", type_name(v)),
                    ));
                    Vec::new()
                }
            };
            Ok(Message::Skeleton(SkeletonMessage {
                device_t,
                joints,
                confidence,
                conventions,
                issues,
            }))
        }
        other => Err(BadLine::new(
            BadReason::UnknownType,
            format!("unknown type {:?} (hello, skeleton)", excerpt(other)),
        )),
    }
}
