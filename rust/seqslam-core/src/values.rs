//! Value checks of caller buffers (frames, templates, descriptors, difference matrices):
//! finite values of bounded magnitude, the first offending value reported at its position in
//! the caller's axes.

use crate::error::{Error, Result};

/// Largest magnitude of a template or descriptor value: sums of differences over any
/// template length then stay far inside float32 (z-scores are below 10).
pub const MAX_VALUE: f64 = 1e18;

/// Refuses NaN and magnitudes above `limit` (`f64::MAX`: only NaN and infinities) in a
/// row-major buffer of rows of `row_len` values; the error names `name` and the position
/// as `axes [row, column]` (e.g. `"[template, value]"`).
pub fn check_values<T: Copy + Into<f64>>(
    values: &[T],
    row_len: usize,
    name: &str,
    axes: &str,
    limit: f64,
) -> Result<()> {
    if let Some(i) = values.iter().position(|&v| {
        let x: f64 = v.into();
        x.is_nan() || x.abs() > limit
    }) {
        let (r, c) = (i / row_len.max(1), i % row_len.max(1));
        let bound = if limit < f64::MAX {
            format!(" of magnitude <= {limit:e}")
        } else {
            String::new()
        };
        return Err(Error::invalid(
            name,
            format!(
                "finite values{bound}, found {} at {axes} [{r}, {c}]",
                values[i].into()
            ),
        ));
    }
    Ok(())
}

/// The bound of a float32 magnitude limit for messages ("" when it is float32's own range).
pub fn limit_text(limit: f32) -> String {
    if limit < f32::MAX {
        format!(
            " of magnitude <= {limit:e} (what the openseqslam normalisation computes in float32)"
        )
    } else {
        String::new()
    }
}

/// Refuses non-finite cells and magnitudes above `limit` in a query-major buffer
/// `[n_query, n_ref]` of a caller's `[n_ref, n_query]` matrix; the position is reported as
/// `[reference, query]`.
pub fn check_matrix(qm: &[f32], n_ref: usize, name: &str, limit: f32) -> Result<()> {
    if let Some(i) = qm.iter().position(|v| !v.is_finite() || v.abs() > limit) {
        return Err(Error::invalid(
            name,
            format!(
                "finite values{}, found {} at [reference, query] = [{}, {}]",
                limit_text(limit),
                qm[i],
                i % n_ref.max(1),
                i / n_ref.max(1)
            ),
        ));
    }
    Ok(())
}

/// Refuses the values a sequence search cannot sum: NaN, `-inf` and finite magnitudes above
/// [`MAX_VALUE`] (`+inf` marks a cell never to be matched), in a query-major matrix.
pub fn check_searchable(qm: &[f32], name: &str) -> Result<()> {
    // Trajectory sums of up to ds + 1 cells stay finite below MAX_VALUE.
    if qm
        .iter()
        .any(|&v| v != f32::INFINITY && (v.is_nan() || v.abs() as f64 > MAX_VALUE))
    {
        return Err(Error::invalid(
            name,
            format!(
                "finite values of magnitude <= {MAX_VALUE:e} or +inf (cells never to be \
                 matched), found NaN, -inf or a larger value"
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_bad_value_is_named_at_its_position() {
        let v = [1.0f32, 2.0, f32::NAN, 4.0, f32::INFINITY];
        let e = check_values(&v, 2, "query", "[template, value]", f64::MAX).unwrap_err();
        assert_eq!(
            e.to_string(),
            "query: expected finite values, found NaN at [template, value] [1, 0]"
        );
        let e = check_values(&[0.0f32, 3e18], 2, "r", "[a, b]", MAX_VALUE).unwrap_err();
        assert!(e.to_string().contains("of magnitude <= 1e18") && e.to_string().contains("[0, 1]"));
        assert!(check_values(&[0u8, 255], 1, "r", "[a, b]", MAX_VALUE).is_ok());
        // Query-major buffer, reported as [reference, query].
        let e =
            check_matrix(&[0.0, 0.0, 0.0, f32::NEG_INFINITY], 3, "matrix", f32::MAX).unwrap_err();
        assert!(
            e.to_string().ends_with("at [reference, query] = [0, 1]"),
            "{e}"
        );
        assert!(check_matrix(&[1.0, 5.0], 2, "matrix", 4.0).is_err());
        assert!(check_searchable(&[f32::INFINITY, -3.0], "matrix").is_ok());
        assert!(check_searchable(&[f32::NEG_INFINITY], "matrix").is_err());
        assert!(check_searchable(&[f32::NAN], "matrix").is_err());
    }
}
