//! Small helpers on plain `[f64; 3]` points, the form joints and poses take on the wire and in
//! recordings. One set for every crate (the renderer, the tracker, the simulator): the
//! per-pixel loops of the tracker and renderer work on these arrays directly, and
//! `nalgebra::Vector3` stays for the linear algebra of the core (regressors, SVD).

/// A point or direction, metres unless the name says otherwise.
pub type V3 = [f64; 3];

pub fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

pub fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

pub fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}

pub fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

pub fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

pub fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}

/// Distance between two points.
pub fn dist(a: V3, b: V3) -> f64 {
    norm(sub(a, b))
}

/// The midpoint of two points.
pub fn mid(a: V3, b: V3) -> V3 {
    scale(add(a, b), 0.5)
}

/// `a / |a|`, or `None` for a (nearly) zero or non-finite vector.
pub fn normalize(a: V3) -> Option<V3> {
    let n = norm(a);
    (n.is_finite() && n > 1e-12).then(|| scale(a, 1.0 / n))
}

/// `a / |a|`, or `a` unchanged when it has no direction (nearly zero or non-finite): for
/// per-pixel code where a degenerate direction is harmless and a branch is not.
pub fn normalize_or_keep(a: V3) -> V3 {
    normalize(a).unwrap_or(a)
}

/// `a` with its component along the unit vector `n` removed.
pub fn reject(a: V3, n: V3) -> V3 {
    sub(a, scale(n, dot(a, n)))
}

/// Angle between two unit vectors, degrees.
pub fn angle_degs(a: V3, b: V3) -> f64 {
    dot(a, b).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Every coordinate finite.
pub fn finite(a: V3) -> bool {
    a.iter().all(|c| c.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_helpers_agree_with_hand_worked_values() {
        let a = [1.0, 2.0, 2.0];
        let b = [0.0, 1.0, 0.0];
        assert_eq!(add(a, b), [1.0, 3.0, 2.0]);
        assert_eq!(sub(a, b), [1.0, 1.0, 2.0]);
        assert_eq!(scale(a, 2.0), [2.0, 4.0, 4.0]);
        assert_eq!(dot(a, b), 2.0);
        assert_eq!(cross([1.0, 0.0, 0.0], b), [0.0, 0.0, 1.0]);
        assert_eq!(norm(a), 3.0);
        assert_eq!(dist(a, [1.0, 2.0, -1.0]), 3.0);
        assert_eq!(mid(a, [3.0, 0.0, 0.0]), [2.0, 1.0, 1.0]);
        assert_eq!(normalize(a), Some([1.0 / 3.0, 2.0 / 3.0, 2.0 / 3.0]));
        assert_eq!(normalize([0.0; 3]), None);
        assert_eq!(normalize([f64::NAN, 0.0, 0.0]), None);
        assert_eq!(normalize_or_keep([0.0; 3]), [0.0; 3]);
        assert_eq!(reject(a, b), [1.0, 0.0, 2.0]);
        assert!((angle_degs([1.0, 0.0, 0.0], b) - 90.0).abs() < 1e-12);
        assert!(finite(a) && !finite([0.0, f64::INFINITY, 0.0]));
    }
}
