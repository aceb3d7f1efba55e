//! Rate: bits per frame and vertex.

/// Bits per frame and vertex: `bytes · 8 / (vertices · frames)`.
///
/// The caller says what the bytes include (stream or whole file, see `metrics.md`).
/// With no vertices or no frames the rate is undefined and NaN is returned.
pub fn bpfv(bytes: usize, vertices: usize, frames: usize) -> f64 {
    let samples = vertices as f64 * frames as f64;
    if samples == 0.0 {
        return f64::NAN;
    }
    bytes as f64 * 8.0 / samples
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bpfv_counts_bits() {
        // 1000 bytes = 8000 bits over 100 vertices × 10 frames = 8 bits each.
        assert_eq!(bpfv(1000, 100, 10), 8.0);
        assert!((bpfv(3, 7, 11) - 24.0 / 77.0).abs() < 1e-15);
        assert!(bpfv(10, 0, 5).is_nan());
    }
}
