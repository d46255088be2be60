//! Fallible allocation of every buffer whose size comes from the input: a size the machine
//! cannot hold is an [`ErrorKind::OutOfMemory`](crate::error::ErrorKind) error naming the
//! argument, never an abort of the process.

use crate::error::{Error, Result};

/// A vector of `n` copies of `value`, or an out-of-memory error naming `what`.
pub fn try_filled<T: Clone>(n: usize, value: T, what: &str) -> Result<Vec<T>> {
    let mut v = try_with_capacity(n, what)?;
    v.resize(n, value);
    Ok(v)
}

/// Numbers whose all-zero bit pattern is the value 0.
pub trait Zero: Copy {}
impl Zero for f32 {}
impl Zero for f64 {}
impl Zero for u8 {}
impl Zero for u64 {}

/// A vector of `n` zeros, or an out-of-memory error naming `what`. The memory comes zeroed
/// from the allocator (fresh pages of a large buffer cost nothing until they are written),
/// so a gigabyte buffer is ready at once, not after a pass of stores.
pub fn try_zeros<T: Zero>(n: usize, what: &str) -> Result<Vec<T>> {
    let oom = || Error::out_of_memory(what, n as u128 * size_of::<T>() as u128);
    if n == 0 || size_of::<T>() == 0 {
        return Ok(Vec::new());
    }
    let layout = std::alloc::Layout::array::<T>(n).map_err(|_| oom())?;
    // SAFETY: the layout has a non-zero size; a null pointer is an allocation failure.
    let ptr = unsafe { std::alloc::alloc_zeroed(layout) } as *mut T;
    if ptr.is_null() {
        return Err(oom());
    }
    // SAFETY: `ptr` was allocated by the global allocator with the layout of `[T; n]`, and
    // all-zero bits are a valid `T` (`Zero`), so all `n` values are initialised.
    Ok(unsafe { Vec::from_raw_parts(ptr, n, n) })
}

/// An empty vector with room for `n` values, or an out-of-memory error naming `what`.
pub fn try_with_capacity<T>(n: usize, what: &str) -> Result<Vec<T>> {
    let mut v = Vec::new();
    v.try_reserve_exact(n)
        .map_err(|_| Error::out_of_memory(what, n as u128 * size_of::<T>() as u128))?;
    Ok(v)
}

/// The values of `src` (exactly `n` of them) in a new vector, allocated fallibly.
pub fn try_collect<T>(src: impl Iterator<Item = T>, n: usize, what: &str) -> Result<Vec<T>> {
    let mut v = try_with_capacity(n, what)?;
    v.extend(src.take(n));
    Ok(v)
}

/// Makes room for `extra` more values in `v`, or an out-of-memory error naming `what`.
pub fn try_grow<T>(v: &mut Vec<T>, extra: usize, what: &str) -> Result<()> {
    v.try_reserve(extra)
        .map_err(|_| Error::out_of_memory(what, (v.len() + extra) as u128 * size_of::<T>() as u128))
}

/// `a * b` elements, or an out-of-memory error naming `what` when the product overflows.
pub fn cells(a: usize, b: usize, what: &str) -> Result<usize> {
    a.checked_mul(b)
        .ok_or_else(|| Error::out_of_memory(what, a as u128 * b as u128))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::ErrorKind;

    #[test]
    fn impossible_sizes_are_errors() {
        let e = try_filled(usize::MAX / 2, 0u8, "frames").unwrap_err();
        assert_eq!(
            (e.kind, e.name.as_str()),
            (ErrorKind::OutOfMemory, "frames")
        );
        assert!(try_with_capacity::<f32>(usize::MAX / 4, "x").is_err());
        assert!(cells(usize::MAX, 2, "m").is_err());
        let mut v = vec![1u8];
        assert!(try_grow(&mut v, usize::MAX - 8, "learned").is_err());
        assert_eq!(try_filled(3, 7u8, "a").unwrap(), vec![7, 7, 7]);
        assert_eq!(try_zeros::<f32>(5, "z").unwrap(), vec![0.0; 5]);
        assert!(try_zeros::<u8>(0, "z").unwrap().is_empty());
        assert_eq!(
            try_zeros::<f64>(usize::MAX / 4, "z").unwrap_err().kind,
            ErrorKind::OutOfMemory
        );
        assert_eq!(try_collect(0..10, 4, "b").unwrap(), vec![0, 1, 2, 3]);
    }
}
