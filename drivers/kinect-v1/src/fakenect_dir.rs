//! Reading a fakenect recording directory without the fake library: `INDEX.txt` and the files it
//! names (docs/spec/kinect-v1.md §2.4), for offline tools (`sesc track`) that must see every
//! frame, in order, as fast as they can. The live path plays the same directories through
//! libfreenect's fake library instead ([`crate::Kinect`]), which paces and may drop frames.

use std::fmt;
use std::fs;
use std::io;
use std::path::{Path, PathBuf};

use crate::accel::{counts_to_mps2, AxisMap};
use crate::depth::{FRAME_BYTES, PIXELS};

/// One record named by `INDEX.txt`.
#[derive(Debug, Clone, PartialEq)]
pub enum FakenectRecord {
    /// An 11-bit depth frame (640×480 raw values, 2047 = no value).
    Depth {
        /// The recorder's wall-clock time from the file name (s).
        time_s: f64,
        /// The device's frame timestamp from the file name.
        timestamp: u32,
        raw: Vec<u16>,
    },
    /// An accelerometer/tilt record.
    Accel {
        time_s: f64,
        /// Raw counts in freenect's axes.
        counts: [i16; 3],
        /// Gravity in the camera frame (m/s², down) through the axis map given to the reader.
        mps2: [f64; 3],
        tilt_degs: f64,
    },
    /// An RGB frame (skipped: its bytes are not read).
    Rgb { time_s: f64 },
}

impl FakenectRecord {
    pub fn time_s(&self) -> f64 {
        match self {
            FakenectRecord::Depth { time_s, .. }
            | FakenectRecord::Accel { time_s, .. }
            | FakenectRecord::Rgb { time_s } => *time_s,
        }
    }
}

/// What was wrong, and where (the directory, `INDEX.txt` line, file).
#[derive(Debug)]
pub struct FakenectDirError {
    pub dir: PathBuf,
    /// 1-based line of `INDEX.txt`, when the error is about one record.
    pub line: Option<usize>,
    pub message: String,
}

impl fmt::Display for FakenectDirError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(l) => write!(
                f,
                "{}/INDEX.txt line {l}: {}",
                self.dir.display(),
                self.message
            ),
            None => write!(f, "{}: {}", self.dir.display(), self.message),
        }
    }
}

impl std::error::Error for FakenectDirError {}

/// A fakenect recording directory, read record by record.
pub struct FakenectDir {
    dir: PathBuf,
    lines: Vec<String>,
    next: usize,
    axes: AxisMap,
}

/// Parses a record file name `"%c-%f-%u.%s"` into (kind, time, timestamp); as fakenect's own
/// `sscanf("%c-%lf-%u-%*s")`, only the prefix matters.
pub fn parse_record_name(name: &str) -> Option<(char, f64, u32)> {
    let mut chars = name.chars();
    let kind = chars.next()?;
    let rest = chars.as_str().strip_prefix('-')?;
    let (time, rest) = rest.split_once('-')?;
    let digits: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
    let time_s: f64 = time.parse().ok()?;
    let timestamp: u32 = digits.parse().ok()?;
    time_s.is_finite().then_some((kind, time_s, timestamp))
}

impl FakenectDir {
    /// Opens `dir/INDEX.txt`; accelerometer counts are mapped to the camera frame by `axes`.
    pub fn open(dir: &Path, axes: AxisMap) -> Result<FakenectDir, FakenectDirError> {
        let index = dir.join("INDEX.txt");
        let text = fs::read_to_string(&index).map_err(|e| FakenectDirError {
            dir: dir.to_path_buf(),
            line: None,
            message: format!("cannot read INDEX.txt: {e}"),
        })?;
        Ok(FakenectDir {
            dir: dir.to_path_buf(),
            lines: text.lines().map(str::to_string).collect(),
            next: 0,
            axes,
        })
    }

    /// Number of lines in `INDEX.txt`.
    pub fn len(&self) -> usize {
        self.lines.len()
    }

    pub fn is_empty(&self) -> bool {
        self.lines.is_empty()
    }

    fn error(&self, line: usize, message: String) -> FakenectDirError {
        FakenectDirError {
            dir: self.dir.clone(),
            line: Some(line),
            message,
        }
    }

    fn read(&self, line_no: usize, name: &str) -> Result<Option<FakenectRecord>, FakenectDirError> {
        let Some((kind, time_s, timestamp)) = parse_record_name(name) else {
            return Err(self.error(
                line_no,
                format!("'{name}' is not a record name (expected K-SECONDS-TIMESTAMP.EXT)"),
            ));
        };
        let path = self.dir.join(name);
        let read = |p: &Path| -> Result<Vec<u8>, FakenectDirError> {
            fs::read(p).map_err(|e: io::Error| self.error(line_no, format!("{name}: {e}")))
        };
        match kind {
            'd' => {
                let bytes = read(&path)?;
                let Some(nl) = bytes.iter().position(|&b| b == b'\n') else {
                    return Err(self.error(line_no, format!("{name}: no header line")));
                };
                let data = &bytes[nl + 1..];
                if data.len() < FRAME_BYTES {
                    return Err(self.error(
                        line_no,
                        format!(
                            "{name}: {} bytes of depth after the header, expected {FRAME_BYTES}",
                            data.len()
                        ),
                    ));
                }
                let raw: Vec<u16> = data[..FRAME_BYTES]
                    .chunks_exact(2)
                    .map(|b| u16::from_le_bytes([b[0], b[1]]))
                    .collect();
                debug_assert_eq!(raw.len(), PIXELS);
                Ok(Some(FakenectRecord::Depth {
                    time_s,
                    timestamp,
                    raw,
                }))
            }
            'a' => {
                let b = read(&path)?;
                if b.len() != 12 {
                    return Err(self.error(
                        line_no,
                        format!("{name}: {} bytes, a tilt state has 12", b.len()),
                    ));
                }
                let counts = [
                    i16::from_le_bytes([b[0], b[1]]),
                    i16::from_le_bytes([b[2], b[3]]),
                    i16::from_le_bytes([b[4], b[5]]),
                ];
                Ok(Some(FakenectRecord::Accel {
                    time_s,
                    counts,
                    mps2: self.axes.to_camera(counts_to_mps2(counts)),
                    tilt_degs: (b[6] as i8) as f64 / 2.0,
                }))
            }
            'r' => Ok(Some(FakenectRecord::Rgb { time_s })),
            other => Err(self.error(
                line_no,
                format!("{name}: unknown record type '{other}' (d, r or a)"),
            )),
        }
    }
}

impl Iterator for FakenectDir {
    type Item = Result<FakenectRecord, FakenectDirError>;

    fn next(&mut self) -> Option<Self::Item> {
        while self.next < self.lines.len() {
            let line_no = self.next + 1;
            let name = self.lines[self.next].trim().to_string();
            self.next += 1;
            if name.is_empty() {
                continue;
            }
            return self.read(line_no, &name).transpose();
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::{render_fakenect_dir, Pose, RenderOptions};

    #[test]
    fn names_parse_like_fakenect() {
        assert_eq!(
            parse_record_name("d-1290000000.033333-1007.pgm"),
            Some(('d', 1290000000.033333, 1007))
        );
        assert_eq!(parse_record_name("a-1.5-0.dump"), Some(('a', 1.5, 0)));
        assert_eq!(parse_record_name("INDEX.txt"), None);
        assert_eq!(parse_record_name("d-x-1.pgm"), None);
    }

    #[test]
    fn reads_back_what_the_renderer_wrote() {
        let dir = tempfile::tempdir().unwrap();
        let poses = [Pose::standing(2.5, 0.8), Pose::standing(2.6, 0.8)];
        let rec = render_fakenect_dir(dir.path(), &poses, &RenderOptions::default()).unwrap();
        let records: Vec<FakenectRecord> = FakenectDir::open(dir.path(), AxisMap::IDENTITY)
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
        assert_eq!(records.len(), 4);
        let FakenectRecord::Accel { mps2, .. } = &records[0] else {
            panic!("{:?}", records[0])
        };
        assert!((mps2[1] + 9.80665).abs() < 0.02, "{mps2:?}");
        let FakenectRecord::Depth {
            timestamp,
            raw,
            time_s,
            ..
        } = &records[3]
        else {
            panic!()
        };
        assert_eq!(*timestamp, rec.frames[1].device_timestamp);
        assert!((time_s - rec.frames[1].record_time_s).abs() < 1e-6);
        let pgm = std::fs::read(dir.path().join(&rec.frames[1].depth_file)).unwrap();
        assert_eq!(
            raw[1000],
            u16::from_le_bytes([pgm[17 + 2000], pgm[17 + 2001]])
        );
    }

    #[test]
    fn broken_directories_name_the_line_and_file() {
        let dir = tempfile::tempdir().unwrap();
        assert!(FakenectDir::open(dir.path(), AxisMap::IDENTITY)
            .err()
            .unwrap()
            .to_string()
            .contains("INDEX.txt"));
        std::fs::write(dir.path().join("a-1.0-0.dump"), [0u8; 5]).unwrap();
        std::fs::write(dir.path().join("d-1.0-1.pgm"), b"P5 640 480 65535\n\0\0").unwrap();
        std::fs::write(
            dir.path().join("INDEX.txt"),
            "a-1.0-0.dump\n\nd-1.0-1.pgm\nmissing\nd-2.0-5.pgm\n",
        )
        .unwrap();
        let errs: Vec<String> = FakenectDir::open(dir.path(), AxisMap::IDENTITY)
            .unwrap()
            .map(|r| r.unwrap_err().to_string())
            .collect();
        assert_eq!(errs.len(), 4, "{errs:?}");
        assert!(
            errs[0].contains("line 1") && errs[0].contains("12"),
            "{}",
            errs[0]
        );
        assert!(
            errs[1].contains("line 3") && errs[1].contains("614400"),
            "{}",
            errs[1]
        );
        assert!(errs[2].contains("line 4") && errs[2].contains("not a record name"));
        assert!(errs[3].contains("line 5") && errs[3].contains("d-2.0-5.pgm"));
    }
}
