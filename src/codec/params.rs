//! Encoder parameters and the quality presets.

use serde::{Deserialize, Serialize};

/// What the encoder is asked to do. The decoder needs none of this: what it needs is in the stream.
/// Read back from JSON (`--params`: a report's `params`) with the fields that reports leave out
/// at their defaults; an unknown field is an error, so that a misspelt one is not ignored.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Tolerated average PCA error (equation 3 of the paper): mean absolute trajectory
    /// error over the average edge length. Each cluster takes the smallest basis size N
    /// whose error falls under it.
    pub pca_error: f64,
    /// Number of clusters K (k-means of trajectories, L1 distance).
    pub clusters: usize,
    /// Feature-vector quantisation: step = bounding-box diagonal / 2^bits.
    pub feature_bits: u8,
    /// Quarter bits added to `feature_bits` (step = diagonal / 2^(bits + quarters/4)): the
    /// stream carries the step itself, so rate control may place it between whole bits.
    #[serde(skip_serializing_if = "is_zero", default)]
    pub feature_quarters: i8,
    /// Basis quantisation: the most important basis vector of a cluster is quantised with
    /// step 2^-bits; less important ones with coarser steps in proportion to their
    /// coefficients' spread, so that each contributes alike to the error.
    pub basis_bits: u8,
    /// Quarter bits added to `basis_bits` (each vector's step exponent is in quarter bits).
    #[serde(skip_serializing_if = "is_zero", default)]
    pub basis_quarters: i8,
    /// Basis steps from the rate–distortion optimum instead of the spread rule: vector j of
    /// cluster c gets step δ_c / (√V_c · rms_j) (δ_c the cluster's feature step, V_c its
    /// vertex count, rms_j the RMS of vector j's coefficients; the Lagrangian optimum for
    /// squared error), made 2^(feature bits − basis bits) times that, so the basis bits are an
    /// offset from the optimum. Encoder only: the stream carries every step exponent.
    #[serde(skip_serializing_if = "is_false", default)]
    pub rd_basis_steps: bool,
    /// How each cluster's basis size N_c is chosen (equation 3 by default).
    #[serde(skip_serializing_if = "BasisSize::is_equation3", default)]
    pub basis_size: BasisSize,
    /// Longest segment, in frames; longer clips are cut and coded one segment after another.
    pub segment_frames: usize,
    /// Upper bound on the basis size of any cluster.
    pub max_basis: usize,
    /// Scale each cluster's feature step by its mean edge length (finer where edges are short).
    pub edge_adaptive_steps: bool,
    /// The PCA's metric: 0 for the paper's (the eigenvectors of SᵀS), w > 0 for those of
    /// Sᵀ(I + L)S, L the Laplacian of the cluster's edges weighted (w · l / l_e)² (l the
    /// mean edge length, l_e the edge's). The basis then keeps what edges' lengths see, as
    /// STED does, before what moves a neighbourhood as a whole. Encoder only; rate control
    /// tries it (`RateOptions::edge_metric`), the presets do not.
    #[serde(skip_serializing_if = "is_zero_f64", default)]
    pub edge_metric_weight: f64,
    /// The feature vectors' fit: 0 for the paper's orthogonal projection of each trajectory
    /// onto its cluster's basis, λ > 0 to move them within the basis so that the truncation
    /// error along the cluster's edges, relative to their lengths (what STED sees), weighs λ
    /// times the vertices' own error (`codec::fit`). Encoder only; rate control uses it for
    /// its STED and bpfv targets (`RateOptions::edge_fit`), the presets do not.
    #[serde(skip_serializing_if = "is_zero_f64", default)]
    pub edge_fit_weight: f64,
    /// Run the paper's deblocking on the encoder's own decoded frames and signal, per
    /// frame, where it lowers STED (the DBLK section).
    pub signal_deblocking: bool,
    /// Renumber the vertices of each animated primitive into the order the encoder codes
    /// them (`codec::order`), so the stream's vertex order map costs next to nothing. Not
    /// the codec's doing (it keeps any order it is given): `pipeline::encode` applies it to
    /// the whole primitive (every attribute and the indices) before encoding.
    pub reorder_vertices: bool,
}

/// The largest [`Params::edge_metric_weight`]: beyond it the edges' term is all there is, in
/// 64-bit arithmetic, and the trajectories' own error no longer counts.
pub const MAX_EDGE_METRIC: f64 = 1000.0;

/// The edge metric's weight that rate control tries by default (`RateOptions::edge_metric`;
/// crane at its rate-controlled settings: 4.5% smaller at the same STED, 1, 2, 6, 10 and 16
/// gain less). The presets keep the paper's plain PCA: at the same PCA error the metric
/// spends more bytes for a lower STED, and its largest errors can be larger (0.25 against
/// 0.17 on `tests/integration/hostile_geometry.rs`'s degenerate grid).
pub const DEFAULT_EDGE_METRIC: f64 = 4.0;

/// The largest [`Params::edge_fit_weight`].
pub const MAX_EDGE_FIT: f64 = 1000.0;

/// The feature fit's weight that rate control uses by default (`RateOptions::edge_fit`). At
/// crane's rate-controlled settings in the edge metric it gives the same bytes at a lower STED,
/// worth 6% of the stream at equal STED beyond the metric's 4.5% (λ 30: 0.2% more, for more
/// KG). The presets keep the orthogonal projection: the fit raises KG (there 0.108 → 0.111),
/// which their users may read as the error.
pub const DEFAULT_EDGE_FIT: f64 = 10.0;

/// The rule for the basis size of each cluster. Encoder only: the stream carries every N_c.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub enum BasisSize {
    /// Equation 3: the smallest N whose error is at most `pca_error`, in every cluster alike.
    #[default]
    Equation3,
    /// Equal slope (rate–distortion): vector j of cluster c is kept while its gain λ_j (the
    /// squared error it takes off, V_c · rms_j²) is at least μ times its cost, D = 3F basis
    /// samples at ρ coefficients' bits each and V_c coefficients; μ is where equation 3 at
    /// `pca_error` would end the clusters on average. Equation 3 treats a cluster of 40
    /// vertices like one of 2,000; a vector of the small one costs its basis for few
    /// coefficients. ρ: bits of a basis sample over bits of a coefficient.
    Lagrangian(f64),
}

impl BasisSize {
    fn is_equation3(&self) -> bool {
        *self == BasisSize::Equation3
    }
}

fn is_zero(x: &i8) -> bool {
    *x == 0
}

/// The check of an edge weight ([`Params::edge_metric_weight`], [`Params::edge_fit_weight`] and
/// rate control's own): a number in 0..=`max`; the message names it by `what`.
pub(crate) fn check_weight(what: &str, w: f64, max: f64) -> Result<(), String> {
    if w.is_finite() && (0.0..=max).contains(&w) {
        Ok(())
    } else {
        Err(format!("{what} weight {w} must be a number in 0..={max}"))
    }
}

fn is_zero_f64(x: &f64) -> bool {
    *x == 0.0
}

fn is_false(x: &bool) -> bool {
    !*x
}

/// Named settings for `--quality`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Quality {
    Low,
    Medium,
    High,
}

impl Quality {
    pub fn parse(s: &str) -> Option<Quality> {
        match s {
            "low" => Some(Quality::Low),
            "medium" => Some(Quality::Medium),
            "high" => Some(Quality::High),
            _ => None,
        }
    }
}

impl Params {
    pub fn preset(q: Quality) -> Params {
        let base = Params::default();
        match q {
            Quality::Low => Params { pca_error: 0.06, feature_bits: 9, basis_bits: 9, clusters: 16, ..base },
            Quality::Medium => base,
            Quality::High => Params { pca_error: 0.01, feature_bits: 12, basis_bits: 11, clusters: 24, ..base },
        }
    }

    /// The basis bits, quarters included.
    pub fn basis_step_bits(&self) -> f64 {
        self.basis_bits as f64 + self.basis_quarters as f64 / 4.0
    }

    /// The feature step's bits, quarters included.
    pub fn feature_step_bits(&self) -> f64 {
        self.feature_bits as f64 + self.feature_quarters as f64 / 4.0
    }
}

impl Default for Params {
    fn default() -> Self {
        Params {
            pca_error: 0.02,
            clusters: 24,
            feature_bits: 11,
            feature_quarters: 0,
            basis_bits: 11,
            basis_quarters: 0,
            rd_basis_steps: false,
            basis_size: BasisSize::Equation3,
            segment_frames: 256,
            max_basis: 200,
            edge_adaptive_steps: true,
            edge_metric_weight: 0.0,
            edge_fit_weight: 0.0,
            signal_deblocking: true,
            reorder_vertices: false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// What a report writes reads back as the same settings, with the fields it leaves out at
    /// their defaults and those it writes only when set (quarters, the step rule, the sizes).
    #[test]
    fn json_reads_back_what_reports_write() {
        let plain = Params::preset(Quality::Medium);
        let rich = Params { feature_quarters: 2, basis_quarters: -1, rd_basis_steps: true, basis_size: BasisSize::Lagrangian(1.0), ..plain.clone() };
        for p in [plain, rich] {
            let text = serde_json::to_string(&p).unwrap();
            assert_eq!(serde_json::from_str::<Params>(&text).unwrap(), p, "{text}");
        }
        assert!(serde_json::from_str::<Params>(r#"{"pca_error": 0.01}"#).is_err());
    }
}
