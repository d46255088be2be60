//! Helpers shared by the unit tests.

/// `n` deterministic pseudo-random bytes (a 64-bit LCG's top byte).
pub fn noise(n: usize, seed: u64) -> Vec<u8> {
    let mut s = seed;
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 56) as u8
        })
        .collect()
}

/// The shape of `n` frames of `h x w` pixels.
pub fn shape(n: usize, h: usize, w: usize) -> crate::frames::FrameShape {
    crate::frames::FrameShape {
        n,
        height: h,
        width: w,
    }
}
