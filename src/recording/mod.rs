//! Recording format version 1: the contract in `shared/docs/recording-format.md`.

mod types;
pub use types::*;
