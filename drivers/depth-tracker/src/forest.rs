//! PCL's body-part forest (shared/models/pcl-people-forest/README.md): loading the ASCII trees
//! (plain or `.bz2`) and labelling person pixels of a depth image in millimetres.
//!
//! Evaluation follows PCL's `runThroughTree`: for a pixel (u, v) of depth d mm, scale =
//! 1000 / d (f32, as PCL's GPU path); each node reads the image at (u + du·scale, v + dv·scale)
//! for both offsets, coordinates clamped to the image, and goes to the "true" child 2n+2 when
//! depth1 − depth2 > thresh (in i32). Coordinates are computed in f32 as (u + ½) + du·scale,
//! then floored (one rounding; PCL's `round(u + du·scale)` can differ when the sum is within
//! an f32 ulp of a half).
//!
//! Decisions where PCL is ambiguous or silent:
//! - **Rounding of probe coordinates**: to nearest, halves up ([`ProbeRounding::Nearest`]), as
//!   PCL's CPU `Tex2Dfetcher` (`round`/`cvRound`). PCL's CUDA path reads a point-sampled
//!   texture, which floors; [`ProbeRounding::Floor`] reproduces that. On the rendered body 90 %
//!   of the labels agree and the anatomy is as good; which one the trees were trained with is
//!   not documented.
//! - **Probes reading 0** (no return, e.g. a dropout inside the person) read as
//!   [`BACKGROUND_MM`]: a hole is "not the person here", and 0 would read as "very near",
//!   the opposite of what the trees expect off the body.
//! - **Ties** in the vote: PCL's `multi_tree.cu` rule: add the per-tree votes of the 3×3
//!   neighbourhood (the pixel itself again included) whose depth is within 50 mm of the pixel's,
//!   then take the label with the most votes, the lowest label index on a remaining tie.
//!   Neighbours outside the image or not among the labelled pixels do not vote. With a stride k
//!   the neighbourhood is the 3×3 of the stride grid (±k pixels).
//!
//! Speed: nodes are 10 bytes in heap order (children 2n+1 and 2n+2 adjacent), leaves one
//! byte; pixels run through a tree [`LANES`] at a time in lock-step, so that the cache misses
//! of the deep levels of one pixel overlap with those of the others (2× faster than one pixel
//! at a time, measured). What remains is compute-bound (the same pixel repeated, all in cache,
//! costs about 90 % of a real frame), so a cache-blocked node layout would gain little; a
//! phase-split loop and unchecked indexing gained ≤ 3 %, not worth it.

use std::fmt;
use std::io::Read;
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use crate::image::BACKGROUND_MM;
use crate::parts::{BodyPart, PART_COUNT};

/// Deepest tree accepted: 2^24 nodes are 160 MB; deeper is surely not a PCL tree.
pub const MAX_DEPTH: u32 = 24;

/// The three published trees, in the order PCL numbers them.
pub const FOREST_FILES: [&str; 3] = [
    "forest1-tree_20.txt.bz2",
    "forest2-tree_20.txt.bz2",
    "forest3-tree_20.txt.bz2",
];

/// sha256 of [`FOREST_FILES`] (the README's table).
pub const FOREST_SHA256: [&str; 3] = [
    "4d184d57c6efba5dd0b4713451b4eb4e3eb9e9a1c1d9ae1e19b0fe25a576c30d",
    "1dc0f4eb4c8b576c943d1a69036aca07c132a034b20988a7d6e0d29458021964",
    "a1cf28b004430333724d52092c8c4e6da3649f4fd45a5c292bde34a0161995bb",
];

/// Pixels evaluated together in lock-step through one tree (memory-level parallelism).
pub const LANES: usize = 32;

/// PCL's `focal` constant: the offsets are in pixels at 1000 mm.
const SCALE_MM: f32 = 1000.0;

/// Depth difference (mm) under which a neighbour votes in the tie rule (PCL: 5 cm).
const TIE_NEIGHBOUR_MM: i32 = 50;

/// Largest decompressed file accepted (a depth-24 tree is about 550 MB of text).
const MAX_TEXT_BYTES: u64 = 1 << 30;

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
    fn bias(self) -> f32 {
        match self {
            ProbeRounding::Nearest => 0.5,
            ProbeRounding::Floor => 0.0,
        }
    }
}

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

/// A tree or forest that could not be loaded; always names the file.
#[derive(Debug, thiserror::Error)]
pub enum ForestError {
    #[error("{file}: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: bad bzip2 data: {source}")]
    Decompress {
        file: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: {source}")]
    Parse {
        file: String,
        #[source]
        source: ParseError,
    },
    #[error("a forest needs at least one tree")]
    NoTrees,
}

/// A loaded file that is not one of the published PCL trees (by sha256): it may still be a
/// valid tree, but the labels and accuracy the README describes do not apply to it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChecksumWarning {
    pub file: String,
    pub sha256: String,
}

impl fmt::Display for ChecksumWarning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: sha256 {} is none of the published PCL trees' \
             (shared/models/pcl-people-forest/README.md); using it anyway",
            self.file, self.sha256
        )
    }
}

/// One decision tree: 2^depth − 1 split nodes in heap order, 2^depth leaf labels (0..24).
#[derive(Clone, PartialEq, Eq)]
pub struct Tree {
    depth: u32,
    nodes: Vec<Node>,
    leaves: Vec<u8>,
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
struct Img<'a> {
    mm: std::borrow::Cow<'a, [u16]>,
    width: usize,
    max_u: i32,
    max_v: i32,
}

impl<'a> Img<'a> {
    fn new(mm: &'a [u16], width: usize, height: usize) -> Img<'a> {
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
    fn depth(&self, i: usize) -> u16 {
        self.mm[i]
    }

    /// Depth at the probe (x, y) already biased for rounding, clamped to the image.
    #[inline(always)]
    fn probe(&self, x: f32, y: f32) -> i32 {
        let u = (x as i32).clamp(0, self.max_u) as usize;
        let v = (y as i32).clamp(0, self.max_v) as usize;
        self.depth(v * self.width + u) as i32
    }

    /// (u, v, scale) of pixel index `p`.
    #[inline(always)]
    fn start(&self, p: u32) -> (f32, f32, f32) {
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
    fn run(&self, img: &Img, pixels: &[u32], bias: f32, out: &mut [u8]) {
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

/// Several trees voting per pixel.
#[derive(Debug, Clone)]
pub struct Forest {
    trees: Vec<Tree>,
    names: Vec<String>,
    warnings: Vec<ChecksumWarning>,
    /// Probe rounding used by [`Forest::label_pixels`] (default: nearest, as PCL's CPU code).
    pub rounding: ProbeRounding,
}

impl Forest {
    /// A forest from trees already in memory (no files, so no checksum warnings).
    pub fn from_trees(trees: Vec<Tree>) -> Result<Forest, ForestError> {
        if trees.is_empty() {
            return Err(ForestError::NoTrees);
        }
        let names = (0..trees.len()).map(|i| format!("tree {i}")).collect();
        Ok(Forest {
            trees,
            names,
            warnings: Vec::new(),
            rounding: ProbeRounding::default(),
        })
    }

    /// The three published trees ([`FOREST_FILES`]) from `dir`.
    pub fn load_dir(dir: &Path) -> Result<Forest, ForestError> {
        Forest::load_paths(&Forest::files_in(dir))
    }

    /// The three tree files of `dir`: `forestN-tree_20.txt.bz2`, or the decompressed
    /// `forestN-tree_20.txt` where only that is there.
    pub fn files_in(dir: &Path) -> Vec<PathBuf> {
        FOREST_FILES
            .iter()
            .map(|f| {
                let bz2 = dir.join(f);
                let plain = dir.join(f.trim_end_matches(".bz2"));
                if !bz2.exists() && plain.exists() {
                    plain
                } else {
                    bz2
                }
            })
            .collect()
    }

    /// Trees from explicit files (plain or `.bz2`); the vote order (and so
    /// [`Forest::trees`]) is the order given. Files whose sha256 is none of the published
    /// trees' load with a [`ChecksumWarning`] (also logged). One file after the other: bzip2
    /// decompression (about 1 s a tree, 90 % of the load) in three threads was up to 2× slower
    /// than in sequence on the shared 2-core machine (its 3.6 MB working sets, probably).
    pub fn load_paths<P: AsRef<Path>>(paths: &[P]) -> Result<Forest, ForestError> {
        if paths.is_empty() {
            return Err(ForestError::NoTrees);
        }
        let mut trees = Vec::with_capacity(paths.len());
        let mut names = Vec::with_capacity(paths.len());
        let mut warnings = Vec::new();
        for p in paths {
            let (tree, sha) = load_file(p.as_ref())?;
            let name = p.as_ref().display().to_string();
            let hex = hex(&sha);
            if !FOREST_SHA256.contains(&hex.as_str()) {
                let w = ChecksumWarning {
                    file: name.clone(),
                    sha256: hex,
                };
                tracing::warn!("{w}");
                warnings.push(w);
            }
            trees.push(tree);
            names.push(name);
        }
        Ok(Forest {
            trees,
            names,
            warnings,
            rounding: ProbeRounding::default(),
        })
    }

    pub fn trees(&self) -> &[Tree] {
        &self.trees
    }

    /// Where each tree came from (paths, or "tree i").
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// Files that are not the published PCL trees (empty when all checksums matched).
    pub fn warnings(&self) -> &[ChecksumWarning] {
        &self.warnings
    }

    /// Majority label of every pixel in `pixels` (indices v·width + u of person pixels) over
    /// all trees; `out` is replaced, one label per pixel, in order. Non-person pixels must
    /// hold [`BACKGROUND_MM`] (or 0). Ties: see the module notes.
    ///
    /// # Panics
    /// If `depth_mm.len() != width * height` or a pixel index is outside the image.
    pub fn label_pixels(
        &self,
        depth_mm: &[u16],
        width: usize,
        height: usize,
        pixels: &[u32],
        out: &mut Vec<BodyPart>,
    ) {
        let img = Img::new(depth_mm, width, height);
        self.label_with_step(&img, pixels, 1, out);
    }

    /// As [`Forest::label_pixels`] for pixels on a grid of `stride` (normally from
    /// [`keep_every`]): about 1/stride² of the work; the tie neighbourhood is the 3×3 of the
    /// grid (±stride pixels). Stride 1 is [`Forest::label_pixels`].
    pub fn label_pixels_strided(
        &self,
        depth_mm: &[u16],
        width: usize,
        height: usize,
        pixels: &[u32],
        stride: usize,
        out: &mut Vec<BodyPart>,
    ) {
        assert!(stride > 0, "stride 0");
        let img = Img::new(depth_mm, width, height);
        self.label_with_step(&img, pixels, stride, out);
    }

    fn label_with_step(&self, img: &Img, pixels: &[u32], step: usize, out: &mut Vec<BodyPart>) {
        let n = pixels.len();
        let t = self.trees.len();
        let bias = self.rounding.bias();
        // Tree-major: one tree's 10 MB at a time.
        let mut per_tree = vec![0u8; n * t];
        for (tree, labels) in self.trees.iter().zip(per_tree.chunks_mut(n.max(1))) {
            tree.run(img, pixels, bias, &mut labels[..n]);
        }
        out.clear();
        out.reserve(n);
        let mut ties = Vec::new();
        let mut votes = Vec::with_capacity(t);
        for i in 0..n {
            votes.clear();
            votes.extend((0..t).map(|k| per_tree[k * n + i]));
            let label = majority(&votes).unwrap_or_else(|| {
                ties.push(i);
                0
            });
            out.push(BodyPart::ALL[label as usize]);
        }
        let mut bins = [0u16; PART_COUNT];
        if ties.is_empty() {
            return;
        }
        // Where each labelled pixel sits in `pixels` (+1; 0 = not labelled).
        let mut slot = vec![0u32; img.mm.len()];
        for (i, &p) in pixels.iter().enumerate() {
            slot[p as usize] = i as u32 + 1;
        }
        let step = step as isize;
        for i in ties {
            let p = pixels[i] as usize;
            let (u, v) = ((p % img.width) as isize, (p / img.width) as isize);
            let d = img.depth(p) as i32;
            bins.fill(0);
            for k in 0..t {
                bins[per_tree[k * n + i] as usize] += 1;
            }
            for dv in -1..=1isize {
                for du in -1..=1isize {
                    let (nu, nv) = (u + du * step, v + dv * step);
                    if nu < 0 || nv < 0 || nu > img.max_u as isize || nv > img.max_v as isize {
                        continue;
                    }
                    let q = nv as usize * img.width + nu as usize;
                    let j = slot[q];
                    if j == 0 || (img.depth(q) as i32 - d).abs() >= TIE_NEIGHBOUR_MM {
                        continue;
                    }
                    for k in 0..t {
                        bins[per_tree[k * n + j as usize - 1] as usize] += 1;
                    }
                }
            }
            out[i] = BodyPart::ALL[first_max(&bins)];
        }
    }
}

/// The pixels of `pixels` on every `stride`-th column and row (u % stride == 0 and
/// v % stride == 0) into `kept` (replaced), in order: what the caller labels with
/// [`Forest::label_pixels_strided`] when it can afford only a sample.
pub fn keep_every(pixels: &[u32], width: usize, stride: usize, kept: &mut Vec<u32>) {
    assert!(width > 0 && stride > 0, "width or stride 0");
    kept.clear();
    kept.extend(pixels.iter().copied().filter(|&p| {
        let p = p as usize;
        (p % width).is_multiple_of(stride) && (p / width).is_multiple_of(stride)
    }));
}

/// The label most of `votes` agree on, `None` on a tie (O(trees²): a handful of trees).
fn majority(votes: &[u8]) -> Option<u8> {
    let (mut best, mut best_count, mut tie) = (0u8, 0usize, false);
    for (k, &l) in votes.iter().enumerate() {
        if votes[..k].contains(&l) {
            continue;
        }
        let count = votes[k..].iter().filter(|&&x| x == l).count();
        if count > best_count {
            (best, best_count, tie) = (l, count, false);
        } else if count == best_count {
            tie = true;
        }
    }
    (!tie).then_some(best)
}

/// The lowest label with the most votes (PCL's `findMaxId`).
fn first_max(bins: &[u16; PART_COUNT]) -> usize {
    let mut best = 0;
    for (i, &b) in bins.iter().enumerate() {
        if b > bins[best] {
            best = i;
        }
    }
    best
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn load_file(path: &Path) -> Result<(Tree, [u8; 32]), ForestError> {
    let file = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| ForestError::Io {
        file: file.clone(),
        source,
    })?;
    let sha: [u8; 32] = Sha256::digest(&bytes).into();
    // Errors name the file as the README does (its name), the path is in `Forest::names`.
    let short = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or(file);
    Ok((Tree::from_bytes(&bytes, &short)?, sha))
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

fn parse_tree(text: &[u8]) -> Result<Tree, ParseError> {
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

/// The shared forest ([`locate_shared_forest`]) for tests, benches and examples, loaded once
/// per process. `None` (after a note on stderr) when it is absent; a panic when it is absent and
/// `CI=true`, since a test that needs the forest must then fail, not skip.
pub fn shared_forest_for_tests() -> Option<std::sync::Arc<Forest>> {
    static FOREST: std::sync::OnceLock<Option<std::sync::Arc<Forest>>> = std::sync::OnceLock::new();
    let forest = FOREST.get_or_init(|| {
        let dir = locate_shared_forest()?;
        let t0 = std::time::Instant::now();
        let f = Forest::load_dir(&dir).expect("loading the shared forest");
        eprintln!("loaded the forest in {:.1} s", t0.elapsed().as_secs_f64());
        Some(std::sync::Arc::new(f))
    });
    if forest.is_none() {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "the PCL forest is required on CI (shared/models/pcl-people-forest or SESC_FOREST_DIR)"
        );
        eprintln!("note: PCL forest not found, test skipped (set SESC_FOREST_DIR)");
    }
    forest.clone()
}

/// The directory of the shared PCL forest for tests, benches and examples:
/// `$SESC_FOREST_DIR`, else `../shared/models/pcl-people-forest` beside the workspace root
/// (this crate's `CARGO_MANIFEST_DIR` + `../..`, fixed at build time); only a directory holding
/// the first tree file counts. No machine-specific path: the daemon finds the forest only
/// through its configuration (`kinect.forest_dir`).
pub fn locate_shared_forest() -> Option<PathBuf> {
    let workspace_root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    locate_forest_from(
        std::env::var_os("SESC_FOREST_DIR").map(PathBuf::from),
        &workspace_root,
    )
}

/// [`locate_shared_forest`] with its inputs explicit (testable without touching the process
/// environment).
fn locate_forest_from(env_dir: Option<PathBuf>, workspace_root: &Path) -> Option<PathBuf> {
    let has_forest = |d: &Path| d.join(FOREST_FILES[0]).is_file();
    env_dir.filter(|d| has_forest(d)).or_else(|| {
        let sibling = workspace_root.join("../shared/models/pcl-people-forest");
        has_forest(&sibling).then_some(sibling)
    })
}

#[cfg(test)]
mod tests {

    #[test]
    fn a_directory_of_decompressed_trees_is_read_too() {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join("forest2-tree_20.txt"), "1\n0 0 0 0 0\n3 4\n").unwrap();
        let files = Forest::files_in(d.path());
        assert_eq!(files[0], d.path().join("forest1-tree_20.txt.bz2"));
        assert_eq!(files[1], d.path().join("forest2-tree_20.txt"));
        let e = Forest::load_dir(d.path()).unwrap_err().to_string();
        assert!(e.contains("forest1-tree_20.txt.bz2"), "{e}");
    }

    use super::*;
    use crate::image::{self, DepthImage};
    use kinect_v1::render::{self, Joint, Pose, RenderOptions, SceneChoice};
    use kinect_v1::Intrinsics;
    use proptest::prelude::*;

    const BG: u16 = BACKGROUND_MM;

    /// Depth 2. Node 0: d(self) − d(u+2s, v) > −1; node 1 (its false child):
    /// d(self) − d(u, v−3s) > 0; node 2 (its true child): d(u−2s, v) − d(self) > 100.
    /// Leaves: Lfoot, Neck, FaceLB, Lchest.
    const TREE2: &str = "2\n 0 0 2 0 -1\n 0 0 0 -3 0\n -2 0 0 0 100\n0\n10\n19\n24\n";

    /// 6×2; (4,0) has no return (0), (5,0) is background.
    const IMG: [u16; 12] = [
        1000, 1000, 2000, 2000, 0, BG, //
        1000, 1500, 2000, 2000, 1000, 900,
    ];

    fn person(img: &[u16]) -> Vec<u32> {
        (0..img.len() as u32)
            .filter(|&i| img[i as usize] != 0 && img[i as usize] != BG)
            .collect()
    }

    #[test]
    fn hand_made_tree_gives_the_labels_worked_out_by_hand() {
        use BodyPart::*;
        let tree = Tree::parse(TREE2.as_bytes()).unwrap();
        assert_eq!(tree.depth(), 2);
        let pixels = person(&IMG);
        // (2,0): at 2 m the probe is 1 px right (scale 0.5), not 2 → node 2 → FaceLB.
        // (3,0): its probe (4,0) holds 0, read as background → node 1 → Lfoot.
        // (4,1): probe u = 6 clamps to 5 (900 mm) → node 2, (2,1) far → Lchest.
        // (5,1): at 900 mm, probe u = 2.78 rounds to 3 → Lchest.
        let expected = [
            LeftFoot,
            LeftFoot,
            FaceLeftBottom,
            LeftFoot,
            LeftFoot,
            Neck,
            FaceLeftBottom,
            FaceLeftBottom,
            LeftChest,
            LeftChest,
        ];
        let mut out = Vec::new();
        tree.label_pixels(&IMG, 6, 2, &pixels, ProbeRounding::Nearest, &mut out);
        assert_eq!(out, expected);
        for (&p, &e) in pixels.iter().zip(&expected) {
            let (u, v) = (p as usize % 6, p as usize / 6);
            assert_eq!(
                tree.label_pixel(&IMG, 6, 2, u, v, ProbeRounding::Nearest),
                e,
                "({u},{v})"
            );
        }
        let forest = Forest::from_trees(vec![tree.clone(), tree.clone(), tree]).unwrap();
        forest.label_pixels(&IMG, 6, 2, &pixels, &mut out);
        assert_eq!(out, expected);
        forest.label_pixels(&IMG, 6, 2, &[], &mut out);
        assert!(out.is_empty());
        assert!(matches!(
            Forest::from_trees(vec![]),
            Err(ForestError::NoTrees)
        ));
    }

    #[test]
    fn rounding_is_to_nearest_by_default_and_floor_on_request() {
        // d(u + 1·s) − d(self) > 0 at 1500 mm: the probe lands at u = 0.67.
        let tree = Tree::parse(b"1\n1 0 0 0 0\n4\n10\n").unwrap();
        let img = [1500, 3000];
        let nearest = tree.label_pixel(&img, 2, 1, 0, 0, ProbeRounding::Nearest);
        let floor = tree.label_pixel(&img, 2, 1, 0, 0, ProbeRounding::Floor);
        assert_eq!((nearest, floor), (BodyPart::Neck, BodyPart::RightFoot));
        let mut forest = Forest::from_trees(vec![tree]).unwrap();
        let mut out = Vec::new();
        forest.label_pixels(&img, 2, 1, &[0], &mut out);
        assert_eq!(out, [BodyPart::Neck]);
        forest.rounding = ProbeRounding::Floor;
        forest.label_pixels(&img, 2, 1, &[0], &mut out);
        assert_eq!(out, [BodyPart::RightFoot]);
    }

    /// Always 5, always 7, and 7 unless the pixel is > 10 mm deeper than column 0 (then 3).
    fn tie_forest() -> Forest {
        let t = |s: &str| Tree::parse(s.as_bytes()).unwrap();
        Forest::from_trees(vec![
            t("0\n5\n"),
            t("0\n7\n"),
            t("1\n0 0 -30000 0 10\n7\n3\n"),
        ])
        .unwrap()
    }

    #[test]
    fn majority_vote_and_the_neighbourhood_tie_rule() {
        use BodyPart::*;
        let forest = tie_forest();
        let mut out = Vec::new();
        // Pixels 0..2 vote {5,7,7} → 7. Pixel 3 votes {5,7,3}: its neighbour (2, 30 mm
        // nearer) adds {5,7,7}, so 7 wins, not the first tree's 5 nor the lowest 3.
        let img = [1000, 1000, 1000, 1030];
        forest.label_pixels(&img, 4, 1, &[0, 1, 2, 3], &mut out);
        assert_eq!(out, [RightThigh, RightThigh, RightThigh, RightThigh]);
        // 100 mm away the neighbour does not vote: a three-way tie, the lowest label (3).
        let img = [1000, 1000, 1000, 1100];
        forest.label_pixels(&img, 4, 1, &[0, 1, 2, 3], &mut out);
        assert_eq!(out, [RightThigh, RightThigh, RightThigh, LeftThigh]);
        // A neighbour that is not among the labelled pixels does not vote either.
        let img = [1000, 1000, 1000, 1030];
        forest.label_pixels(&img, 4, 1, &[0, 1, 3], &mut out);
        assert_eq!(out, [RightThigh, RightThigh, LeftThigh]);
    }

    #[test]
    fn stride_labels_the_grid_and_ties_look_one_stride_away() {
        use BodyPart::*;
        let forest = tie_forest();
        // 6×2: the grid of stride 2 is columns 0, 2, 4 of row 0.
        let img = [
            1000, 1000, 1000, 1000, 1030, 1000, 1000, 1000, 1000, 1000, 1000, 1000,
        ];
        let all: Vec<u32> = (0..12).collect();
        let (mut kept, mut out) = (Vec::new(), Vec::new());
        keep_every(&all, 6, 2, &mut kept);
        assert_eq!(kept, [0, 2, 4]);
        forest.label_pixels_strided(&img, 6, 2, &kept, 2, &mut out);
        // Pixel 4 ties; its grid neighbour 2 (two columns left) votes {5,7,7}.
        assert_eq!(out, [RightThigh, RightThigh, RightThigh]);
        keep_every(&all, 6, 1, &mut kept);
        assert_eq!(kept, all);
        forest.label_pixels_strided(&img, 6, 2, &kept, 1, &mut out);
        let mut plain = Vec::new();
        forest.label_pixels(&img, 6, 2, &all, &mut plain);
        assert_eq!(out, plain);
    }

    #[test]
    fn the_forest_is_looked_for_in_the_env_dir_then_beside_the_workspace() {
        let root = tempfile::tempdir().unwrap();
        let mk = |rel: &str| {
            let d = root.path().join(rel);
            std::fs::create_dir_all(&d).unwrap();
            std::fs::write(d.join(FOREST_FILES[0]), b"").unwrap();
            d
        };
        let shared = mk("shared/models/pcl-people-forest");
        let env = mk("elsewhere");
        let workspace = root.path().join("repo");
        std::fs::create_dir_all(&workspace).unwrap();
        let none = root.path().join("none");
        let found = |p: Option<PathBuf>| p.map(|p| p.canonicalize().unwrap());
        assert_eq!(
            found(locate_forest_from(Some(env.clone()), &workspace)),
            found(Some(env))
        );
        // An env dir without the files is passed over.
        assert_eq!(
            found(locate_forest_from(Some(none.clone()), &workspace)),
            found(Some(shared.clone()))
        );
        assert_eq!(
            found(locate_forest_from(None, &workspace)),
            found(Some(shared))
        );
        // nothing beside a workspace elsewhere, and no machine-specific fallback
        let deep = root.path().join("a/b/c");
        std::fs::create_dir_all(&deep).unwrap();
        assert_eq!(locate_forest_from(None, &deep), None);
        // and the crate's own lookup finds this project's shared forest, when there is one
        let _ = locate_shared_forest();
    }

    fn parse_err(s: &str) -> String {
        Tree::parse(s.as_bytes()).unwrap_err().to_string()
    }

    #[test]
    fn parse_errors_say_where_and_what() {
        assert_eq!(
            parse_err(""),
            "line 1: expected the tree depth (an integer 0..=24), found an empty file"
        );
        assert_eq!(
            parse_err("\n  x\n"),
            "line 2: expected the tree depth (an integer 0..=24), found 'x'"
        );
        assert_eq!(
            parse_err("-1\n"),
            "line 1: expected the tree depth (an integer 0..=24), found '-1'"
        );
        assert_eq!(
            parse_err("25\n"),
            "line 1: tree depth 25 refused (at most 24)"
        );
        assert_eq!(
            parse_err("99999999999999999999\n"),
            "line 1: tree depth 99999999999999999999 refused (at most 24)"
        );
        assert_eq!(
            parse_err("2\n1 2 3 4 5\n1 2 x 4 5\n"),
            "node 1 (line 3): expected 5 integers, found 'x'"
        );
        assert_eq!(
            parse_err("1\n1 2 3 4\n0\n0\n"),
            "node 0 (line 2): expected 5 integers, found 4 values"
        );
        assert_eq!(
            parse_err("1\n1 2 3 4 5 6\n0\n0\n"),
            "node 0 (line 2): expected 5 integers, found 6 values"
        );
        assert_eq!(
            parse_err("1\n1 2 3 4 40000\n0\n0\n"),
            "node 0 (line 2): '40000' does not fit in int16"
        );
        assert_eq!(
            parse_err("1\n1 2 3 -32769 0\n0\n0\n"),
            "node 0 (line 2): '-32769' does not fit in int16"
        );
        assert!(Tree::parse(b"1\n-32768 32767 0 0 0\n0\n0\n").is_ok());
        assert_eq!(
            parse_err("1\n1 2 3 4 5\n0\n25\n"),
            "leaf 1 (line 4): label '25' is outside 0..24"
        );
        assert_eq!(
            parse_err("1\n1 2 3 4 5\n0\n-1\n"),
            "leaf 1 (line 4): label '-1' is outside 0..24"
        );
        assert_eq!(
            parse_err("1\n1 2 3 4 5\n0\n1.5\n"),
            "leaf 1 (line 4): expected one label 0..24, found '1.5'"
        );
        assert_eq!(
            parse_err("2\n1 2 3 4 5\n"),
            "the file ends after 1 of the 3 nodes of a depth-2 tree"
        );
        assert_eq!(
            parse_err("1\n1 2 3 4 5\n0\n"),
            "the file ends after 1 of the 2 leaves of a depth-1 tree"
        );
        assert_eq!(
            parse_err("1\n1 2 3 4 5\n0\n0\n\n7\n"),
            "line 6: unexpected '7' after the 2 leaves"
        );
        // CRLF and blank lines are fine.
        let t = Tree::parse(b"1\r\n\r\n 1 2 3 4 5\r\n0\r\n24\r\n").unwrap();
        assert_eq!(t.leaves(), [0, 24]);
        assert_eq!(
            t.nodes()[0],
            Node {
                du1: 1,
                dv1: 2,
                du2: 3,
                dv2: 4,
                thresh: 5
            }
        );
    }

    fn bz2(data: &[u8]) -> Vec<u8> {
        use std::io::Write;
        let mut e = bzip2::write::BzEncoder::new(Vec::new(), bzip2::Compression::fast());
        e.write_all(data).unwrap();
        e.finish().unwrap()
    }

    #[test]
    fn file_errors_name_the_file_and_unknown_files_load_with_a_warning() {
        let dir = tempfile::tempdir().unwrap();
        let bad = dir.path().join("forest2-tree_20.txt.bz2");
        std::fs::write(&bad, bz2(b"2\n1 2 3 4 5\nx 2 3 4 5\n")).unwrap();
        let good = dir.path().join("forest1-tree_20.txt.bz2");
        std::fs::write(&good, bz2(TREE2.as_bytes())).unwrap();
        let err = Forest::load_paths(&[&good, &bad]).unwrap_err().to_string();
        assert_eq!(
            err,
            "forest2-tree_20.txt.bz2: node 1 (line 3): expected 5 integers, found 'x'"
        );
        std::fs::write(&bad, b"BZh91AY&SY garbage").unwrap();
        let err = Forest::load_paths(&[&bad]).unwrap_err().to_string();
        assert!(
            err.starts_with("forest2-tree_20.txt.bz2: bad bzip2 data"),
            "{err}"
        );
        let err = Forest::load_dir(&dir.path().join("nowhere"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("forest1-tree_20.txt.bz2"), "{err}");
        assert!(matches!(
            Forest::load_paths::<&Path>(&[]),
            Err(ForestError::NoTrees)
        ));
        // A valid tree that is not a published one: loads, with a warning naming it.
        let plain = dir.path().join("mine.txt");
        std::fs::write(&plain, TREE2).unwrap();
        let forest = Forest::load_paths(&[&good, &plain]).unwrap();
        assert_eq!(forest.trees()[0], forest.trees()[1]);
        assert_eq!(forest.warnings().len(), 2);
        let w = forest.warnings()[1].to_string();
        assert!(
            w.contains("mine.txt") && w.contains("none of the published"),
            "{w}"
        );
    }

    const TREE3: &str = "3\n1 0 0 0 5\n-1 2 0 0 0\n0 0 3 -3 -7\n4 4 4 4 4\n0 -9 0 0 1\n\
                         2 0 -2 0 0\n0 0 0 1 -1\n1\n2\n3\n4\n5\n6\n7\n8\n";

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(400))]

        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
            let _ = Tree::from_bytes(&bytes, "random");
            let mut with_magic = b"BZh9".to_vec();
            with_magic.extend_from_slice(&bytes);
            let _ = Tree::from_bytes(&with_magic, "random.bz2");
        }

        #[test]
        fn truncated_or_mutated_trees_never_panic(
            cut in 0usize..200,
            at in 0usize..200,
            byte in any::<u8>(),
            compressed in any::<bool>(),
        ) {
            let mut text = TREE3.as_bytes().to_vec();
            let at = at % text.len();
            text[at] = byte;
            text.truncate(cut.min(text.len()));
            let bytes = if compressed {
                let mut b = bz2(TREE3.as_bytes());
                let at = at % b.len();
                b[at] ^= byte;
                b.truncate(cut.min(b.len()) + 10);
                b
            } else {
                text
            };
            if let Ok(tree) = Tree::from_bytes(&bytes, "mutated") {
                // Whatever parsed must evaluate without panicking.
                let img = [1000u16, 0, BG, 2500];
                let mut out = Vec::new();
                tree.label_pixels(&img, 2, 2, &[0, 1, 2, 3], ProbeRounding::Nearest, &mut out);
                prop_assert_eq!(out.len(), 4);
            }
        }
    }

    #[test]
    fn the_batched_path_agrees_with_the_reference_on_odd_pixel_counts() {
        let tree = Tree::parse(TREE3.as_bytes()).unwrap();
        let (w, h) = (7usize, 5usize);
        let img: Vec<u16> = (0..w * h)
            .map(|i| [0, 800, 1200, 2500, 4000, BG][i * 7 % 6])
            .collect();
        let pixels: Vec<u32> = (0..(w * h) as u32).collect();
        for rounding in [ProbeRounding::Nearest, ProbeRounding::Floor] {
            let mut out = Vec::new();
            tree.label_pixels(&img, w, h, &pixels, rounding, &mut out);
            for (&p, &l) in pixels.iter().zip(&out) {
                let (u, v) = (p as usize % w, p as usize / w);
                assert_eq!(tree.label_pixel(&img, w, h, u, v, rounding), l, "({u},{v})");
            }
        }
    }

    // ---- The real forest -------------------------------------------------------------

    fn real_forest() -> Option<std::sync::Arc<Forest>> {
        shared_forest_for_tests()
    }

    #[test]
    fn the_three_published_trees_load_whole() {
        let Some(forest) = real_forest() else { return };
        assert_eq!(forest.trees().len(), 3);
        assert!(forest.warnings().is_empty(), "{:?}", forest.warnings());
        for t in forest.trees() {
            assert_eq!(t.depth(), 20);
            assert_eq!(t.nodes().len(), (1 << 20) - 1);
            assert_eq!(t.leaves().len(), 1 << 20);
        }
        assert_ne!(forest.trees()[0], forest.trees()[1]);
    }

    struct Body {
        mm: Vec<u16>,
        pixels: Vec<u32>,
        /// Height above the soles (m) of each pixel in `pixels`.
        height_m: Vec<f64>,
        knee_m: f64,
        hip_m: f64,
        neck_m: f64,
        /// Column of the body's mid-line.
        mid_u: f64,
    }

    fn rendered_body(noise_sigma_raw: f64, dropout: f64) -> Body {
        let pose = Pose::standing(2.5, 0.8);
        let options = RenderOptions {
            scene: SceneChoice::BodyOnly,
            noise_sigma_raw,
            dropout,
            ..Default::default()
        };
        let raw = render::render_raw(&pose, &options, 0);
        let img = DepthImage::from_raw(&raw, &image::raw_to_mm_table());
        let intr = Intrinsics::BURRUS_DEPTH;
        // Foot joints sit one foot radius (40 mm) above the soles.
        let sole_y = pose[Joint::LeftFoot][1].min(pose[Joint::RightFoot][1]) - 0.04;
        let pixels: Vec<u32> = (0..img.mm.len() as u32)
            .filter(|&i| img.mm[i as usize] != 0)
            .collect();
        let height_m = pixels
            .iter()
            .map(|&i| img.point(&intr, i as usize).unwrap()[1] - sole_y)
            .collect();
        let mm = img
            .mm
            .iter()
            .map(|&d| if d == 0 { BG } else { d })
            .collect();
        let mid = [0.0, pose[Joint::Torso][1], pose[Joint::Torso][2]];
        Body {
            mm,
            pixels,
            height_m,
            knee_m: pose[Joint::LeftKnee][1] - sole_y,
            hip_m: pose[Joint::LeftHip][1] - sole_y,
            neck_m: pose[Joint::Neck][1] - sole_y,
            mid_u: intr.point_to_pixel(mid).unwrap().0,
        }
    }

    /// Shares (%) that a broken evaluator would not reach.
    #[derive(Debug)]
    struct Anatomy {
        /// Reported only: on this 1.75 m body, 1.3–1.46 m is shoulders and upper chest.
        #[allow(dead_code)] // read through Debug
        above_1_3_m_face_or_neck: f64,
        above_neck_face_or_neck: f64,
        below_knee_lower_leg: f64,
        right_half_legs_left: f64,
        left_half_legs_right: f64,
    }

    fn anatomy(body: &Body, labels: &[BodyPart]) -> Anatomy {
        use BodyPart::*;
        let share = |sel: &dyn Fn(usize) -> bool, good: &dyn Fn(BodyPart) -> bool| {
            let idx: Vec<usize> = (0..labels.len()).filter(|&i| sel(i)).collect();
            assert!(idx.len() > 100, "too few pixels selected: {}", idx.len());
            100.0 * idx.iter().filter(|&&i| good(labels[i])).count() as f64 / idx.len() as f64
        };
        let u = |i: usize| (body.pixels[i] % 640) as f64;
        let left_leg = |p: BodyPart| matches!(p, LeftFoot | LeftShank | LeftKnee | LeftThigh);
        let right_leg = |p: BodyPart| matches!(p, RightFoot | RightShank | RightKnee | RightThigh);
        // Leg pixels: below the hips with a leg label of either side.
        let leg = |i: usize| {
            body.height_m[i] < body.hip_m - 0.1 && (left_leg(labels[i]) || right_leg(labels[i]))
        };
        Anatomy {
            above_1_3_m_face_or_neck: share(&|i| body.height_m[i] > 1.3, &|p| {
                p.is_face() || p == Neck
            }),
            above_neck_face_or_neck: share(&|i| body.height_m[i] > body.neck_m, &|p| {
                p.is_face() || p == Neck
            }),
            below_knee_lower_leg: share(&|i| body.height_m[i] < body.knee_m, &|p| {
                matches!(
                    p,
                    LeftFoot | LeftShank | LeftKnee | RightFoot | RightShank | RightKnee
                )
            }),
            // Subject's left is camera −x: the image's right (u > mid).
            right_half_legs_left: share(&|i| leg(i) && u(i) > body.mid_u, &left_leg),
            left_half_legs_right: share(&|i| leg(i) && u(i) < body.mid_u, &right_leg),
        }
    }

    fn check_body(noise_sigma_raw: f64, dropout: f64, min_pct: f64) {
        let Some(forest) = real_forest() else { return };
        let body = rendered_body(noise_sigma_raw, dropout);
        let mut labels = Vec::new();
        forest.label_pixels(&body.mm, 640, 480, &body.pixels, &mut labels);
        assert_eq!(labels.len(), body.pixels.len());
        let a = anatomy(&body, &labels);
        eprintln!(
            "noise {noise_sigma_raw} raw, dropout {dropout}: {} pixels, {a:?}",
            body.pixels.len()
        );
        for (what, pct) in [
            ("face/neck above the neck joint", a.above_neck_face_or_neck),
            ("foot/shank/knee below the knees", a.below_knee_lower_leg),
            (
                "left leg labels on the image's right",
                a.right_half_legs_left,
            ),
            (
                "right leg labels on the image's left",
                a.left_half_legs_right,
            ),
        ] {
            assert!(pct >= min_pct, "{what}: {pct:.1} % < {min_pct} %");
        }
        // Per tree too, and the batched evaluation matches the plain one.
        let tree = &forest.trees()[0];
        let mut one = Vec::new();
        tree.label_pixels(&body.mm, 640, 480, &body.pixels, forest.rounding, &mut one);
        for (k, (&p, &l)) in body.pixels.iter().zip(&one).enumerate().step_by(7) {
            let (u, v) = (p as usize % 640, p as usize / 640);
            assert_eq!(
                tree.label_pixel(&body.mm, 640, 480, u, v, forest.rounding),
                l,
                "pixel {k}"
            );
        }
    }

    #[test]
    fn rendered_standing_body_gets_anatomically_coherent_labels() {
        check_body(0.0, 0.0, 70.0);
    }

    #[test]
    fn noisy_rendered_body_still_gets_coherent_labels() {
        check_body(0.5, 0.03, 70.0);
    }
}
