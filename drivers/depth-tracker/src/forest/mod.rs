//! PCL's body-part forest (docs/tracker.md, "The forest"): loading the ASCII trees (plain or
//! `.bz2`) and labelling person pixels of a depth image in millimetres.
//!
//! One file per concern: `tree.rs` (one tree and its evaluation), `parse.rs` (the ASCII
//! format), this file (the forest: files, checksums, the vote); `locate.rs` (finding the
//! shared copy for tests, benches and examples) only with the `testkit` feature.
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

mod cache;
mod parse;
mod tree;

#[cfg(any(test, feature = "testkit"))]
mod locate;
#[cfg(test)]
mod tests;

use std::fmt;
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use crate::parts::{BodyPart, PART_COUNT};

pub use cache::{CacheOutcome, TreeCache};
#[cfg(any(test, feature = "testkit"))]
pub use locate::{locate_shared_forest, shared_forest_for_tests};
pub use parse::ParseError;
use tree::Img;
pub use tree::{Node, ProbeRounding, Tree};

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
             (docs/tracker.md); using it anyway",
            self.file, self.sha256
        )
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

    /// [`Forest::load_dir`] through a [`TreeCache`]: each tree from its checked binary copy
    /// when there is one for the file's sha256 (a file read instead of 1–6 s of bzip2 and
    /// parsing), else parsed and the copy written for next time.
    pub fn load_dir_cached(dir: &Path, cache: &TreeCache) -> Result<Forest, ForestError> {
        Forest::load_paths_cached(&Forest::files_in(dir), Some(cache))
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
        Forest::load_paths_cached(paths, None)
    }

    /// [`Forest::load_paths`], through `cache` when given.
    pub fn load_paths_cached<P: AsRef<Path>>(
        paths: &[P],
        cache: Option<&TreeCache>,
    ) -> Result<Forest, ForestError> {
        if paths.is_empty() {
            return Err(ForestError::NoTrees);
        }
        let mut trees = Vec::with_capacity(paths.len());
        let mut names = Vec::with_capacity(paths.len());
        let mut warnings = Vec::new();
        for p in paths {
            let LoadedTree {
                tree,
                sha256: sha,
                cache: outcome,
            } = load_file_cached(p.as_ref(), cache)?;
            let name = p.as_ref().display().to_string();
            if let Some(outcome) = outcome {
                tracing::debug!("{name}: forest cache {outcome:?}");
            }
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

pub(super) fn load_file(path: &Path) -> Result<(Tree, [u8; 32]), ForestError> {
    load_file_cached(path, None).map(|l| (l.tree, l.sha256))
}

/// A tree file read: the tree, the file's sha256, and what the cache did (if one was used).
pub(super) struct LoadedTree {
    pub(super) tree: Tree,
    pub(super) sha256: [u8; 32],
    pub(super) cache: Option<CacheOutcome>,
}

/// One tree file; through `cache` when given.
pub(super) fn load_file_cached(
    path: &Path,
    cache: Option<&TreeCache>,
) -> Result<LoadedTree, ForestError> {
    let file = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| ForestError::Io {
        file: file.clone(),
        source,
    })?;
    let sha: [u8; 32] = Sha256::digest(&bytes).into();
    let mut outcome = None;
    if let Some(cache) = cache {
        match cache.load(&sha) {
            Ok(tree) => {
                return Ok(LoadedTree {
                    tree,
                    sha256: sha,
                    cache: Some(CacheOutcome::Hit),
                })
            }
            Err(damaged) => {
                outcome = Some(if damaged {
                    CacheOutcome::Replaced
                } else {
                    CacheOutcome::Written
                })
            }
        }
    }
    // Errors name the file as the README does (its name), the path is in `Forest::names`.
    let short = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or(file);
    let tree = Tree::from_bytes(&bytes, &short)?;
    if let Some(cache) = cache {
        if let Err(e) = cache.store(&sha, &tree) {
            tracing::warn!(
                "{}: could not write the forest cache ({e}); the next start parses again",
                cache.dir().display()
            );
            outcome = Some(CacheOutcome::NotWritten);
        }
    }
    Ok(LoadedTree {
        tree,
        sha256: sha,
        cache: outcome,
    })
}
