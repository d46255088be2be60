//! SeqSLAM visual place recognition, the pure-Rust core of `seqslam_rs`.
//!
//! Every stage works on plain slices with explicit shapes and knows nothing of Python.
//! The exact definition of each stage is in `docs/algorithm.md`; indices are 0-based.
//!
//! Layout convention: difference matrices are stored **query-major**, `[n_query, n_ref]`
//! row-major (one contiguous row of reference distances per query), because the
//! neighbourhood normalisation and the sequence search both walk along the reference axis.
//! The user-facing `[n_ref, n_query]` matrix is the transpose of this buffer.

pub mod across;
pub mod alloc;
pub mod blocked;
pub mod candidates;
pub mod descriptors;
pub mod differences;
#[cfg(test)]
mod end_to_end;
pub mod enhance;
pub mod error;
pub mod frames;
pub mod hog;
pub mod job;
pub mod online;
pub mod params;
pub mod patch;
pub mod sad;
pub mod search;
pub mod select;
pub mod shift;
pub mod simd;
pub mod stages;
pub mod templates;
#[cfg(test)]
mod testutil;
pub mod threads;
pub mod values;

pub use error::{Error, ErrorKind, Result};
pub use simd::{Isa, SimdLevel};
