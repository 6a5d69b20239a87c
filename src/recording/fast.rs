//! The fast path of the record parser: one line deserialised by serde straight into a
//! [`Record`], with no JSON tree, no key strings and no per-field formatting.
//!
//! It accepts only the common case: a `board`, `skeleton`, `accel` or `mark` record whose every
//! key is one its type knows, given once, with values of the right shape and range. Anything
//! else (an error, an unknown field or joint, a duplicate key, an unknown `type`, the header)
//! gives `None`, and the reader parses the line again on the precise path (`reader.rs`), which
//! returns the same record or the error naming file, line and key. So a line accepted here must
//! be one the precise path accepts with the same values and no unknown-field counts; the tests
//! below and `tests/recording_reader.rs` compare the two.

use std::fmt;

use serde::de::{self, IgnoredAny, MapAccess, Visitor};
use serde::Deserialize;
use sesc_types::{AccelSample, BoardSample, Joint, Mark, Record, SkeletonFrame, JOINT_COUNT};

/// The record on `text` (one line without its `\n`), or `None` to use the precise path.
pub(crate) fn fast_record(text: &str) -> Option<Record> {
    let mut de = serde_json::Deserializer::from_str(text);
    let fields = Fields::deserialize(&mut de).ok()?;
    de.end().ok()?;
    fields.into_record()
}

/// The record types the fast path knows.
#[derive(Deserialize, Clone, Copy, PartialEq)]
#[serde(rename_all = "snake_case")]
enum Type {
    Board,
    Skeleton,
    Accel,
    Mark,
}

/// Every key any record type knows; another key fails the fast path.
#[derive(Deserialize, Clone, Copy)]
#[serde(field_identifier, rename_all = "snake_case")]
enum Key {
    Type,
    T,
    Kg,
    Raw,
    Temp,
    Battery,
    DeviceT,
    Joints,
    Confidence,
    Mps2,
    Label,
}

/// A field: `None` absent, `Some(None)` given as `null`, `Some(Some(v))` given.
type Given<T> = Option<Option<T>>;

/// The fields of one line, whatever its type: which keys it has is checked against the type
/// once the whole object is read (JSON does not fix the order of keys).
#[derive(Default)]
struct Fields {
    ty: Option<Type>,
    t: Given<f64>,
    kg: Given<[f64; 4]>,
    raw: Given<[u16; 4]>,
    temp: Given<f64>,
    battery: Given<f64>,
    device_t: Given<f64>,
    joints: Given<Joints>,
    confidence: Given<Confidence>,
    mps2: Given<[f64; 3]>,
    label: Given<String>,
    /// Any key given twice (the precise path keeps the last; it decides).
    duplicate: bool,
}

/// A required field: given and not `null`.
fn required<T>(v: Given<T>) -> Option<T> {
    v.flatten()
}

/// An optional field: absent and `null` both mean not given.
fn optional<T>(v: Given<T>) -> Option<T> {
    v.flatten()
}

impl Fields {
    fn into_record(self) -> Option<Record> {
        if self.duplicate {
            return None;
        }
        let t = required(self.t)?;
        match self.ty? {
            Type::Board => {
                if self.joints.is_some()
                    || self.confidence.is_some()
                    || self.mps2.is_some()
                    || self.label.is_some()
                {
                    return None;
                }
                let mut b = BoardSample::new(t, required(self.kg)?);
                b.raw = optional(self.raw);
                b.temp = optional(self.temp);
                b.battery = optional(self.battery);
                b.device_t = optional(self.device_t);
                Some(Record::Board(b))
            }
            Type::Skeleton => {
                if self.kg.is_some()
                    || self.raw.is_some()
                    || self.temp.is_some()
                    || self.battery.is_some()
                    || self.mps2.is_some()
                    || self.label.is_some()
                {
                    return None;
                }
                let mut s = SkeletonFrame::empty(t);
                s.joints = required(self.joints)?.0;
                if let Some(c) = optional(self.confidence) {
                    s.confidence = c.0;
                }
                s.device_t = optional(self.device_t);
                Some(Record::Skeleton(s))
            }
            Type::Accel => {
                if self.kg.is_some()
                    || self.raw.is_some()
                    || self.temp.is_some()
                    || self.battery.is_some()
                    || self.joints.is_some()
                    || self.confidence.is_some()
                    || self.label.is_some()
                {
                    return None;
                }
                Some(Record::Accel(AccelSample {
                    t,
                    mps2: required(self.mps2)?,
                    device_t: optional(self.device_t),
                }))
            }
            Type::Mark => {
                if self.kg.is_some()
                    || self.raw.is_some()
                    || self.temp.is_some()
                    || self.battery.is_some()
                    || self.device_t.is_some()
                    || self.joints.is_some()
                    || self.confidence.is_some()
                    || self.mps2.is_some()
                {
                    return None;
                }
                Some(Record::Mark(Mark {
                    t,
                    label: required(self.label)?,
                }))
            }
        }
    }
}

/// Reads the value of one key into its slot; a second value for the key is only noted.
fn slot<'de, A: MapAccess<'de>, T: Deserialize<'de>>(
    map: &mut A,
    slot: &mut Given<T>,
    duplicate: &mut bool,
) -> Result<(), A::Error> {
    if slot.is_some() {
        *duplicate = true;
        map.next_value::<IgnoredAny>()?;
    } else {
        *slot = Some(map.next_value()?);
    }
    Ok(())
}

impl<'de> Deserialize<'de> for Fields {
    fn deserialize<D: de::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_map(FieldsVisitor)
    }
}

struct FieldsVisitor;

impl<'de> Visitor<'de> for FieldsVisitor {
    type Value = Fields;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a record object")
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Fields, A::Error> {
        let mut f = Fields::default();
        let dup = &mut f.duplicate;
        while let Some(key) = map.next_key::<Key>()? {
            match key {
                Key::Type => {
                    if f.ty.is_some() {
                        *dup = true;
                        map.next_value::<IgnoredAny>()?;
                    } else {
                        f.ty = Some(map.next_value()?);
                    }
                }
                Key::T => slot(&mut map, &mut f.t, dup)?,
                Key::Kg => slot(&mut map, &mut f.kg, dup)?,
                Key::Raw => slot(&mut map, &mut f.raw, dup)?,
                Key::Temp => slot(&mut map, &mut f.temp, dup)?,
                Key::Battery => slot(&mut map, &mut f.battery, dup)?,
                Key::DeviceT => slot(&mut map, &mut f.device_t, dup)?,
                Key::Joints => slot(&mut map, &mut f.joints, dup)?,
                Key::Confidence => slot(&mut map, &mut f.confidence, dup)?,
                Key::Mps2 => slot(&mut map, &mut f.mps2, dup)?,
                Key::Label => slot(&mut map, &mut f.label, dup)?,
            }
        }
        Ok(f)
    }
}

/// `joints`: known names only, each once, each an array of 3 numbers.
struct Joints([Option<[f64; 3]>; JOINT_COUNT]);

/// `confidence`: known names only, each once, each a number in [0, 1].
struct Confidence([Option<f64>; JOINT_COUNT]);

/// Fills a per-joint array from a JSON object; fails on an unknown name or a repeated one.
struct PerJoint<T>(std::marker::PhantomData<T>);

impl<'de, T: Deserialize<'de> + Copy> Visitor<'de> for PerJoint<T> {
    type Value = [Option<T>; JOINT_COUNT];

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("an object of joints")
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
        let mut out = [None; JOINT_COUNT];
        while let Some(joint) = map.next_key::<Joint>()? {
            let slot = &mut out[joint.index()];
            if slot.is_some() {
                return Err(de::Error::custom("a joint given twice"));
            }
            *slot = Some(map.next_value()?);
        }
        Ok(out)
    }
}

impl<'de> Deserialize<'de> for Joints {
    fn deserialize<D: de::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_map(PerJoint::<[f64; 3]>(std::marker::PhantomData))
            .map(Joints)
    }
}

impl<'de> Deserialize<'de> for Confidence {
    fn deserialize<D: de::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let c = d.deserialize_map(PerJoint::<f64>(std::marker::PhantomData))?;
        if c.iter().flatten().all(|v| (0.0..=1.0).contains(v)) {
            Ok(Confidence(c))
        } else {
            Err(de::Error::custom("a confidence outside [0, 1]"))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_writers_records() {
        let b = fast_record(r#"{"type":"board","t":0.5,"kg":[1,2.5,-3e-2,4],"raw":[1,2,3,65535]}"#)
            .unwrap();
        let mut want = BoardSample::new(0.5, [1.0, 2.5, -0.03, 4.0]);
        want.raw = Some([1, 2, 3, 65535]);
        assert_eq!(b, Record::Board(want));
        let s = fast_record(
            r#"{"t":1,"joints":{"head":[1,2,3],"left_foot":[4,5,6]},"confidence":{"head":0.5},"type":"skeleton"}"#,
        )
        .unwrap();
        let Record::Skeleton(s) = s else { panic!() };
        assert_eq!(s.joint(Joint::Head), Some([1.0, 2.0, 3.0]));
        assert_eq!(s.joint(Joint::LeftFoot), Some([4.0, 5.0, 6.0]));
        assert_eq!(s.confidence[Joint::Head.index()], Some(0.5));
        assert_eq!(
            fast_record(r#"{"type":"mark","t":2,"label":"a \"b\""}"#),
            Some(Record::Mark(Mark {
                t: 2.0,
                label: "a \"b\"".into()
            }))
        );
    }

    #[test]
    fn leaves_everything_unusual_to_the_precise_path() {
        for line in [
            r#"{"type":"board","t":1,"kg":[1,2,3,4],"extra":1}"#,
            r#"{"type":"board","t":1,"t":2,"kg":[1,2,3,4]}"#,
            r#"{"type":"board","t":1,"kg":[1,2,3]}"#,
            r#"{"type":"board","t":1,"kg":null}"#,
            r#"{"type":"board","t":1,"kg":[1,2,3,4],"raw":[1,2,3,70000]}"#,
            r#"{"type":"board","t":1,"kg":[1,2,3,4],"joints":null}"#,
            r#"{"type":"board","t":1e999,"kg":[1,2,3,4]}"#,
            r#"{"type":"skeleton","t":1,"joints":{"nose":[1,2,3]}}"#,
            r#"{"type":"skeleton","t":1,"joints":{"head":[1,2,3],"head":[1,2,3]}}"#,
            r#"{"type":"skeleton","t":1,"joints":{"head":[1,2,3]},"confidence":{"head":2}}"#,
            r#"{"type":"accel","t":1,"mps2":[1,2,3]} x"#,
            r#"{"type":"gyro","t":1}"#,
            r#"{"type":"header","format":"sesc-recording","version":1}"#,
            r#"[1,2]"#,
            r#"{"type":"mark","t":1}"#,
        ] {
            assert_eq!(fast_record(line), None, "{line}");
        }
    }
}
