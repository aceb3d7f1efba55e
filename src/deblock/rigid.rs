//! Rigid transforms and the least-squares rigid fit of Arun, Huang and Blostein (1987).

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// A rigid transform `x ↦ rotation · x + translation` (row-major rotation).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigidTransform {
    pub rotation: [[f64; 3]; 3],
    pub translation: [f64; 3],
}

impl Default for RigidTransform {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl RigidTransform {
    pub const IDENTITY: Self =
        Self { rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], translation: [0.0; 3] };

    /// A pure translation.
    pub fn translation(t: [f64; 3]) -> Self {
        Self { translation: t, ..Self::IDENTITY }
    }

    pub fn apply(&self, x: [f64; 3]) -> [f64; 3] {
        let r = &self.rotation;
        let t = &self.translation;
        [
            r[0][0] * x[0] + r[0][1] * x[1] + r[0][2] * x[2] + t[0],
            r[1][0] * x[0] + r[1][1] * x[1] + r[1][2] * x[2] + t[1],
            r[2][0] * x[0] + r[2][1] * x[1] + r[2][2] * x[2] + t[2],
        ]
    }

    /// `self` after `first`: x ↦ self(first(x)).
    pub fn after(&self, first: &Self) -> Self {
        let a = to_matrix(&self.rotation);
        let b = to_matrix(&first.rotation);
        let t = a * Vector3::from(first.translation) + Vector3::from(self.translation);
        Self { rotation: from_matrix(&(a * b)), translation: t.into() }
    }

    pub fn is_identity(&self) -> bool {
        *self == Self::IDENTITY
    }

    pub(crate) fn quaternion(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(to_matrix(&self.rotation)))
    }

    pub(crate) fn from_quaternion(q: &UnitQuaternion<f64>, translation: [f64; 3]) -> Self {
        Self { rotation: from_matrix(q.to_rotation_matrix().matrix()), translation }
    }
}

pub(crate) fn to_matrix(r: &[[f64; 3]; 3]) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| r[i][j])
}

pub(crate) fn from_matrix(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))
}

/// The rigid fit is declared degenerate when the second singular value of the
/// cross-covariance H falls below this fraction of the first. For points spread along a
/// line of extent L with deviations ε from it, σ₂/σ₁ is of order ε/L (one noisy set) down
/// to (ε/L)² (both): 1e-6 thus flags collinear points, including collinear points rounded
/// to f32 (ε/L ≈ 1e-7), where the rotation about that line is fixed by rounding noise
/// rather than by the data. Coplanar points (σ₃ ≈ 0, rank 2) still determine the rotation
/// and are fitted (Arun's coplanar case, via the reflection correction).
pub const SINGULAR_TOLERANCE: f64 = 1e-6;

/// Least-squares rigid transform taking `from[i]` towards `to[i]` (Arun et al. 1987):
/// centroids, H = Σ (d − d̄)(p − p̄)ᵀ = U Λ Vᵀ, R = V Uᵀ, t = p̄ − R d̄. When det(V Uᵀ) < 0
/// (a reflection) the singular vector of the smallest singular value is negated, which gives
/// the best proper rotation (Umeyama's correction; for coplanar points it is Arun's fix).
///
/// `None` when the fit cannot give a rotation: fewer than 3 points, non-finite input or
/// output, all points coincident (σ₁ = 0), or collinear points (σ₂ < SINGULAR_TOLERANCE·σ₁).
pub fn fit_rigid(from: &[[f64; 3]], to: &[[f64; 3]]) -> Option<RigidTransform> {
    let m = from.len();
    if m < 3 || to.len() != m {
        return None;
    }
    let centroid = |pts: &[[f64; 3]]| pts.iter().fold(Vector3::zeros(), |s, p| s + Vector3::from(*p)) / m as f64;
    let (dc, pc) = (centroid(from), centroid(to));
    let mut h = Matrix3::zeros();
    for (d, p) in from.iter().zip(to) {
        h += (Vector3::from(*d) - dc) * (Vector3::from(*p) - pc).transpose();
    }
    if !h.iter().all(|x| x.is_finite()) {
        return None;
    }
    let svd = h.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let s = svd.singular_values;
    // nalgebra's order is not part of its contract: sort here.
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| s[j].total_cmp(&s[i]));
    let (s1, s2) = (s[order[0]], s[order[1]]);
    if !s1.is_finite() || s1 <= 0.0 || s2 < SINGULAR_TOLERANCE * s1 {
        return None;
    }
    let mut v = v_t.transpose();
    if (v * u.transpose()).determinant() < 0.0 {
        let k = order[2];
        for i in 0..3 {
            v[(i, k)] = -v[(i, k)];
        }
    }
    let r = v * u.transpose();
    let t = pc - r * dc;
    if !r.iter().chain(t.iter()).all(|x| x.is_finite()) {
        return None;
    }
    Some(RigidTransform { rotation: from_matrix(&r), translation: t.into() })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rot_z(a: f64) -> Matrix3<f64> {
        Matrix3::new(a.cos(), -a.sin(), 0.0, a.sin(), a.cos(), 0.0, 0.0, 0.0, 1.0)
    }

    #[test]
    fn recovers_known_transform_on_coplanar_points() {
        // Coplanar points (z = 0) and a rotation out of their plane.
        let axis = Vector3::new(1.0, 2.0, 0.5).normalize();
        let r = Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), 0.3).into_inner();
        let t = Vector3::new(0.5, -1.0, 2.0);
        let from: Vec<[f64; 3]> = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [1.5, 1.0, 0.0]].to_vec();
        let to: Vec<[f64; 3]> = from.iter().map(|p| (r * Vector3::from(*p) + t).into()).collect();
        let fit = fit_rigid(&from, &to).expect("fit");
        let fr = to_matrix(&fit.rotation);
        assert!((fr - r).norm() < 1e-9, "{fr} vs {r}");
        assert!((Vector3::from(fit.translation) - t).norm() < 1e-9);
    }

    #[test]
    fn reflection_is_corrected_to_a_rotation() {
        // Target = mirror image: the best proper rotation has det +1.
        let from = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 1.0, 1.0]];
        let to: Vec<[f64; 3]> = from.iter().map(|p| [p[0], p[1], -p[2]]).collect();
        let fit = fit_rigid(&from, &to).expect("fit");
        let r = to_matrix(&fit.rotation);
        assert!((r.determinant() - 1.0).abs() < 1e-9);
        assert!((r * r.transpose() - Matrix3::identity()).norm() < 1e-9);
    }

    #[test]
    fn collinear_and_tiny_inputs_fail() {
        let line = [[0.0, 0.0, 0.0], [1.0, 1.0, 0.0], [2.0, 2.0, 0.0], [3.0, 3.0, 0.0]];
        let to: Vec<[f64; 3]> = line.iter().map(|p| (rot_z(0.2) * Vector3::from(*p)).into()).collect();
        assert!(fit_rigid(&line, &to).is_none());
        assert!(fit_rigid(&line[..2], &to[..2]).is_none());
        let same = [[1.0, 1.0, 1.0]; 4];
        assert!(fit_rigid(&same, &same).is_none());
        let nan = [[f64::NAN, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        assert!(fit_rigid(&nan, &nan).is_none());
    }

    #[test]
    fn composition_matches_sequential_application() {
        let a = RigidTransform { rotation: from_matrix(&rot_z(0.4)), translation: [1.0, 2.0, 3.0] };
        let b = RigidTransform { rotation: from_matrix(&rot_z(-1.1)), translation: [-0.5, 0.0, 0.25] };
        let x = [0.3, -0.7, 1.9];
        let seq = b.apply(a.apply(x));
        let comp = b.after(&a).apply(x);
        for c in 0..3 {
            assert!((seq[c] - comp[c]).abs() < 1e-12);
        }
    }
}
