//! One decision tree: heap-ordered split nodes and leaf labels, evaluated per pixel
//! (PCL's `runThroughTree`, see the module notes of `forest`).

use std::fmt;
use std::io::Read;
use std::path::Path;

use super::parse::parse_tree;
use super::{load_file, ForestError, ParseError, LANES, MAX_DEPTH, MAX_TEXT_BYTES, SCALE_MM};
use crate::image::BACKGROUND_MM;
use crate::parts::{BodyPart, PART_COUNT};

/// One split node: two probe offsets (pixels at 1 m) and a depth-difference threshold (mm).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Node {
    pub du1: i16,
    pub dv1: i16,
    pub du2: i16,
    pub dv2: i16,
    pub thresh: i16,
}

/// How a probe's fractional coordinate becomes a pixel (see the module notes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ProbeRounding {
    /// Nearest pixel, halves up: PCL's CPU evaluator.
    #[default]
    Nearest,
    /// The pixel below (floor): PCL's CUDA texture fetch.
    Floor,
}

impl ProbeRounding {
    /// Added before truncation: `x as i32` is floor for x ≥ 0, and anything negative clamps
    /// to column 0 either way.
    pub(super) fn bias(self) -> f32 {
        match self {
            ProbeRounding::Nearest => 0.5,
            ProbeRounding::Floor => 0.0,
        }
    }
}

/// One decision tree: 2^depth − 1 split nodes in heap order, 2^depth leaf labels (0..24).
#[derive(Clone, PartialEq, Eq)]
pub struct Tree {
    pub(super) depth: u32,
    pub(super) nodes: Vec<Node>,
    pub(super) leaves: Vec<u8>,
}

impl fmt::Debug for Tree {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "Tree(depth {}, {} nodes, {} leaves)",
            self.depth,
            self.nodes.len(),
            self.leaves.len()
        )
    }
}

/// Depth image (mm) with the probe rules of the module notes: borrowed, or a copy with the
/// zeros replaced by background when there are any (cheaper than a test per probe).
pub(super) struct Img<'a> {
    pub(super) mm: std::borrow::Cow<'a, [u16]>,
    pub(super) width: usize,
    pub(super) max_u: i32,
    pub(super) max_v: i32,
}

impl<'a> Img<'a> {
    pub(super) fn new(mm: &'a [u16], width: usize, height: usize) -> Img<'a> {
        assert!(width > 0 && height > 0, "empty depth image");
        assert_eq!(
            mm.len(),
            width * height,
            "depth image length is not width × height"
        );
        assert!(
            width <= i32::MAX as usize && height <= i32::MAX as usize,
            "image too large"
        );
        let mm = if mm.contains(&0) {
            std::borrow::Cow::Owned(
                mm.iter()
                    .map(|&d| if d == 0 { BACKGROUND_MM } else { d })
                    .collect(),
            )
        } else {
            std::borrow::Cow::Borrowed(mm)
        };
        Img {
            mm,
            width,
            max_u: width as i32 - 1,
            max_v: height as i32 - 1,
        }
    }

    /// Depth at pixel index `i` (0 already replaced by background).
    #[inline(always)]
    pub(super) fn depth(&self, i: usize) -> u16 {
        self.mm[i]
    }

    /// Depth at the probe (x, y) already biased for rounding, clamped to the image.
    #[inline(always)]
    pub(super) fn probe(&self, x: f32, y: f32) -> i32 {
        let u = (x as i32).clamp(0, self.max_u) as usize;
        let v = (y as i32).clamp(0, self.max_v) as usize;
        self.depth(v * self.width + u) as i32
    }

    /// (u, v, scale) of pixel index `p`.
    #[inline(always)]
    pub(super) fn start(&self, p: u32) -> (f32, f32, f32) {
        let p = p as usize;
        assert!(p < self.mm.len(), "pixel index {p} outside the image");
        let d = self.depth(p);
        (
            (p % self.width) as f32,
            (p / self.width) as f32,
            SCALE_MM / d as f32,
        )
    }
}

impl Tree {
    /// A tree from its parts; `None` unless the counts match `depth` and every leaf is 0..24.
    pub fn from_parts(depth: u32, nodes: Vec<Node>, leaves: Vec<u8>) -> Option<Tree> {
        (depth <= MAX_DEPTH
            && nodes.len() == (1usize << depth) - 1
            && leaves.len() == 1usize << depth
            && leaves.iter().all(|&l| (l as usize) < PART_COUNT))
        .then_some(Tree {
            depth,
            nodes,
            leaves,
        })
    }

    /// Parses the decompressed ASCII format.
    pub fn parse(text: &[u8]) -> Result<Tree, ParseError> {
        parse_tree(text)
    }

    /// Parses plain text or bzip2 (recognised by its `BZh` magic, not the file name).
    pub fn from_bytes(bytes: &[u8], file: &str) -> Result<Tree, ForestError> {
        if bytes.starts_with(b"BZh") {
            let mut text = Vec::new();
            bzip2::read::MultiBzDecoder::new(bytes)
                .take(MAX_TEXT_BYTES)
                .read_to_end(&mut text)
                .map_err(|source| ForestError::Decompress {
                    file: file.to_string(),
                    source,
                })?;
            Tree::parse(&text)
        } else {
            Tree::parse(bytes)
        }
        .map_err(|source| ForestError::Parse {
            file: file.to_string(),
            source,
        })
    }

    /// Loads one tree file (plain or `.bz2`).
    pub fn load(path: &Path) -> Result<Tree, ForestError> {
        load_file(path).map(|(tree, _)| tree)
    }

    pub fn depth(&self) -> u32 {
        self.depth
    }

    pub fn nodes(&self) -> &[Node] {
        &self.nodes
    }

    /// Leaf labels, each 0..24.
    pub fn leaves(&self) -> &[u8] {
        &self.leaves
    }

    /// Reference evaluation of one pixel (u, v), written plainly and independently of the
    /// batched path, which must agree with it.
    ///
    /// # Panics
    /// If `depth_mm.len() != width * height` or (u, v) is outside the image.
    pub fn label_pixel(
        &self,
        depth_mm: &[u16],
        width: usize,
        height: usize,
        u: usize,
        v: usize,
        rounding: ProbeRounding,
    ) -> BodyPart {
        assert_eq!(depth_mm.len(), width * height, "depth image length");
        assert!(
            u < width && v < height,
            "pixel ({u}, {v}) outside the image"
        );
        let read = |x: usize, y: usize| match depth_mm[y * width + x] {
            0 => BACKGROUND_MM,
            d => d,
        };
        let bias = rounding.bias();
        let scale = SCALE_MM / read(u, v) as f32;
        let probe = |du: i16, dv: i16| {
            let to_px = |c: usize, d: i16, max: usize| {
                let x = ((c as f32 + bias) + d as f32 * scale).floor();
                x.clamp(0.0, max as f32) as usize
            };
            read(to_px(u, du, width - 1), to_px(v, dv, height - 1)) as i32
        };
        let mut n = 0usize;
        for _ in 0..self.depth {
            let node = self.nodes[n];
            let test = probe(node.du1, node.dv1) - probe(node.du2, node.dv2) > node.thresh as i32;
            n = 2 * n + if test { 2 } else { 1 };
        }
        BodyPart::ALL[self.leaves[n - self.nodes.len()] as usize]
    }

    /// Labels `pixels` (indices v·width + u) with this tree alone; `out` is replaced.
    ///
    /// # Panics
    /// If `depth_mm.len() != width * height` or a pixel index is outside the image.
    pub fn label_pixels(
        &self,
        depth_mm: &[u16],
        width: usize,
        height: usize,
        pixels: &[u32],
        rounding: ProbeRounding,
        out: &mut Vec<BodyPart>,
    ) {
        let img = Img::new(depth_mm, width, height);
        let mut raw = vec![0u8; pixels.len()];
        self.run(&img, pixels, rounding.bias(), &mut raw);
        out.clear();
        out.extend(raw.iter().map(|&l| BodyPart::ALL[l as usize]));
    }

    /// Leaf labels of `pixels` into `out` (same length), [`LANES`] pixels in lock-step.
    pub(super) fn run(&self, img: &Img, pixels: &[u32], bias: f32, out: &mut [u8]) {
        debug_assert_eq!(pixels.len(), out.len());
        let first_leaf = self.nodes.len();
        for (chunk, out) in pixels.chunks(LANES).zip(out.chunks_mut(LANES)) {
            let mut u = [0f32; LANES];
            let mut v = [0f32; LANES];
            let mut s = [0f32; LANES];
            for k in 0..LANES {
                // Short last chunk: the spare lanes repeat its first pixel, results dropped.
                let (uk, vk, sk) = img.start(chunk[if k < chunk.len() { k } else { 0 }]);
                u[k] = uk + bias;
                v[k] = vk + bias;
                s[k] = sk;
            }
            let mut n = [0usize; LANES];
            for _ in 0..self.depth {
                for k in 0..LANES {
                    let node = self.nodes[n[k]];
                    let d1 =
                        img.probe(u[k] + node.du1 as f32 * s[k], v[k] + node.dv1 as f32 * s[k]);
                    let d2 =
                        img.probe(u[k] + node.du2 as f32 * s[k], v[k] + node.dv2 as f32 * s[k]);
                    n[k] = 2 * n[k] + 1 + (d1 - d2 > node.thresh as i32) as usize;
                }
            }
            for (o, &nk) in out.iter_mut().zip(n.iter()) {
                *o = self.leaves[nk - first_leaf];
            }
        }
    }
}
