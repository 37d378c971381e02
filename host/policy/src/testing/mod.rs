//! Helpers shared by the crate's unit tests: finite-difference gradient checks.

/// Central finite differences of `f` at `x`.
pub(crate) fn numeric_grad(x: &[f64], h: f64, mut f: impl FnMut(&[f64]) -> f64) -> Vec<f64> {
    let mut probe = x.to_vec();
    (0..x.len())
        .map(|i| {
            probe[i] = x[i] + h;
            let up = f(&probe);
            probe[i] = x[i] - h;
            let down = f(&probe);
            probe[i] = x[i];
            (up - down) / (2.0 * h)
        })
        .collect()
}

/// Asserts two gradients agree within `tol` scaled by their magnitude.
pub(crate) fn assert_close(analytic: &[f64], numeric: &[f64], tol: f64) {
    assert_eq!(analytic.len(), numeric.len());
    for (i, (a, n)) in analytic.iter().zip(numeric).enumerate() {
        let scale = 1.0 + a.abs().max(n.abs());
        assert!(
            (a - n).abs() <= tol * scale,
            "component {i}: analytic {a} vs finite difference {n}"
        );
    }
}
