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

use std::sync::LazyLock;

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
    /// `joints` and `confidence` were given (`Some(())`) or `null`: their values are in `frame`.
    joints: Given<()>,
    confidence: Given<()>,
    /// The skeleton the joints and confidences are read into where they lie: boxed from the
    /// start, so the ~1 kB frame is never moved.
    frame: Option<Box<SkeletonFrame>>,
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
                self.joints.flatten()?;
                // Given joints made the frame; a `null` confidence left its values `None`.
                let mut s = self.frame?;
                s.t = t;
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

/// A JSON number as its digits: `±mantissa × 10^exponent`, the mantissa exact unless `many`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Decimal {
    negative: bool,
    mantissa: u64,
    exponent: i64,
    /// More than 19 significant digits: `mantissa` holds the first ones only.
    many: bool,
    /// Written without a fraction or an exponent.
    integer: bool,
}

impl Decimal {
    /// The correctly rounded (to nearest, ties to even) f64, when it can be had exactly without
    /// the general algorithm; `None` leaves the number to `f64::from_str`, which rounds the same
    /// way. Two exact cases, which cover the recordings' numbers:
    /// - the mantissa below 2^53 and |exponent| ≤ 22: both are exact f64s, and one IEEE
    ///   multiplication or division rounds their exact product or quotient correctly (Clinger);
    /// - a negative exponent down to −22 (the writer's 16–17 significant digits): the quotient
    ///   `mantissa / 10^k` is computed in integers to 54–55 bits with its remainder, and rounded.
    #[inline(always)]
    fn exact(self) -> Option<f64> {
        const POW10: [f64; 23] = [
            1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
            1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
        ];
        if self.many || !(-22..=22).contains(&self.exponent) {
            return None;
        }
        let magnitude = if self.mantissa == 0 {
            0.0
        } else if self.mantissa <= 1 << 53 {
            let m = self.mantissa as f64;
            let p = POW10[self.exponent.unsigned_abs() as usize];
            if self.exponent < 0 {
                m / p
            } else {
                m * p
            }
        } else if self.exponent < 0 {
            let k = self.exponent.unsigned_abs() as u32;
            // The exact division only where the 128-bit reciprocal cannot decide.
            divide_by_reciprocal(self.mantissa, k)
                .unwrap_or_else(|| divide_by_power_of_ten(self.mantissa, k))
        } else {
            return None;
        };
        Some(if self.negative { -magnitude } else { magnitude })
    }
}

/// 10^k for k in 0..=22, exactly (computing the power per number cost a third of its conversion).
const POW10_U128: [u128; 23] = {
    let mut table = [1u128; 23];
    let mut k = 1;
    while k < 23 {
        table[k] = table[k - 1] * 10;
        k += 1;
    }
    table
};

/// 5^-k for k in 0..=22 as a 128-bit fraction with its top bit set, truncated, and the power
/// of two it is scaled by: `(floor(2^(127 + c) / 5^k), c)`, c the bit length of 5^k (so the
/// quotient lies in [2^127, 2^128)). Built by bitwise long division at compile time.
const RECIPROCALS_OF_5: [(u128, u32); 23] = {
    let mut table = [(0u128, 0u32); 23];
    let mut k = 1;
    while k < 23 {
        let d = 5u128.pow(k as u32);
        let c = 128 - d.leading_zeros();
        // The numerator 2^(127 + c), one bit at a time from the top; the remainder stays below
        // 2d < 2^54 and the quotient below 2^128.
        let mut remainder = 0u128;
        let mut quotient = 0u128;
        let mut bit = 127 + c as i32;
        while bit >= 0 {
            remainder = remainder * 2 + if bit == 127 + c as i32 { 1 } else { 0 };
            quotient = quotient.wrapping_shl(1);
            if remainder >= d {
                remainder -= d;
                quotient |= 1;
            }
            bit -= 1;
        }
        table[k] = (quotient, c);
        k += 1;
    }
    table
};

/// `m / 10^k` correctly rounded, for m ≥ 1 and 1 ≤ k ≤ 22, by one multiplication with the
/// truncated reciprocal of 5^k (the method of Eisel and Lemire, for these exponents only): `None`
/// where the product cannot decide the rounding, which [`divide_by_power_of_ten`] then settles:
/// some of the quotients that are dyadic (5^k divides m, so one mantissa in 5^k: common for
/// k ≤ 3, which the writer's 17-digit numbers above 2^53 do not have) and otherwise about 2^-73
/// of inputs.
///
/// Why it is exact: with w = m·2^l (top bit set) and T the table's reciprocal, the true product
/// E = w·2^(127+c)/5^k exceeds Z = w·T by less than w < 2^64, and by more than 0. Unless Z's
/// bits from 2^64 to just below its rounding bit are all ones, E and Z agree on every bit from
/// the rounding bit up, and E's bits below it are not all zero (E > Z), so E is never a tie:
/// a rounding bit of 1 rounds up, 0 down. An exact tie (5^k divides m) makes Z's bits there all
/// ones, so it is always left to the division.
#[inline(always)]
fn divide_by_reciprocal(m: u64, k: u32) -> Option<f64> {
    debug_assert!(m >= 1 && (1..=22).contains(&k));
    let (reciprocal, c) = RECIPROCALS_OF_5[k as usize];
    let l = m.leading_zeros();
    let w = u128::from(m << l);
    // Z = w · reciprocal, 192 bits: `upper` its top 64, `middle` the next 64 (the lowest 64
    // are within the error and not needed).
    let high = w * (reciprocal >> 64);
    let low = w * (reciprocal & u128::from(u64::MAX));
    let middle_sum = (high & u128::from(u64::MAX)) + (low >> 64);
    let upper = ((high >> 64) + (middle_sum >> 64)) as u64;
    let middle = middle_sum as u64;
    // Z ≥ 2^190: its top bit is bit 191 or 190, and 54 bits from it (the 53 of the f64 and
    // the rounding bit) end `below` bits into `upper`.
    let top_zero = upper.leading_zeros();
    let below = 10 - top_zero;
    let below_mask = (1u64 << below) - 1;
    if middle == u64::MAX && upper & below_mask == below_mask {
        return None;
    }
    let with_rounding_bit = upper >> below;
    let mantissa = (with_rounding_bit >> 1) + (with_rounding_bit & 1); // at most 2^53: exact
                                                                       // m / 10^k = E · 2^-(127 + c + k + l), and E ≈ mantissa · 2^(top - 52), top = 191 − top_zero.
    let exponent = 191 - top_zero as i32 - 52 - (127 + c as i32 + k as i32 + l as i32);
    Some(mantissa as f64 * f64::from_bits(((1023 + exponent) as u64) << 52))
}

/// `m / 10^k` correctly rounded, for m ≥ 1 and 1 ≤ k ≤ 22 (the result is a normal f64).
fn divide_by_power_of_ten(m: u64, k: u32) -> f64 {
    debug_assert!(m >= 1 && (1..=22).contains(&k));
    let d: u128 = POW10_U128[k as usize];
    let m_bits = 64 - m.leading_zeros() as i32;
    let d_bits = 128 - d.leading_zeros() as i32;
    // q = floor(m · 2^s / d) then has 54 or 55 bits: 53 for the f64, a rounding bit, and
    // perhaps one more; m · 2^s < 2^(54 + d_bits) ≤ 2^128.
    let s = 54 + d_bits - m_bits;
    let (num, den) = if s >= 0 {
        (u128::from(m) << s, d)
    } else {
        (u128::from(m), d << -s)
    };
    let q = num / den;
    let exact = num % den == 0;
    let q_bits = 128 - q.leading_zeros() as i32;
    let extra = q_bits - 53; // 1 or 2
    debug_assert!(
        extra == 1 || extra == 2,
        "{m} / 10^{k}: q has {q_bits} bits"
    );
    let mut mantissa = (q >> extra) as u64;
    let round = (q >> (extra - 1)) & 1 == 1;
    let sticky = !exact || q & ((1 << (extra - 1)) - 1) != 0;
    if round && (sticky || mantissa & 1 == 1) {
        mantissa += 1; // at most 2^53: still exact
    }
    // m / 10^k = q · 2^-s (+ the remainder), and q ≈ mantissa · 2^extra.
    let two_to = f64::from_bits(((1023 + extra - s) as u64) << 52);
    mantissa as f64 * two_to
}

/// Decimal digits from `b[i]` on, accumulated into `mantissa` (wrapping: past 19 significant
/// digits the caller does not use it); the index after them. Eight digits at a time while eight
/// follow (the writer's numbers have up to 17), then one at a time: `m · 10^8 + eight` wraps to
/// the same u64 as eight steps of `m · 10 + d`.
#[inline(always)]
fn digits(b: &[u8], mut i: usize, mantissa: &mut u64) -> usize {
    let mut m = *mantissa;
    while let Some(eight) = b.get(i..i + 8).and_then(eight_digits) {
        m = m.wrapping_mul(100_000_000).wrapping_add(eight);
        i += 8;
    }
    while let Some(d) = b.get(i).map(|c| c.wrapping_sub(b'0')).filter(|&d| d <= 9) {
        m = m.wrapping_mul(10).wrapping_add(u64::from(d));
        i += 1;
    }
    *mantissa = m;
    i
}

/// The value of eight ASCII digits, the first the most significant; `None` unless all eight
/// are digits. Branch-free on the eight bytes as one little-endian u64 (the first digit in
/// the lowest byte).
#[inline(always)]
fn eight_digits(bytes: &[u8]) -> Option<u64> {
    let v = u64::from_le_bytes(bytes.try_into().ok()?);
    // Every byte in 0x30..=0x39: its high nibble is 3, and adding 6 does not carry into it.
    let all_digits = (v & 0xF0F0_F0F0_F0F0_F0F0)
        | (v.wrapping_add(0x0606_0606_0606_0606) & 0xF0F0_F0F0_F0F0_F0F0) >> 4;
    if all_digits != 0x3333_3333_3333_3333 {
        return None;
    }
    let d = v - 0x3030_3030_3030_3030;
    // Pairs, then fours, then the eight: each step joins neighbours (the lower byte is the
    // more significant digit) into one value in the lower half of a twice-as-wide lane.
    let pairs = (d.wrapping_mul(10) + (d >> 8)) & 0x00FF_00FF_00FF_00FF;
    let fours = (pairs.wrapping_mul(100) + (pairs >> 16)) & 0x0000_FFFF_0000_FFFF;
    Some((fours.wrapping_mul(10_000) + (fours >> 32)) & 0xFFFF_FFFF)
}

/// `-? (0 | [1-9][0-9]*) (. [0-9]+)?` at `b[i..]`: its digits (`many` past 19 significant
/// ones) and the index after it; `None` for anything else. An exponent after it is the caller's
/// ([`Scan::number`] leaves such a number to [`Scan::number_text`], which reads it on from here).
#[inline(always)]
fn significand(b: &[u8], mut i: usize) -> Option<(Decimal, usize)> {
    let negative = *b.get(i)? == b'-';
    i += usize::from(negative);
    let first = *b.get(i)?;
    let mut mantissa = 0u64;
    let int_start = i;
    let zero = first == b'0';
    if zero {
        i += 1;
    } else if first.wrapping_sub(b'1') < 9 {
        i = digits(b, i, &mut mantissa);
    } else {
        return None;
    }
    // Digits from the first that is not zero: more than 19 do not fit the mantissa.
    let mut significant = if zero { 0 } else { i - int_start };
    let mut exponent: i64 = 0;
    let integer = b.get(i) != Some(&b'.');
    if !integer {
        i += 1;
        let fraction_start = i;
        if zero {
            while b.get(i) == Some(&b'0') {
                i += 1;
            }
        }
        let significant_start = i;
        i = digits(b, i, &mut mantissa);
        if i == fraction_start {
            return None;
        }
        significant += i - significant_start;
        exponent = -((i - fraction_start) as i64);
    }
    let d = Decimal {
        negative,
        mantissa,
        exponent,
        many: significant > 19,
        integer,
    };
    Some((d, i))
}

/// Each joint of `Joint::ALL` as a key after its opening quote: the name and the closing quote
/// as the low bytes of a little-endian u128, the mask of those bytes, and the name's length.
/// Every name is at most 15 bytes (`JOINT_KEYS_FIT` checks), so name and quote fit 16.
static JOINT_KEYS: LazyLock<[(u128, u128, usize); JOINT_COUNT]> = LazyLock::new(|| {
    std::array::from_fn(|k| {
        let name = Joint::ALL[k].name().as_bytes();
        let mut bytes = [0u8; 16];
        bytes[..name.len()].copy_from_slice(name);
        bytes[name.len()] = b'"';
        let mask = u128::MAX >> (8 * (15 - name.len()));
        (u128::from_le_bytes(bytes), mask, name.len())
    })
});

/// A frame with no joints, on the heap (its `t` is set once the line is read).
fn empty_frame() -> Box<SkeletonFrame> {
    Box::new(SkeletonFrame::empty(0.0))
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

    #[inline(always)]
    fn eat(&mut self, c: u8) -> Option<()> {
        // The writer puts no whitespace between tokens: the byte itself is tried first.
        if self.peek() == Some(c) {
            self.i += 1;
            return Some(());
        }
        self.ws();
        (self.peek() == Some(c)).then(|| self.i += 1)
    }

    /// The next thing is `c` (after whitespace): consume it and say so.
    #[inline(always)]
    fn next_is(&mut self, c: u8) -> bool {
        if self.peek() == Some(c) {
            self.i += 1;
            return true;
        }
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
    /// `-? (0 | [1-9][0-9]*) (. [0-9]+)? ([eE] [+-]? [0-9]+)?`, and its value as decimal digits.
    fn number_text(&mut self) -> Option<(&'a str, Decimal)> {
        self.ws();
        let b = self.b;
        let start = self.i;
        let (mut d, mut i) = significand(b, start)?;
        if let Some(b'e' | b'E') = b.get(i) {
            i += 1;
            d.integer = false;
            let negative_exponent = b.get(i) == Some(&b'-');
            if let Some(b'+' | b'-') = b.get(i) {
                i += 1;
            }
            let exponent_start = i;
            let mut e: i64 = 0;
            while let Some(digit) = b.get(i).map(|c| c.wrapping_sub(b'0')).filter(|&d| d <= 9) {
                // Saturated far beyond any f64 exponent; the digits are still taken.
                e = (e * 10 + i64::from(digit)).min(1 << 40);
                i += 1;
            }
            if i == exponent_start {
                return None;
            }
            d.exponent += if negative_exponent { -e } else { e };
        }
        self.i = i;
        let bytes = &b[start..i];
        debug_assert!(bytes.is_ascii());
        // SAFETY: every byte taken above is an ASCII digit, sign, '.' or 'e'/'E', so the slice
        // is valid UTF-8. (The checked conversion cost 14 % of reading a recording.)
        let text = unsafe { std::str::from_utf8_unchecked(bytes) };
        Some((text, d))
    }

    /// A finite number. The common shape (no exponent, at most 19 significant digits, an
    /// exact conversion) is taken in one pass without its text; anything else goes through
    /// [`number_text`](Self::number_text) from the same place.
    #[inline(always)]
    fn number(&mut self) -> Option<f64> {
        self.ws();
        if let Some((d, end)) = significand(self.b, self.i) {
            // `exact` refuses more than 19 digits; an exponent is the general scan's.
            if let Some(v) = d
                .exact()
                .filter(|_| !matches!(self.b.get(end), Some(b'e' | b'E')))
            {
                self.i = end;
                return Some(v);
            }
        }
        self.number_general()
    }

    /// A finite number, any shape the JSON grammar allows.
    #[inline(never)]
    fn number_general(&mut self) -> Option<f64> {
        let (text, d) = self.number_text()?;
        let v = match d.exact() {
            Some(v) => v,
            None => text.parse().ok()?,
        };
        v.is_finite().then_some(v)
    }

    /// An integer in 0..=65535 written as one (the precise path refuses `1.0` or `-0`).
    fn count_u16(&mut self) -> Option<u16> {
        let (text, d) = self.number_text()?;
        if !d.integer || d.negative {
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

    /// `{"joint": v, ...}` into `out` (all `None` before): known joint names only, each once.
    fn per_joint<T: Copy>(
        &mut self,
        out: &mut [Option<T>; JOINT_COUNT],
        item: impl Fn(&mut Self) -> Option<T>,
    ) -> Option<()> {
        self.eat(b'{')?;
        if self.next_is(b'}') {
            return Some(());
        }
        // The writer gives the joints in `Joint::ALL`'s order: the next one is tried first.
        let mut expected = 0;
        loop {
            let joint = self.joint_key(expected)?;
            expected = joint.index() + 1;
            self.eat(b':')?;
            let slot = &mut out[joint.index()];
            if slot.is_some() {
                return None;
            }
            *slot = Some(item(self)?);
            if self.next_is(b'}') {
                return Some(());
            }
            self.eat(b',')?;
        }
    }

    /// A joint's name as a key (the string only, without its `:`): the joints from `expected` on
    /// are tried first, then the others. A string that is not exactly a joint's name (an
    /// unknown joint, an escape) gives `None`, as the precise path must then read the line.
    #[inline(always)]
    fn joint_key(&mut self, expected: usize) -> Option<Joint> {
        self.ws();
        let rest = self.b.get(self.i..)?;
        if rest.first() != Some(&b'"') {
            return None;
        }
        // Sixteen bytes after the quote as one word (a line has them but at its very end):
        // each name is tried with one masked compare instead of a `memcmp` call.
        if let Some(word) = rest.get(1..17).and_then(|w| <[u8; 16]>::try_from(w).ok()) {
            let word = u128::from_le_bytes(word);
            let keys = &*JOINT_KEYS;
            let is = |k: usize| word & keys[k].1 == keys[k].0;
            // At most one name matches (the quote fixes the length), so the order of the
            // others does not matter.
            let k = if expected < JOINT_COUNT && is(expected) {
                expected
            } else {
                (0..JOINT_COUNT).find(|&k| is(k))?
            };
            self.i += keys[k].2 + 2;
            return Some(Joint::ALL[k]);
        }
        let is = |j: Joint| {
            let name = j.name().as_bytes();
            rest.get(1..name.len() + 2)
                .is_some_and(|r| r[name.len()] == b'"' && &r[..name.len()] == name)
        };
        for n in 0..JOINT_COUNT {
            let j = Joint::ALL[(expected + n) % JOINT_COUNT];
            if is(j) {
                self.i += j.name().len() + 2;
                return Some(j);
            }
        }
        None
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
                    self.nullable(|s| {
                        let frame = f.frame.get_or_insert_with(empty_frame);
                        s.per_joint(&mut frame.joints, |s| s.array(Self::number))
                    })
                })?,
                b"confidence" => once(&mut f.confidence, || {
                    self.nullable(|s| {
                        let frame = f.frame.get_or_insert_with(empty_frame);
                        s.per_joint(&mut frame.confidence, |s| {
                            s.number().filter(|c| (0.0..=1.0).contains(c))
                        })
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

    /// The word compare of joint keys takes exactly the strings that are a joint's name, long
    /// line or short (the short ones take the byte compare), whichever joint is expected.
    #[test]
    fn joint_keys_match_exactly_the_names() {
        assert!(
            Joint::ALL.iter().all(|j| j.name().len() <= 15),
            "JOINT_KEYS_FIT"
        );
        let mut keys: Vec<String> = Vec::new();
        for j in Joint::ALL {
            let name = j.name();
            keys.push(name.to_string());
            keys.push(name[..name.len() - 1].to_string());
            keys.push(format!("{name}x"));
            keys.push(format!("x{name}"));
            keys.push(name.to_uppercase());
            keys.push(format!("{name}\\"));
        }
        keys.push(String::new());
        keys.push("right_shoulder_x".into());
        for key in &keys {
            for tail in ["", ":1", ":[0.125,-2.5,3.0],\"neck\":[1,2,3]}}"] {
                let line = format!("\"{key}\"{tail}");
                let want = Joint::ALL.into_iter().find(|j| j.name() == key);
                for expected in 0..=JOINT_COUNT {
                    let mut s = Scan {
                        b: line.as_bytes(),
                        i: 0,
                    };
                    assert_eq!(s.joint_key(expected), want, "{line:?} from {expected}");
                    if want.is_some() {
                        assert_eq!(s.i, key.len() + 2, "{line:?}");
                    }
                }
            }
        }
    }

    /// The scanner's own conversion against `f64::from_str` (correctly rounded, as serde_json's
    /// `float_roundtrip`) bit for bit: the writer's shortest round-trip numbers, other digit
    /// counts and exponents, and exact ties between two f64s (rounded to even).
    #[test]
    fn numbers_convert_exactly_as_from_str() {
        let mut state = 0x5eed_u64;
        let mut next = || {
            state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^ (z >> 31)
        };
        let mut texts = Vec::new();
        for _ in 0..100_000 {
            let r = next();
            // Values like a recording's: metres, kilograms, seconds, m/s².
            let scale = [1e-4, 1e-2, 1.0, 3.0, 80.0, 600.0, 1e5][(r % 7) as usize];
            let v = ((next() >> 11) as f64 / (1u64 << 53) as f64 - 0.3) * scale;
            texts.push(format!("{v}"));
            texts.push(format!("{v:e}"));
            let digits = 1 + next() % 19;
            let mantissa = next() % 10u64.pow(digits as u32);
            let exponent = (next() % 51) as i32 - 25;
            texts.push(format!("{mantissa}e{exponent}"));
            let point = (next() % (digits + 1)) as usize;
            let m = format!("{mantissa:0width$}", width = digits as usize);
            let (int, frac) = m.split_at(point);
            let int = if int.is_empty() {
                "0"
            } else {
                int.trim_start_matches('0')
            };
            let int = if int.is_empty() { "0" } else { int };
            if !frac.is_empty() {
                texts.push(format!("-{int}.{frac}"));
            }
            // n odd in (2^53, 2^54) lies exactly halfway between two f64s; n / 2^p too.
            let n = ((1u64 << 53) + (next() % (1 << 53))) | 1;
            let p = (next() % 4) as u32;
            let k = (next() % 3) as u32;
            if let Some(m) = n
                .checked_mul(5u64.pow(p))
                .and_then(|m| m.checked_mul(10u64.pow(k)))
            {
                texts.push(format!("{m}e-{}", p + k));
            }
        }
        // More than 19 digits, some of which wrap a u64 to small values (2^64, 2^65).
        for text in [
            "18446744073709551616",
            "36893488147419103232.5",
            "0.18446744073709551616",
            "1844674407370955161.6e-3",
            "10000000000000000000000",
            "0.0000000000000000000000000012",
        ] {
            texts.push(text.to_string());
        }
        let mut exact = 0;
        for text in &texts {
            let mut s = Scan {
                b: text.as_bytes(),
                i: 0,
            };
            let got = s.number();
            assert_eq!(s.i, text.len(), "{text}");
            let want: f64 = text.parse().unwrap();
            assert_eq!(
                got.map(f64::to_bits),
                Some(want.to_bits()),
                "{text}: {got:?}, from_str {want:?}"
            );
            let mut s = Scan {
                b: text.as_bytes(),
                i: 0,
            };
            exact += usize::from(s.number_text().unwrap().1.exact().is_some());
        }
        assert!(
            exact * 10 > texts.len() * 7,
            "only {exact} of {} converted without from_str",
            texts.len()
        );
    }

    /// The reciprocal's product gives the exact division's f64 whenever it decides, for every
    /// exponent the division takes, on random mantissas above 2^53 (the writer's 17 digits and
    /// up to 2^64), on exact multiples of 5^k (the ties and the exact quotients) and next to
    /// them; and it decides on all but a few of the random ones.
    #[test]
    fn the_reciprocal_divides_as_the_exact_division() {
        let mut state = 0x2e15_u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let (mut undecided, mut random) = (0usize, 0usize);
        for k in 1..=22u32 {
            let five = 5u64.pow(k);
            for n in 0..40_000 {
                let m = match n % 4 {
                    // anywhere above 2^53
                    0 => (1 << 53) + next() % (u64::MAX - (1 << 53)),
                    // 17 digits, as the writer's
                    1 => 10_000_000_000_000_000 + next() % 90_000_000_000_000_000,
                    // a multiple of 5^k: the quotient m / 10^k is dyadic, some of them ties
                    _ => {
                        let q = ((1 << 53) / five + 1)
                            + next() % (u64::MAX / five - (1 << 53) / five - 1);
                        q * five + if n % 4 == 3 { 1 } else { 0 }
                    }
                };
                let want = divide_by_power_of_ten(m, k);
                let text: f64 = format!("{m}e-{k}").parse().unwrap();
                assert_eq!(want.to_bits(), text.to_bits(), "{m} / 10^{k}: the division");
                let got = divide_by_reciprocal(m, k);
                if let Some(got) = got {
                    assert_eq!(got.to_bits(), want.to_bits(), "{m} / 10^{k}");
                }
                // Random and not a multiple of 5^k: the product decides (but for ~2^-73).
                if n % 4 < 2 && m % five != 0 {
                    random += 1;
                    undecided += usize::from(got.is_none());
                }
            }
        }
        assert!(random > 400_000 * 7 / 10, "{random}");
        assert_eq!(undecided, 0, "undecided of {random} random mantissas");
    }

    /// Eight digits at a time give the same index and the same (wrapping) mantissa as one at a
    /// time, whatever follows them and however many there are.
    #[test]
    fn digits_eight_at_a_time_equal_one_at_a_time() {
        let one_at_a_time = |b: &[u8], mut i: usize| {
            let mut m = 0u64;
            while let Some(&c) = b.get(i).filter(|c| c.is_ascii_digit()) {
                m = m.wrapping_mul(10).wrapping_add(u64::from(c - b'0'));
                i += 1;
            }
            (i, m)
        };
        let mut state = 0x0d19_u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        // digits, and bytes next to '0' and '9' that are not digits
        let alphabet = b"0123456789/:.e-, ]\x00\xff";
        for _ in 0..50_000 {
            let len = (next() % 40) as usize;
            let text: Vec<u8> = (0..len)
                .map(|j| {
                    if j < (next() % 30) as usize {
                        b'0' + (next() % 10) as u8
                    } else {
                        alphabet[(next() % alphabet.len() as u64) as usize]
                    }
                })
                .collect();
            let start = (next() % (len as u64 + 1)) as usize;
            let mut m = 0u64;
            let end = digits(&text, start, &mut m);
            assert_eq!(
                (end, m),
                one_at_a_time(&text, start),
                "{text:?} from {start}"
            );
        }
        assert_eq!(eight_digits(b"12345678"), Some(12_345_678));
        assert_eq!(eight_digits(b"99999999"), Some(99_999_999));
        assert_eq!(eight_digits(b"00000000"), Some(0));
        for bad in [
            b"1234567/",
            b"1234567:",
            b"/2345678",
            b":2345678",
            b"1234 678",
        ] {
            assert_eq!(eight_digits(bad), None, "{bad:?}");
        }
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
