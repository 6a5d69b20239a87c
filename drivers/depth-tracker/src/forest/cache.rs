//! A checked binary copy of each parsed tree, so that a start-up costs a file read instead of
//! bzip2 decompression and parsing (4–19 s for the three published trees).
//!
//! A cache file is named by the sha256 of the tree file it was made from, so a changed source
//! never meets a stale copy. Layout (little-endian):
//!
//! | bytes | what |
//! |---|---|
//! | 8 | magic `SESCTREE` |
//! | 4 | layout version (1) |
//! | 32 | sha256 of the source tree file |
//! | 4 | tree depth d |
//! | 10 · (2^d − 1) | split nodes in heap order: du1, dv1, du2, dv2, thresh as i16 |
//! | 2^d | leaf labels |
//! | 32 | sha256 of everything above |
//!
//! A file that fails any check (size, magic, version, source hash, trailing hash, the tree's
//! own invariants) is ignored and rewritten: the cache can only ever cost a re-parse.

use std::io::Write;
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use super::{hex, Node, Tree, MAX_DEPTH};

const MAGIC: &[u8; 8] = b"SESCTREE";
const LAYOUT_VERSION: u32 = 1;
const HEADER_BYTES: usize = 8 + 4 + 32 + 4;
const NODE_BYTES: usize = 10;
const HASH_BYTES: usize = 32;

/// Where parsed trees are kept between runs (e.g. the daemon's state directory's `cache/`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TreeCache {
    dir: PathBuf,
}

/// What a cache lookup found, for logs and tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CacheOutcome {
    /// The tree came from its binary copy.
    Hit,
    /// No copy yet: parsed, and a copy written.
    Written,
    /// A copy was there but failed a check: parsed, and the copy rewritten.
    Replaced,
    /// Parsed; the copy could not be written (read-only directory, full disk): logged, not an
    /// error, since the cache is only a speed-up.
    NotWritten,
}

impl TreeCache {
    pub fn new(dir: impl Into<PathBuf>) -> TreeCache {
        TreeCache { dir: dir.into() }
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The cache file for a source file of this sha256.
    pub fn path_for(&self, source_sha256: &[u8; 32]) -> PathBuf {
        self.dir
            .join(format!("pcl-tree-{}.bin", hex(source_sha256)))
    }

    /// The cached tree for this source, `Err(true)` when a copy exists but is unusable,
    /// `Err(false)` when there is none.
    pub(super) fn load(&self, source_sha256: &[u8; 32]) -> Result<Tree, bool> {
        let path = self.path_for(source_sha256);
        let bytes = std::fs::read(&path).map_err(|_| false)?;
        decode(&bytes, source_sha256).ok_or_else(|| {
            tracing::warn!(
                "{}: forest cache file failed its checks; re-parsing the tree",
                path.display()
            );
            true
        })
    }

    /// Writes the copy atomically (temporary file, then rename).
    pub(super) fn store(&self, source_sha256: &[u8; 32], tree: &Tree) -> std::io::Result<()> {
        std::fs::create_dir_all(&self.dir)?;
        let path = self.path_for(source_sha256);
        let tmp = path.with_extension(format!("tmp{}", std::process::id()));
        let result = (|| {
            let mut f = std::fs::File::create(&tmp)?;
            f.write_all(&encode(tree, source_sha256))?;
            f.sync_all()?;
            std::fs::rename(&tmp, &path)
        })();
        if result.is_err() {
            let _ = std::fs::remove_file(&tmp);
        }
        result
    }
}

fn encode(tree: &Tree, source_sha256: &[u8; 32]) -> Vec<u8> {
    let mut out = Vec::with_capacity(
        HEADER_BYTES + tree.nodes.len() * NODE_BYTES + tree.leaves.len() + HASH_BYTES,
    );
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&LAYOUT_VERSION.to_le_bytes());
    out.extend_from_slice(source_sha256);
    out.extend_from_slice(&tree.depth.to_le_bytes());
    for n in &tree.nodes {
        for v in [n.du1, n.dv1, n.du2, n.dv2, n.thresh] {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out.extend_from_slice(&tree.leaves);
    let hash: [u8; 32] = Sha256::digest(&out).into();
    out.extend_from_slice(&hash);
    out
}

fn decode(bytes: &[u8], source_sha256: &[u8; 32]) -> Option<Tree> {
    let header = bytes.get(..HEADER_BYTES)?;
    if &header[..8] != MAGIC
        || u32::from_le_bytes(header[8..12].try_into().ok()?) != LAYOUT_VERSION
        || &header[12..44] != source_sha256
    {
        return None;
    }
    let depth = u32::from_le_bytes(header[44..48].try_into().ok()?);
    if depth > MAX_DEPTH {
        return None;
    }
    let node_count = (1usize << depth) - 1;
    let leaf_count = 1usize << depth;
    let body_end = HEADER_BYTES + node_count * NODE_BYTES + leaf_count;
    if bytes.len() != body_end + HASH_BYTES {
        return None;
    }
    let want: [u8; 32] = Sha256::digest(&bytes[..body_end]).into();
    if bytes[body_end..] != want {
        return None;
    }
    let node_bytes = &bytes[HEADER_BYTES..HEADER_BYTES + node_count * NODE_BYTES];
    let nodes = node_bytes
        .chunks_exact(NODE_BYTES)
        .map(|c| {
            let v = |i: usize| i16::from_le_bytes([c[2 * i], c[2 * i + 1]]);
            Node {
                du1: v(0),
                dv1: v(1),
                du2: v(2),
                dv2: v(3),
                thresh: v(4),
            }
        })
        .collect();
    let leaves = bytes[HEADER_BYTES + node_count * NODE_BYTES..body_end].to_vec();
    Tree::from_parts(depth, nodes, leaves)
}

#[cfg(test)]
mod tests {
    use super::*;

    const TREE2: &str = "2\n 0 0 2 0 -1\n 0 0 0 -3 0\n -2 0 0 0 100\n0\n10\n19\n24\n";

    #[test]
    fn a_tree_round_trips_and_any_damage_is_refused() {
        let tree = Tree::parse(TREE2.as_bytes()).unwrap();
        let sha = [7u8; 32];
        let bytes = encode(&tree, &sha);
        let back = decode(&bytes, &sha).unwrap();
        assert_eq!(back.depth(), tree.depth());
        assert_eq!(back.nodes(), tree.nodes());
        assert_eq!(back.leaves(), tree.leaves());
        // another source's hash, any flipped byte, a truncation, an extra byte
        assert!(decode(&bytes, &[8u8; 32]).is_none());
        for i in 0..bytes.len() {
            let mut b = bytes.clone();
            b[i] ^= 0x40;
            assert!(decode(&b, &sha).is_none(), "flipped byte {i} accepted");
        }
        assert!(decode(&bytes[..bytes.len() - 1], &sha).is_none());
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(decode(&longer, &sha).is_none());
        assert!(decode(&[], &sha).is_none());
    }

    #[test]
    fn the_store_writes_then_serves_and_a_corrupt_copy_is_replaced() {
        let src = tempfile::tempdir().unwrap();
        let cache_dir = tempfile::tempdir().unwrap();
        let file = src.path().join("forest1-tree_20.txt");
        std::fs::write(&file, TREE2).unwrap();
        let cache = TreeCache::new(cache_dir.path().join("forest"));
        let load = || super::super::load_file_cached(&file, Some(&cache)).unwrap();
        let t1 = load();
        assert_eq!(t1.cache, Some(CacheOutcome::Written));
        let t2 = load();
        assert_eq!(t2.cache, Some(CacheOutcome::Hit));
        assert_eq!(t1.tree.nodes(), t2.tree.nodes());
        assert_eq!(t1.tree.leaves(), t2.tree.leaves());
        assert_eq!(t1.sha256, t2.sha256);
        // damage the copy: it is re-parsed and rewritten
        let copy = cache.path_for(&t1.sha256);
        let mut b = std::fs::read(&copy).unwrap();
        let last = b.len() - 1;
        b[last] ^= 1;
        std::fs::write(&copy, b).unwrap();
        assert_eq!(load().cache, Some(CacheOutcome::Replaced));
        assert_eq!(load().cache, Some(CacheOutcome::Hit));
        // a changed source never meets the old copy
        std::fs::write(&file, TREE2.replace("100", "101")).unwrap();
        let t5 = super::super::load_file_cached(&file, Some(&cache)).unwrap();
        assert_eq!(t5.cache, Some(CacheOutcome::Written));
        assert_eq!(t5.tree.nodes()[2].thresh, 101);
    }
}
