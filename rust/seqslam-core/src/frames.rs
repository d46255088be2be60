//! The shape of a stack of frames, as every front end (`crate::patch`, `crate::hog`) takes it.

use crate::error::{Error, Result};

/// Shape of a stack of frames, `[n, height, width]`, row-major.
#[derive(Debug, Clone, Copy)]
pub struct FrameShape {
    /// Number of frames.
    pub n: usize,
    /// Rows per frame.
    pub height: usize,
    /// Columns per frame.
    pub width: usize,
}

impl FrameShape {
    /// Pixels of one frame.
    pub fn pixels(&self) -> usize {
        self.height * self.width
    }

    /// Checks that the shape is non-empty and that `frames_len` values are exactly its
    /// frames (errors name `frames`); the pixels of one frame.
    pub fn check(&self, frames_len: usize) -> Result<usize> {
        if self.n == 0 || self.height == 0 || self.width == 0 {
            return Err(Error::shape(
                "frames",
                format!(
                    "a non-empty [N, H, W] array, got [{}, {}, {}]",
                    self.n, self.height, self.width
                ),
            ));
        }
        let pixels = self.height.checked_mul(self.width);
        if pixels.and_then(|px| px.checked_mul(self.n)) != Some(frames_len) {
            return Err(Error::shape(
                "frames",
                format!("{frames_len} values to be a whole [N, H, W] stack of shape {self:?}"),
            ));
        }
        Ok(self.pixels())
    }
}
