//! Work splitting over scoped std threads with an explicit thread count (no global pool).

use crate::error::{Error, Result};

/// Checks a thread count given by the caller.
pub fn check_threads(n_threads: usize) -> Result<usize> {
    if n_threads == 0 {
        return Err(Error::invalid("n_threads", "an integer >= 1, got 0"));
    }
    Ok(n_threads)
}

/// Splits `data` into at most `n_threads` contiguous chunks of whole rows of `row_len`
/// elements and runs `work(first_row, chunk)` on each, in parallel when more than one.
pub fn for_row_chunks<T: Send, F>(data: &mut [T], row_len: usize, n_threads: usize, work: F)
where
    F: Fn(usize, &mut [T]) + Sync,
{
    for_row_blocks(data, row_len, 1, n_threads, work)
}

/// As [`for_row_chunks`], but every chunk starts at a multiple of `block_rows` rows, so
/// that work done per block does not depend on the thread count.
pub fn for_row_blocks<T: Send, F>(
    data: &mut [T],
    row_len: usize,
    block_rows: usize,
    n_threads: usize,
    work: F,
) where
    F: Fn(usize, &mut [T]) + Sync,
{
    let n_rows = data.len().checked_div(row_len).unwrap_or(0);
    let n_blocks = n_rows.div_ceil(block_rows.max(1));
    let n_threads = n_threads.clamp(1, n_blocks.max(1));
    if n_threads == 1 {
        work(0, data);
        return;
    }
    let rows_per = n_blocks.div_ceil(n_threads) * block_rows.max(1);
    std::thread::scope(|scope| {
        for (i, chunk) in data.chunks_mut(rows_per * row_len).enumerate() {
            let work = &work;
            scope.spawn(move || work(i * rows_per, chunk));
        }
    });
}

/// Splits `a` into at most `n_threads` contiguous chunks and `b` alongside (`per` values of
/// `b` for each element of `a`; `per = 0` gives empty `b` chunks), and runs
/// `work(first, a_chunk, b_chunk)` on each, in parallel when more than one.
pub fn for_split_chunks<A: Send, B: Send, F>(
    a: &mut [A],
    b: &mut [B],
    per: usize,
    n_threads: usize,
    work: F,
) where
    F: Fn(usize, &mut [A], &mut [B]) + Sync,
{
    let n_threads = n_threads.clamp(1, a.len().max(1));
    if n_threads == 1 {
        work(0, a, b);
        return;
    }
    let each = a.len().div_ceil(n_threads);
    std::thread::scope(|scope| {
        let mut rest_b = b;
        for (i, ca) in a.chunks_mut(each).enumerate() {
            let (cb, tail) = std::mem::take(&mut rest_b).split_at_mut(ca.len() * per);
            rest_b = tail;
            let work = &work;
            scope.spawn(move || work(i * each, ca, cb));
        }
    });
}

/// Splits `a` into at most `states.len()` contiguous chunks and runs
/// `work(first, chunk, state)` on each with a state of its own (buffers kept from one call
/// to the next), in parallel when more than one.
pub fn for_chunks_with<A: Send, S: Send, F>(a: &mut [A], states: &mut [S], work: F)
where
    F: Fn(usize, &mut [A], &mut S) + Sync,
{
    let n_threads = states.len().clamp(1, a.len().max(1));
    if n_threads == 1 {
        if let Some(state) = states.first_mut() {
            work(0, a, state);
        }
        return;
    }
    let each = a.len().div_ceil(n_threads);
    std::thread::scope(|scope| {
        for ((i, ca), state) in a.chunks_mut(each).enumerate().zip(states.iter_mut()) {
            let work = &work;
            scope.spawn(move || work(i * each, ca, state));
        }
    });
}
