//! The fast path of the record parser: one line scanned straight into a [`Record`], with no
//! JSON tree, no key strings and no per-field formatting.
//!
//! It accepts only the common case: a `board`, `skeleton`, `accel` or `mark` record whose every
//! key is one its type knows, given once and without escapes, with values of the right shape
//! and range. Anything else (an unknown field or joint, a repeated key, an escape in a key or in
//! `type`, an unknown `type`, the header, any error) gives `None`, and the reader parses the line
//! again on the precise path (`reader.rs`, serde_json), which returns the same record or the
//! error naming file, line and key. So a line accepted here must be one the precise path accepts
//! with the same values and no unknown-field counts; the property tests in `reader.rs` compare
//! the two on generated lines.
//!
//! Numbers follow the JSON grammar exactly and are converted by `f64::from_str`, which rounds
//! correctly, as serde_json does with the `float_roundtrip` feature this crate enables: the same
//! text gives the same f64 on both paths. A number out of the f64 range fails here (serde_json
//! refuses it too, with the key path).

use sesc_types::{AccelSample, BoardSample, Joint, Mark, Record, SkeletonFrame, JOINT_COUNT};

/// The record on `line` (without its `\n`), or `None` to use the precise path. The line need
/// not be checked as UTF-8 first: only ASCII is taken outside strings, keys and `type` must equal
/// ASCII names, and a label is checked on its own.
pub(crate) fn fast_record(line: &[u8]) -> Option<Record> {
    let mut s = Scan { b: line, i: 0 };
    let fields = s.fields()?;
    s.ws();
    if s.i != s.b.len() {
        return None;
    }
    fields.into_record()
}

/// The record types the fast path knows.
#[derive(Clone, Copy, PartialEq)]
enum Type {
    Board,
    Skeleton,
    Accel,
    Mark,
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
    joints: Given<[Option<[f64; 3]>; JOINT_COUNT]>,
    confidence: Given<[Option<f64>; JOINT_COUNT]>,
    mps2: Given<[f64; 3]>,
    label: Given<String>,
}

impl Fields {
    /// The keys present other than `type`, as bits in the order of the fields above.
    fn present(&self) -> u16 {
        let bits = [
            self.t.is_some(),
            self.kg.is_some(),
            self.raw.is_some(),
            self.temp.is_some(),
            self.battery.is_some(),
            self.device_t.is_some(),
            self.joints.is_some(),
            self.confidence.is_some(),
            self.mps2.is_some(),
            self.label.is_some(),
        ];
        bits.iter()
            .enumerate()
            .fold(0, |acc, (i, &b)| acc | (u16::from(b) << i))
    }

    fn into_record(self) -> Option<Record> {
        const T: u16 = 1;
        const KG: u16 = 1 << 1;
        const RAW: u16 = 1 << 2;
        const TEMP: u16 = 1 << 3;
        const BATTERY: u16 = 1 << 4;
        const DEVICE_T: u16 = 1 << 5;
        const JOINTS: u16 = 1 << 6;
        const CONFIDENCE: u16 = 1 << 7;
        const MPS2: u16 = 1 << 8;
        const LABEL: u16 = 1 << 9;
        let ty = self.ty?;
        // A key another type has is an unknown field for this one: the precise path counts it.
        let known = match ty {
            Type::Board => T | KG | RAW | TEMP | BATTERY | DEVICE_T,
            Type::Skeleton => T | JOINTS | CONFIDENCE | DEVICE_T,
            Type::Accel => T | MPS2 | DEVICE_T,
            Type::Mark => T | LABEL,
        };
        if self.present() & !known != 0 {
            return None;
        }
        // Required fields must be given and not `null`; optional ones may be either.
        let t = self.t.flatten()?;
        Some(match ty {
            Type::Board => {
                let mut b = BoardSample::new(t, self.kg.flatten()?);
                b.raw = self.raw.flatten();
                b.temp = self.temp.flatten();
                b.battery = self.battery.flatten();
                b.device_t = self.device_t.flatten();
                Record::Board(b)
            }
            Type::Skeleton => {
                let mut s = SkeletonFrame::empty(t);
                s.joints = self.joints.flatten()?;
                if let Some(c) = self.confidence.flatten() {
                    s.confidence = c;
                }
                s.device_t = self.device_t.flatten();
                Record::Skeleton(s)
            }
            Type::Accel => Record::Accel(AccelSample {
                t,
                mps2: self.mps2.flatten()?,
                device_t: self.device_t.flatten(),
            }),
            Type::Mark => Record::Mark(Mark {
                t,
                label: self.label.flatten()?,
            }),
        })
    }
}

/// A cursor over one line's bytes. Every method returns `None` on anything it does not take.
struct Scan<'a> {
    b: &'a [u8],
    i: usize,
}

/// Fills `slot` from `read` unless the key was already given (then the precise path decides:
/// it keeps the last value).
fn once<T>(slot: &mut Given<T>, read: impl FnOnce() -> Option<Option<T>>) -> Option<()> {
    if slot.is_some() {
        return None;
    }
    *slot = Some(read()?);
    Some(())
}

impl<'a> Scan<'a> {
    fn peek(&self) -> Option<u8> {
        self.b.get(self.i).copied()
    }

    /// JSON whitespace.
    fn ws(&mut self) {
        while let Some(b' ' | b'\t' | b'\n' | b'\r') = self.peek() {
            self.i += 1;
        }
    }

    fn eat(&mut self, c: u8) -> Option<()> {
        self.ws();
        (self.peek() == Some(c)).then(|| self.i += 1)
    }

    /// The next thing is `c` (after whitespace): consume it and say so.
    fn next_is(&mut self, c: u8) -> bool {
        self.ws();
        let yes = self.peek() == Some(c);
        if yes {
            self.i += 1;
        }
        yes
    }

    /// A string without escapes (and without the control characters JSON forbids in strings),
    /// as bytes: keys and names are compared as bytes, a label is checked as UTF-8 on its own.
    fn plain_str(&mut self) -> Option<&'a [u8]> {
        self.eat(b'"')?;
        let start = self.i;
        loop {
            match self.peek()? {
                b'"' => break,
                b'\\' => return None,
                c if c < 0x20 => return None,
                _ => self.i += 1,
            }
        }
        let s = &self.b[start..self.i];
        self.i += 1;
        Some(s)
    }

    /// `null`, else `read`.
    fn nullable<T>(&mut self, read: impl FnOnce(&mut Self) -> Option<T>) -> Option<Option<T>> {
        self.ws();
        if self.b[self.i..].starts_with(b"null") {
            self.i += 4;
            return Some(None);
        }
        read(self).map(Some)
    }

    /// The text of one number as the JSON grammar has it:
    /// `-? (0 | [1-9][0-9]*) (. [0-9]+)? ([eE] [+-]? [0-9]+)?`; and whether it is a bare integer.
    fn number_text(&mut self) -> Option<(&'a str, bool)> {
        self.ws();
        let start = self.i;
        let digits = |s: &mut Self| {
            let from = s.i;
            while s.peek().is_some_and(|c| c.is_ascii_digit()) {
                s.i += 1;
            }
            s.i > from
        };
        if self.peek() == Some(b'-') {
            self.i += 1;
        }
        match self.peek()? {
            b'0' => self.i += 1,
            b'1'..=b'9' => {
                digits(self);
            }
            _ => return None,
        }
        let mut integer = true;
        if self.peek() == Some(b'.') {
            self.i += 1;
            integer = false;
            if !digits(self) {
                return None;
            }
        }
        if let Some(b'e' | b'E') = self.peek() {
            self.i += 1;
            integer = false;
            if let Some(b'+' | b'-') = self.peek() {
                self.i += 1;
            }
            if !digits(self) {
                return None;
            }
        }
        let bytes = &self.b[start..self.i];
        debug_assert!(bytes.is_ascii());
        // SAFETY: every byte taken above is an ASCII digit, sign, '.' or 'e'/'E', so the slice
        // is valid UTF-8. (The checked conversion cost 14 % of reading a recording.)
        let text = unsafe { std::str::from_utf8_unchecked(bytes) };
        Some((text, integer))
    }

    /// A finite number.
    fn number(&mut self) -> Option<f64> {
        let (text, _) = self.number_text()?;
        let v: f64 = text.parse().ok()?;
        v.is_finite().then_some(v)
    }

    /// An integer in 0..=65535 written as one (the precise path refuses `1.0` or `-0`).
    fn count_u16(&mut self) -> Option<u16> {
        let (text, integer) = self.number_text()?;
        if !integer || text.starts_with('-') {
            return None;
        }
        text.parse().ok()
    }

    /// `[v, v, ..., v]` of exactly N items.
    fn array<T: Copy + Default, const N: usize>(
        &mut self,
        item: impl Fn(&mut Self) -> Option<T>,
    ) -> Option<[T; N]> {
        self.eat(b'[')?;
        let mut out = [T::default(); N];
        for (i, slot) in out.iter_mut().enumerate() {
            if i > 0 {
                self.eat(b',')?;
            }
            *slot = item(self)?;
        }
        self.eat(b']')?;
        Some(out)
    }

    /// `{"joint": v, ...}`: known joint names only, each once.
    fn per_joint<T: Copy>(
        &mut self,
        item: impl Fn(&mut Self) -> Option<T>,
    ) -> Option<[Option<T>; JOINT_COUNT]> {
        self.eat(b'{')?;
        let mut out = [None; JOINT_COUNT];
        if self.next_is(b'}') {
            return Some(out);
        }
        loop {
            let name = self.plain_str()?;
            let joint = *Joint::ALL.iter().find(|j| j.name().as_bytes() == name)?;
            self.eat(b':')?;
            let slot = &mut out[joint.index()];
            if slot.is_some() {
                return None;
            }
            *slot = Some(item(self)?);
            if self.next_is(b'}') {
                return Some(out);
            }
            self.eat(b',')?;
        }
    }

    fn record_type(&mut self) -> Option<Type> {
        Some(match self.plain_str()? {
            b"board" => Type::Board,
            b"skeleton" => Type::Skeleton,
            b"accel" => Type::Accel,
            b"mark" => Type::Mark,
            _ => return None,
        })
    }

    /// The top-level object.
    fn fields(&mut self) -> Option<Fields> {
        let mut f = Fields::default();
        self.eat(b'{')?;
        if self.next_is(b'}') {
            return None;
        }
        loop {
            let key = self.plain_str()?;
            self.eat(b':')?;
            match key {
                b"type" => {
                    if f.ty.is_some() {
                        return None;
                    }
                    f.ty = Some(self.record_type()?);
                }
                b"t" => once(&mut f.t, || self.nullable(Self::number))?,
                b"kg" => once(&mut f.kg, || self.nullable(|s| s.array(Self::number)))?,
                b"raw" => once(&mut f.raw, || self.nullable(|s| s.array(Self::count_u16)))?,
                b"temp" => once(&mut f.temp, || self.nullable(Self::number))?,
                b"battery" => once(&mut f.battery, || self.nullable(Self::number))?,
                b"device_t" => once(&mut f.device_t, || self.nullable(Self::number))?,
                b"joints" => once(&mut f.joints, || {
                    self.nullable(|s| s.per_joint(|s| s.array(Self::number)))
                })?,
                b"confidence" => once(&mut f.confidence, || {
                    self.nullable(|s| {
                        s.per_joint(|s| s.number().filter(|c| (0.0..=1.0).contains(c)))
                    })
                })?,
                b"mps2" => once(&mut f.mps2, || self.nullable(|s| s.array(Self::number)))?,
                b"label" => once(&mut f.label, || {
                    self.nullable(|s| {
                        let text = std::str::from_utf8(s.plain_str()?).ok()?;
                        Some(text.to_string())
                    })
                })?,
                _ => return None,
            }
            if self.next_is(b'}') {
                return Some(f);
            }
            self.eat(b',')?;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_writers_records() {
        let b =
            fast_record(br#"{"type":"board","t":0.5,"kg":[1,2.5,-3e-2,4],"raw":[1,2,3,65535]}"#)
                .unwrap();
        let mut want = BoardSample::new(0.5, [1.0, 2.5, -0.03, 4.0]);
        want.raw = Some([1, 2, 3, 65535]);
        assert_eq!(b, Record::Board(want));
        let s = fast_record(
            br#" { "t" : 1 , "joints" : { "head" : [1,2,3] , "left_foot":[4,5,6]},"confidence":{"head":0.5},"type":"skeleton"} "#,
        )
        .unwrap();
        let Record::Skeleton(s) = s else { panic!() };
        assert_eq!(s.joint(Joint::Head), Some([1.0, 2.0, 3.0]));
        assert_eq!(s.joint(Joint::LeftFoot), Some([4.0, 5.0, 6.0]));
        assert_eq!(s.confidence[Joint::Head.index()], Some(0.5));
        assert_eq!(
            fast_record(br#"{"type":"mark","t":2,"label":"posture 1: arms"}"#),
            Some(Record::Mark(Mark {
                t: 2.0,
                label: "posture 1: arms".into()
            }))
        );
    }

    #[test]
    fn leaves_everything_unusual_to_the_precise_path() {
        for line in [
            r#"{"type":"board","t":1,"kg":[1,2,3,4],"extra":1}"#,
            r#"{"type":"board","t":1,"t":2,"kg":[1,2,3,4]}"#,
            r#"{"type":"board","type":"board","t":1,"kg":[1,2,3,4]}"#,
            r#"{"type":"board","t":1,"kg":[1,2,3]}"#,
            r#"{"type":"board","t":1,"kg":[1,2,3,4,5]}"#,
            r#"{"type":"board","t":1,"kg":null}"#,
            r#"{"type":"board","t":1,"kg":[1,2,3,4],"raw":[1,2,3,70000]}"#,
            r#"{"type":"board","t":1,"kg":[1,2,3,4],"raw":[1,2,3,4.0]}"#,
            r#"{"type":"board","t":1,"kg":[1,2,3,4],"joints":null}"#,
            r#"{"type":"board","t":1e999,"kg":[1,2,3,4]}"#,
            r#"{"type":"board","t":01,"kg":[1,2,3,4]}"#,
            r#"{"type":"board","t":1.,"kg":[1,2,3,4]}"#,
            r#"{"type":"board","t":+1,"kg":[1,2,3,4]}"#,
            r#"{"type":"board","t":NaN,"kg":[1,2,3,4]}"#,
            r#"{"type":"b\u006fard","t":1,"kg":[1,2,3,4]}"#,
            r#"{"type":"board","t":1,"kg":[1,2,3,4],}"#,
            r#"{"type":"skeleton","t":1,"joints":{"nose":[1,2,3]}}"#,
            r#"{"type":"skeleton","t":1,"joints":{"head":[1,2,3],"head":[1,2,3]}}"#,
            r#"{"type":"skeleton","t":1,"joints":{"head":[1,2,3]},"confidence":{"head":2}}"#,
            r#"{"type":"accel","t":1,"mps2":[1,2,3]} x"#,
            r#"{"type":"gyro","t":1}"#,
            r#"{"type":"header","format":"sesc-recording","version":1}"#,
            r#"[1,2]"#,
            r#"{}"#,
            r#"{"type":"mark","t":1}"#,
            r#"{"type":"mark","t":1,"label":"a\nb"}"#,
        ] {
            assert_eq!(fast_record(line.as_bytes()), None, "{line}");
        }
        // Not UTF-8: the precise path says so.
        assert_eq!(
            fast_record(b"{\"type\":\"mark\",\"t\":1,\"label\":\"\xff\"}"),
            None
        );
        assert_eq!(
            fast_record(b"{\"type\":\"skeleton\",\"t\":1,\"joints\":{\"h\xffad\":[1,2,3]}}"),
            None
        );
    }
}
