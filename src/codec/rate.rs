//! Rate control: the encoder settings that meet a target bpfv, STED or KG best.
//!
//! For a *shape* (clusters K, feature bits, basis bits) the PCA error threshold is the
//! continuous knob: a larger one makes the stream smaller and the errors larger, so the
//! best point of a shape sits where the target is just met, and a secant search on
//! ln(error) against the log of the targeted measure finds it in a few encodes. The search
//! first steps the feature bits from 11 until the target lies within the error's range,
//! then refines the shape move by move (where the bases outweigh the coefficients, basis
//! sizes at equal slope first; feature bits ± 1, K doubled or halved, basis bits
//! ± 1; then ½ bits, which the stream carries as well as whole ones), solving for the error
//! again after each move and keeping a move when it does better. Then *shifts* that want
//! other bits (K ×4/3 and ×0.75, the rate–distortion basis step rule; the rule first, and a
//! larger budget, where the bases are heavy): each is judged after
//! its ¼ bits are solved again from where it lands; then ¼ bits at the best shape, and a
//! polish of the best trial's error toward the boundary. A solve stops early at a trial
//! that, carried to the target's boundary, cannot beat the best. Clustering and PCA depend
//! on K only ([`Analysis`]): a move of the bits and every step of the error redo only
//! truncation, quantisation, coding and measurement, and a step whose error takes the basis
//! sizes of an earlier trial at the same bits takes that trial's figures instead (the same
//! stream).
//!
//! Every trial is measured as the decoder will show it: decoded, deblocked the decoder's
//! default way ([`super::signal::default_mode`]), against the original.

use super::encoder::{prepare, Analysis, Encoded, Prepared};
use super::params::{check_weight, DEFAULT_EDGE_FIT, DEFAULT_EDGE_METRIC, MAX_EDGE_FIT, MAX_EDGE_METRIC};
use super::{BasisSize, CodecError, Params};
use crate::animation::Animation;
use crate::deblock::DeblockParams;
use crate::metrics::{self, MetricsError, StedContext, StedParams};
use serde::Serialize;

/// What to aim at.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(tag = "kind", content = "value", rename_all = "lowercase")]
pub enum Target {
    /// The lowest STED whose stream bpfv is at most this.
    Bpfv(f64),
    /// The smallest stream whose STED is at most this.
    Sted(f64),
    /// The smallest stream whose KG error is at most this.
    Kg(f64),
}

impl Target {
    fn name(&self) -> &'static str {
        match self {
            Target::Bpfv(_) => "bpfv",
            Target::Sted(_) => "STED",
            Target::Kg(_) => "KG",
        }
    }

    fn value(&self) -> f64 {
        match *self {
            Target::Bpfv(x) | Target::Sted(x) | Target::Kg(x) => x,
        }
    }
}

/// The search's inputs besides the animation.
#[derive(Clone, Debug)]
pub struct RateOptions {
    pub target: Target,
    /// KG bound that the bpfv and STED targets keep (STED is nearly blind to a smooth drift
    /// of a whole cluster); `None` for none. Ignored by the KG target.
    pub max_kg: Option<f64>,
    /// Segment length, basis bound, step rule and signalling are taken from here; the
    /// cluster count too when `fixed_clusters`, else it is the first shape's.
    pub base: Params,
    pub fixed_clusters: bool,
    /// The weight of the PCA's edge metric ([`Params::edge_metric_weight`]) that the search
    /// tries as its last shift; 0 for the plain PCA only. The base's own weight is not read.
    pub edge_metric: f64,
    /// The feature fit's weight ([`Params::edge_fit_weight`]) of every trial when the target
    /// is STED or bpfv; 0 for the orthogonal projection. The KG target never fits (the fit
    /// trades the vertices' error for the edges'). The base's own weight is not read.
    pub edge_fit: f64,
    /// Told after each trial (a progress display); the search does not depend on it.
    pub progress: Option<Progress>,
}

/// A search's state after one of its trials, for [`Progress`].
#[derive(Clone, Debug)]
pub struct TrialProgress<'t> {
    /// Trials made, and the budget spent (trials plus analyses) against the budget.
    pub trials: usize,
    pub spent: usize,
    pub budget: usize,
    /// The smallest stream that meets the target so far, in bytes.
    pub best_bytes: Option<usize>,
    /// The move that made the trial.
    pub stage: &'t str,
}

/// The callback of [`RateOptions::progress`].
#[derive(Clone)]
pub struct Progress(pub std::sync::Arc<dyn Fn(&TrialProgress) + Send + Sync>);

impl std::fmt::Debug for Progress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Progress(..)")
    }
}

impl RateOptions {
    pub fn new(target: Target) -> Self {
        RateOptions {
            target,
            max_kg: Some(DEFAULT_MAX_KG),
            base: Params::default(),
            fixed_clusters: false,
            edge_metric: DEFAULT_EDGE_METRIC,
            edge_fit: DEFAULT_EDGE_FIT,
            progress: None,
        }
    }
}

/// The KG bound of the bpfv and STED targets unless the caller says otherwise.
pub const DEFAULT_MAX_KG: f64 = 1.0;

/// One encode the search measured.
#[derive(Clone, Debug, Serialize)]
pub struct Trial {
    pub params: Params,
    /// Which part of the search tried it (`"feature bits"` while the first shape's bits are
    /// found, else the move).
    pub stage: String,
    pub bytes: usize,
    pub bpfv: f64,
    pub sted: f64,
    pub kg: f64,
    /// Meets the target and the KG bound.
    pub feasible: bool,
}

/// What the search found.
pub struct RateOutcome {
    /// The chosen stream: the same bytes as `codec::encode` with `params`.
    pub encoded: Encoded,
    pub params: Params,
    pub trials: Vec<Trial>,
    /// Index of the chosen trial.
    pub chosen: usize,
    /// Indices of the trials on the rate–distortion frontier (no other trial within the KG
    /// bound is both smaller and no worse in the targeted error), by size.
    pub frontier: Vec<usize>,
    /// Why the chosen trial was chosen, in one sentence.
    pub reason: String,
}

/// Why the search failed.
#[derive(Debug, thiserror::Error)]
pub enum RateError {
    #[error(transparent)]
    Codec(#[from] CodecError),
    #[error("measuring a trial: {0}")]
    Metrics(#[from] MetricsError),
    #[error("target {what} {target} cannot be reached: {detail}")]
    Unreachable {
        what: &'static str,
        target: f64,
        /// The reachable value nearest the target, in the target's unit.
        nearest: f64,
        detail: String,
    },
    #[error("invalid target: {0}")]
    InvalidTarget(String),
}

/// Range of the PCA error the search moves in (equation 3, in mean edge lengths).
const ERROR_MIN: f64 = 1e-4;
const ERROR_MAX: f64 = 2.0;
/// Feature bits the search moves in, in quarter bits.
const BITS_MIN: i32 = 4 * 4;
const BITS_MAX: i32 = 18 * 4;
/// Basis bits minus feature bits, in quarter bits.
const DELTA_MIN: i32 = -4 * 4;
const DELTA_MAX: i32 = 3 * 4;
/// Steps along the PCA error for one shape at most.
const ERROR_STEPS: usize = 5;
/// The largest factor one secant step moves the PCA error by, before a bracket exists. At ×8
/// the first solve's third trial on crane went to 0.00057 (a 561 KB stream, the search's
/// memory peak, its f64 bases and projectors); at ×4 the four files' streams are the same
/// (pcow's 343 B smaller) and crane's rate control peaks 3–6 MiB lower (eleventh round).
const MAX_STEP: f64 = 4.0;
/// A measure whose slope against the error falls under this fraction of the first guess
/// is saturating (the other bits bound it): the error alone will not reach the target.
const SATURATION: f64 = 0.35;
/// The search's budget, in trials; a clustering and PCA for another cluster count costs
/// [`ANALYSIS_COST`] trials (about its time against a trial's).
const MAX_TRIALS: usize = 44;
const ANALYSIS_COST: usize = 2;
/// Trials more where the bases outweigh the coefficients, for the two moves only such files
/// make: the equal-slope sizes (4–5 trials on pcow) and the rate–distortion rule's shift with
/// its ¼ bits (about 10). Without them pcow's budget ran out before the rule (172,313 B
/// against 169,654 with it, in the round that added them).
const HEAVY_TRIALS: usize = 14;
/// Close enough: the targeted measure within this fraction under the target.
const TOLERANCE: f64 = 0.012;
/// A shape's solve stops at a feasible trial this near the boundary (ln units) that does no
/// better than the best trial so far.
const NEAR: f64 = 0.05;
/// A move must win by this fraction to be kept (below it, trial noise decides).
const MIN_GAIN: f64 = 0.003;
/// Feasibility keeps this relative margin under an error target, so that the figures of
/// the stored file (accessors re-rounded to float32) still meet it.
const ERROR_MARGIN: f64 = 1e-4;
/// First guesses of d ln(measure) / d ln(PCA error).
const SLOPE_BPFV: f64 = -0.25;
const SLOPE_ERROR: f64 = 0.45;
/// First guesses of d ln(objective) / d ln(targeted measure) along the PCA error: of bytes
/// against STED or KG, of STED against bpfv.
const ELASTICITY_ERROR: f64 = -0.3;
const ELASTICITY_BPFV: f64 = -3.0;
/// A solve stops at a trial whose objective, carried to the target's boundary along that
/// elasticity (made this much more favourable), is no better than the incumbent's (within
/// `Search::slack`); from the infeasible side carried this far (ln units) at most, beyond
/// which only a trial already worse stops it.
const ELASTICITY_DOUBT: f64 = 1.5;
const PREDICT_REACH: f64 = 0.1;
/// A shift of the cluster count or the step rule is solved again for its bits when it lands
/// within this fraction of the best.
const SHIFT_SLACK: f64 = 0.015;
/// Trials past the budget that move the best one's error closer to the boundary, aiming
/// this far (ln units) inside it.
const POLISH_STEPS: usize = 2;
const POLISH_AIM: f64 = 0.002;
/// The rate–distortion rule's first offset from its optimum, in quarter bits.
const RD_OFFSET: i32 = -8;
/// Trials (an analysis counted as [`ANALYSIS_COST`]) the edge metric's shift may spend beyond
/// the budget: its solve and its quarter bits.
const METRIC_TRIALS: usize = ANALYSIS_COST + 12;
/// Bits of a basis sample over bits of a coefficient for the equal-slope basis sizes (pcow's
/// grid: ρ 0.77, 1 and 2 within 0.1%).
const SIZES_RHO: f64 = 1.0;
/// The equal-slope sizes spend the basis where it pays, so the same STED comes at a larger PCA
/// error: their move's solve starts from the best's error times this (pcow, K 24, 13 / 13
/// bits: 0.00550 against equation 3's 0.00321 at the target).
const SIZES_AIM: f64 = 1.7;

/// Everything but the PCA error: the search solves for the error with these fixed.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Shape {
    clusters: usize,
    /// Feature bits, in quarter bits (the stream carries the step itself).
    feature_q: i32,
    /// Basis bits minus feature bits, in quarter bits.
    delta_q: i32,
    /// The rate–distortion basis step rule ([`Params::rd_basis_steps`]), where `delta_q` is
    /// the offset from the optimum.
    rd: bool,
    /// Basis sizes at equal slope ([`BasisSize::Lagrangian`]) instead of equation 3.
    sizes: bool,
    /// The PCA in the edge metric (the base's [`Params::edge_metric_weight`]) rather than the plain one.
    metric: bool,
}

impl Shape {
    fn params(&self, pca_error: f64, base: &Params) -> Params {
        let basis_q = (self.feature_q + self.delta_q).clamp(4, 96);
        Params {
            pca_error,
            clusters: self.clusters,
            feature_bits: self.feature_q.div_euclid(4) as u8,
            feature_quarters: self.feature_q.rem_euclid(4) as i8,
            basis_bits: basis_q.div_euclid(4) as u8,
            basis_quarters: basis_q.rem_euclid(4) as i8,
            rd_basis_steps: self.rd || base.rd_basis_steps,
            basis_size: if self.sizes { BasisSize::Lagrangian(SIZES_RHO) } else { base.basis_size },
            edge_metric_weight: self.metric_weight(base),
            ..base.clone()
        }
    }

    /// The base's weight in the edge metric, 0 for the plain PCA.
    fn metric_weight(&self, base: &Params) -> f64 {
        if self.metric { base.edge_metric_weight } else { 0.0 }
    }
}

/// The PCA error that the quality presets pair with `feature_bits`, from which the search
/// starts: halved with each extra bit.
pub fn paired_error(feature_bits: u8) -> f64 {
    0.02 * (11.0 - feature_bits as f64).exp2()
}

/// The figures of one encode as the decoder shows them.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Measured {
    pub bpfv: f64,
    pub sted: f64,
    pub kg: f64,
}

/// Encodes with `params` (which `analysis` must serve) and measures the stream decoded and
/// deblocked the decoder's default way, against `anim` (the animation `analysis` was made
/// from; `context` its STED context).
pub fn evaluate(analysis: &Analysis, anim: &Animation, context: &StedContext, params: &Params) -> Result<(Encoded, Measured), RateError> {
    use super::signal::DecodedFrames;
    let (encoded, parts) = analysis.finish_decoded(params, Some(context))?;
    let parts = match parts {
        Some(p) => p,
        None => super::decode_parts(&encoded.bytes)?,
    };
    // The decoded frames a window at a time, deblocked and measured as they come (not all of
    // them held beside the input and the analyses).
    let d = &parts.decoded;
    let deblock_err = |e: crate::deblock::DeblockError| CodecError::invalid_input(format!("deblocking: {e}"));
    let deblocker = super::signal::FrameDeblocker::new(d, &parts, super::signal::default_mode(d), &DeblockParams::default()).map_err(deblock_err)?;
    let mut sums = metrics::FrameByFrame::new(anim, context, &d.animation)?;
    DecodedFrames::for_each_window(&parts, |range, window| {
        deblocker.apply_window(range.start, window).map_err(deblock_err)?;
        sums.add_window(window)?;
        Ok::<(), RateError>(())
    })?;
    let m = sums.finish()?;
    let bpfv = metrics::bpfv(encoded.bytes.len(), anim.vertex_count, anim.frame_count);
    Ok((encoded, Measured { bpfv, sted: m.sted.sted, kg: m.kg }))
}

/// Whether two parameter sets differ at most in the PCA error.
fn same_but_error(a: &Params, b: &Params) -> bool {
    Params { pca_error: 0.0, ..a.clone() } == Params { pca_error: 0.0, ..b.clone() }
}

/// Finds the settings that meet `options.target` best.
pub fn search(anim: &Animation, options: &RateOptions) -> Result<RateOutcome, RateError> {
    // A search runs 10⁵ or more short parallel loops (the fit's most of all: on pcow, ~235 per
    // cluster and trial). Started from a thread outside rayon's pool, each one is handed to a
    // worker while the caller sleeps: two context switches apiece, 6 of pcow's 37 CPU-seconds
    // in the kernel. On a worker they are joins. (In a pool already, this runs in place.)
    rayon::scope(|_| search_on_worker(anim, options))
}

fn search_on_worker(anim: &Animation, options: &RateOptions) -> Result<RateOutcome, RateError> {
    let t = options.target.value();
    if !t.is_finite() || t < 0.0 {
        return Err(RateError::InvalidTarget(format!("{} {t} must be a finite number ≥ 0", options.target.name())));
    }
    if let Some(m) = options.max_kg {
        if !(m.is_finite() && m > 0.0) {
            return Err(RateError::InvalidTarget(format!("KG bound {m} must be a finite number > 0")));
        }
    }
    let (w, fit) = (options.edge_metric, options.edge_fit);
    check_weight("edge metric", w, MAX_EDGE_METRIC).map_err(RateError::InvalidTarget)?;
    check_weight("edge fit", fit, MAX_EDGE_FIT).map_err(RateError::InvalidTarget)?;
    let fit = if matches!(options.target, Target::Kg(_)) { 0.0 } else { fit };
    // The shapes in the metric take the weight from the base (the others 0); every trial the fit's.
    let options = &RateOptions { base: Params { edge_metric_weight: w, edge_fit_weight: fit, ..options.base.clone() }, ..options.clone() };
    let prepared = prepare(anim)?;
    let context = StedContext::new(anim, &StedParams::default())?;
    let mut s = Search {
        anim,
        options,
        prepared: &prepared,
        context: &context,
        analyses: Vec::new(),
        analysed: Vec::new(),
        keep: None,
        trials: Vec::new(),
        encoded: Vec::new(),
        sizes: Vec::new(),
        solved: Vec::new(),
        slope: None,
        incumbent: None,
        slack: 0.0,
        pinned: None,
        elasticity: None,
        budget: MAX_TRIALS,
    };
    s.run()
}

/// A move of the shape: its name (a trial's stage) and where it goes from a shape, if anywhere.
type Move = (&'static str, Box<dyn Fn(Shape) -> Option<Shape>>);

/// Which way a shape's feature bits should move when no PCA error meets the target.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Side {
    NeedsFiner,
    NeedsCoarser,
    Unknown,
}

struct Search<'s, 'a> {
    anim: &'a Animation,
    options: &'s RateOptions,
    prepared: &'s Prepared<'a>,
    context: &'s StedContext<'a>,
    /// The analyses held: the best shape's cluster count's (without spare directions) and the
    /// one being tried (an analysis holds the clusters and their PCA: holding one per cluster
    /// count tried raised the search's peak by that much each).
    analyses: Vec<Analysis<'s, 'a>>,
    /// Every cluster count and PCA metric analysed so far (the budget counts each once, held or not).
    analysed: Vec<(usize, bool)>,
    /// The cluster count and metric of the best trial so far, whose analysis is kept.
    keep: Option<(usize, bool)>,
    trials: Vec<Trial>,
    /// Per trial, its stream while it can still be chosen (feasible trials only).
    encoded: Vec<Option<Encoded>>,
    /// Per trial, the basis sizes its stream took (per segment, per cluster).
    sizes: Vec<Vec<Vec<usize>>>,
    /// Shapes already solved for (a move back to one is not tried again).
    solved: Vec<Shape>,
    /// The last slope of ln(measure) against ln(error) measured.
    slope: Option<f64>,
    /// The best trial so far, once the moves begin.
    incumbent: Option<usize>,
    /// How much worse than the incumbent a solve may end and still be worth finishing (a
    /// shift of the cluster count or the step rule, whose bits are solved again after).
    slack: f64,
    /// A trial whose stream is held besides the best one's (the best of all while the bits of
    /// a shift are solved again).
    pinned: Option<usize>,
    /// d ln(objective) / d ln(targeted measure) along the PCA error, as last measured.
    elasticity: Option<f64>,
    /// Trials the search may spend ([`MAX_TRIALS`], more where the bases are heavy).
    budget: usize,
}

impl<'s, 'a> Search<'s, 'a> {
    fn run(&mut self) -> Result<RateOutcome, RateError> {
        let base = &self.options.base;
        let mut shape = Shape { clusters: base.clusters, feature_q: 4 * 11, delta_q: 0, rd: false, sizes: false, metric: false };
        let mut error = paired_error(11);
        // First the feature bits: step them until the target lies inside the PCA error's
        // range, solving for the error at each.
        let mut best = None;
        let mut tried_bits = Vec::new();
        while best.is_none() && self.spent() < self.budget {
            tried_bits.push(shape.feature_q);
            let (found, side) = self.solve(shape, error, "feature bits")?;
            if let Some(i) = found {
                best = found;
                self.keep = Some((shape.clusters, shape.metric));
                self.keep_stream(i);
                break;
            }
            // Not reachable with these bits: finer bits for an error target, coarser for bpfv.
            let step = match side {
                Side::NeedsFiner => 4,
                Side::NeedsCoarser => -4,
                Side::Unknown => break,
            };
            let next = shape.feature_q + step;
            if !(BITS_MIN..=BITS_MAX).contains(&next) || tried_bits.contains(&next) {
                break;
            }
            error = paired_error((next / 4) as u8);
            shape.feature_q = next;
        }
        if let Some(mut b) = best {
            // Then the shape, move by move, each with the PCA error solved again; a kept
            // move is tried again in the same direction, and the passes repeat while they
            // gain. Whole bits and cluster counts ×2 first, then the steps between them
            // (the stream carries every step, so quarter bits cost nothing on the wire).
            let most = (super::MAX_CLUSTERS as usize).min(self.anim.vertex_count.max(1));
            let fixed_clusters = self.options.fixed_clusters;
            let features = |name: &'static str, d: i32| -> Move {
                (name, Box::new(move |s: Shape| (BITS_MIN..=BITS_MAX).contains(&(s.feature_q + d)).then_some(Shape { feature_q: s.feature_q + d, ..s })))
            };
            let basis = |name: &'static str, d: i32| -> Move {
                (name, Box::new(move |s: Shape| (DELTA_MIN..=DELTA_MAX).contains(&(s.delta_q + d)).then_some(Shape { delta_q: s.delta_q + d, ..s })))
            };
            // K → ⌊K · num / den⌉, when that is another count within the bounds.
            let clusters = |name: &'static str, num: usize, den: usize| -> Move {
                (
                    name,
                    Box::new(move |s: Shape| {
                        let k = (s.clusters * num + den / 2) / den;
                        (!fixed_clusters && k != s.clusters && (2..=most).contains(&k)).then_some(Shape { clusters: k, ..s })
                    }),
                )
            };
            let mut coarse: Vec<Move> = vec![
                features("feature bits +1", 4),
                features("feature bits −1", -4),
                clusters("clusters ×2", 2, 1),
                clusters("clusters ×0.5", 1, 2),
                basis("basis bits −1", -4),
                basis("basis bits +1", 4),
            ];
            // Every cluster pays for its own basis: where the bases already outweigh the
            // coefficients (few vertices against many frames), fewer clusters are tried first of
            // all moves, before the budget runs out.
            let sections = &self.encoded[b].as_ref().ok_or_else(|| CodecError::invalid_input("rate control: internal: the best trial's stream is gone"))?.report.sections;
            let basis_heavy = sections.basis > sections.features;
            if basis_heavy {
                self.budget += HEAVY_TRIALS;
                let halve = coarse.remove(3);
                coarse.insert(0, halve);
                // There, too, a small cluster's vector costs its basis for few coefficients:
                // basis sizes at equal slope, first (pcow's grid: 2–4% at the same bits).
                coarse.insert(0, ("equal-slope basis sizes", Box::new(|s: Shape| (!s.sizes).then_some(Shape { sizes: true, ..s }))));
            }
            // Between whole bits, the feature step moves alone (the basis bits stay): a
            // coarser feature step wants the basis no coarser.
            let features_alone = |name: &'static str, d: i32| -> Move {
                (
                    name,
                    Box::new(move |s: Shape| {
                        ((BITS_MIN..=BITS_MAX).contains(&(s.feature_q + d)) && (DELTA_MIN..=DELTA_MAX).contains(&(s.delta_q - d)))
                            .then_some(Shape { feature_q: s.feature_q + d, delta_q: s.delta_q - d, ..s })
                    }),
                )
            };
            let halves: Vec<Move> = vec![
                features_alone("feature bits −½", -2),
                features_alone("feature bits +½", 2),
                basis("basis bits +½", 2),
                basis("basis bits −½", -2),
            ];
            let quarter_moves: Vec<Move> = vec![
                features_alone("feature bits −¼", -1),
                features_alone("feature bits +¼", 1),
                basis("basis bits +¼", 1),
                basis("basis bits −¼", -1),
            ];
            (shape, b) = self.refine(shape, b, &coarse)?;
            (shape, b) = self.refine(shape, b, &halves)?;
            // Another cluster count, or the other basis step rule, wants other bits: such a
            // move is judged after its quarter bits are solved again from where it lands.
            // Then the rate–distortion rule, two basis bits coarser than its optimum (where the
            // grids of horse-gallop and pcow have their best offsets).
            let mut shifts: Vec<Move> = vec![
                clusters("clusters ×4/3", 4, 3),
                clusters("clusters ×0.75", 3, 4),
                ("rate–distortion basis steps", Box::new(|s: Shape| (!s.rd).then_some(Shape { rd: true, delta_q: RD_OFFSET, ..s }))),
            ];
            // The PCA in the edge metric, last and outside the budget: it gains where the
            // coefficients dominate (crane, samba: 3–4%), not on horse-gallop or pcow, whose
            // searches from the start in it ended 1% larger; so the search keeps the plain
            // PCA's path and its trials, and takes the metric only where it does better there.
            // Where the bases outweigh the coefficients the rule's coarser basis pays most (pcow's
            // grid: −3.4% with equal-slope sizes), and a K shift costs an analysis: the rule first.
            if basis_heavy {
                shifts.rotate_right(1);
            }
            if base.edge_metric_weight > 0.0 {
                shifts.push(("PCA in the edge metric", Box::new(|s: Shape| (!s.metric).then_some(Shape { metric: true, ..s }))));
            }
            // One step each (a second K ×4/3 on horse-gallop, 32 → 43, cost an analysis and
            // two trials for nothing, and left the rule's solve without budget).
            for (name, step) in shifts.iter() {
                let Some(candidate) = step(shape) else { continue };
                let free = candidate.metric && !shape.metric;
                if (self.spent() >= self.budget && !free) || self.solved.contains(&candidate) {
                    continue;
                }
                let (spent_before, budget_before) = (self.spent(), self.budget);
                if free {
                    self.budget += METRIC_TRIALS;
                }
                self.incumbent = Some(b);
                self.slack = SHIFT_SLACK;
                let landed = self.solve(candidate, self.trials[b].params.pca_error, name)?.0;
                self.slack = 0.0;
                // Within reach of the best: its bits solved again, holding the best's stream.
                if let Some(c) = landed.filter(|&c| self.better(c, b, -SHIFT_SLACK)) {
                    self.pinned = Some(b);
                    let (s2, c2) = self.refine(candidate, c, &quarter_moves)?;
                    self.pinned = None;
                    if self.better(c2, b, MIN_GAIN) {
                        (shape, b) = (s2, c2);
                    }
                }
                self.keep = Some((shape.clusters, shape.metric));
                self.keep_stream(b);
                if free {
                    // What it spent is not taken from the moves after it.
                    self.budget = budget_before + (self.spent() - spent_before);
                }
            }
            (shape, b) = self.refine(shape, b, &quarter_moves)?;
            b = self.polish(shape, b)?;
            best = Some(b);
        }
        let chosen = match best {
            Some(i) => i,
            None => return Err(self.unreachable()),
        };
        let frontier = self.frontier();
        let reason = self.reason(chosen);
        let params = self.trials[chosen].params.clone();
        let encoded = self.encoded.swap_remove(chosen).ok_or_else(|| CodecError::invalid_input("rate control: internal: the chosen trial's stream is gone"))?;
        Ok(RateOutcome { encoded, params, trials: std::mem::take(&mut self.trials), chosen, frontier, reason })
    }

    /// Tries `moves` from `shape` (whose best trial is `b`), each with the PCA error solved
    /// again; a kept move is tried again in the same direction, and the passes repeat while
    /// they gain. Returns the best shape and its best trial.
    fn refine(&mut self, mut shape: Shape, mut b: usize, moves: &[Move]) -> Result<(Shape, usize), RateError> {
        let mut improved = true;
        while improved && self.spent() < self.budget {
            improved = false;
            for (name, step) in moves.iter() {
                while let Some(candidate) = step(shape) {
                    if self.spent() >= self.budget || self.solved.contains(&candidate) {
                        break;
                    }
                    // Warm start: one feature bit more or less pairs with twice or half the error.
                    self.incumbent = Some(b);
                    let mut e = self.trials[b].params.pca_error * ((candidate.feature_q - shape.feature_q) as f64 / 4.0).exp2();
                    if candidate.sizes && !shape.sizes {
                        e *= SIZES_AIM;
                    }
                    let won = self.solve(candidate, e, name)?.0.filter(|&i| self.better(i, b, MIN_GAIN));
                    if let Some(i) = won {
                        b = i;
                        shape = candidate;
                        self.keep = Some((shape.clusters, shape.metric));
                        improved = true;
                    }
                    self.keep_stream(b);
                    if won.is_none() {
                        break;
                    }
                }
            }
        }
        Ok((shape, b))
    }

    /// Moves the PCA error of the best trial `b` (of `shape`) closer to the target's boundary
    /// (its solve stops anywhere within [`TOLERANCE`]), on trials beyond the budget: the same
    /// shape, so any gain is kept.
    fn polish(&mut self, shape: Shape, mut b: usize) -> Result<usize, RateError> {
        let same = |t: &Trial, p: &Params| Params { pca_error: p.pca_error, ..t.params.clone() } == *p;
        self.incumbent = None;
        for _ in 0..POLISH_STEPS {
            let p = self.trials[b].params.clone();
            let (xa, ha) = (p.pca_error.ln(), self.excess(&self.trials[b]));
            if ha > -POLISH_AIM {
                break;
            }
            // The nearest infeasible trial of the same shape at a larger error, if any.
            let over = (0..self.trials.len())
                .filter(|&i| !self.trials[i].feasible && same(&self.trials[i], &p) && self.trials[i].params.pca_error > p.pca_error)
                .min_by(|&i, &j| self.trials[i].params.pca_error.total_cmp(&self.trials[j].params.pca_error));
            let x = match over {
                Some(o) => {
                    let (xb, hb) = (self.trials[o].params.pca_error.ln(), self.excess(&self.trials[o]));
                    if xb - xa < 0.005 {
                        break;
                    }
                    let t = xa - (ha + POLISH_AIM) * (xb - xa) / (hb - ha);
                    t.clamp(xa + 0.1 * (xb - xa), xb - 0.1 * (xb - xa))
                }
                None => {
                    let guess = if matches!(self.options.target, Target::Bpfv(_)) { SLOPE_BPFV } else { SLOPE_ERROR };
                    xa - (ha + POLISH_AIM) / self.slope.unwrap_or(guess)
                }
            };
            let i = self.trial(shape, x.exp(), "polish")?;
            if self.trials[i].feasible && self.better(i, b, 0.0) {
                b = i;
                self.keep_stream(b);
            }
        }
        Ok(b)
    }

    /// Drops every trial's stream but the best one's: only it can still be chosen (a move is
    /// kept only when it beats the best), and each stream is the size of the output, so
    /// holding them all grew the search's memory with its budget.
    fn keep_stream(&mut self, best: usize) {
        let pinned = self.pinned;
        for (i, e) in self.encoded.iter_mut().enumerate() {
            if i != best && Some(i) != pinned {
                *e = None;
            }
        }
    }

    /// Whether the trial meets the target and the KG bound.
    fn feasible(&self, bpfv: f64, sted: f64, kg: f64) -> bool {
        match self.options.target {
            Target::Bpfv(b) => bpfv <= b && self.within_kg_bound(kg),
            Target::Sted(s) => sted <= s * (1.0 - ERROR_MARGIN) && self.within_kg_bound(kg),
            Target::Kg(g) => kg <= g * (1.0 - ERROR_MARGIN),
        }
    }

    /// How far a trial is from the boundary of the target, in ln units: ≤ 0 when the
    /// target part is met. Falls as the PCA error grows for bpfv, rises for the error targets.
    fn excess(&self, t: &Trial) -> f64 {
        let ln = |x: f64, y: f64| (x.max(1e-300) / y.max(1e-300)).ln();
        match self.options.target {
            Target::Bpfv(b) => ln(t.bpfv, b),
            Target::Sted(s) => {
                let e = ln(t.sted, s * (1.0 - ERROR_MARGIN));
                self.options.max_kg.map_or(e, |m| e.max(ln(t.kg, m)))
            }
            Target::Kg(g) => ln(t.kg, g * (1.0 - ERROR_MARGIN)),
        }
    }

    /// `a` does better than `b` by more than `gain` (both feasible).
    fn better(&self, a: usize, b: usize, gain: f64) -> bool {
        let (x, y) = (&self.trials[a], &self.trials[b]);
        match self.options.target {
            Target::Bpfv(_) => x.sted < y.sted * (1.0 - gain),
            Target::Sted(_) | Target::Kg(_) => (x.bytes as f64) < y.bytes as f64 * (1.0 - gain),
        }
    }

    /// The best feasible trial among `indices`.
    fn best_of(&self, indices: impl IntoIterator<Item = usize>) -> Option<usize> {
        let mut best: Option<usize> = None;
        for i in indices.into_iter().filter(|&i| self.trials[i].feasible) {
            if best.map_or(true, |b| self.better(i, b, 0.0)) {
                best = Some(i);
            }
        }
        best
    }

    /// Within the KG bound that the bpfv and STED targets keep.
    fn within_kg_bound(&self, kg: f64) -> bool {
        self.options.max_kg.map_or(true, |m| kg <= m)
    }

    /// The budget spent: trials, and the analyses beyond the first.
    fn spent(&self) -> usize {
        self.trials.len() + ANALYSIS_COST * self.analysed.len().saturating_sub(1)
    }

    /// The analysis for `clusters`, made for PCA errors around `pca_error` if it is not held.
    fn analysis(&mut self, shape: Shape, pca_error: f64) -> usize {
        let base = &self.options.base;
        let clusters = shape.clusters;
        let p = Params { clusters, pca_error, edge_metric_weight: shape.metric_weight(base), ..base.clone() };
        if let Some(i) = self.analyses.iter().position(|a| a.serves(&p)) {
            return i;
        }
        // Only the best shape's analysis is held beside the new one (a move back to another
        // cluster count analyses it again: the same analysis, since it depends on the
        // animation and the parameters only).
        if let Some((k, metric)) = self.keep {
            let kept = Params { clusters: k, edge_metric_weight: Shape { metric, ..shape }.metric_weight(base), ..base.clone() };
            self.analyses.retain(|a| a.serves(&kept));
            self.analyses.iter().for_each(|a| a.release_spare());
        }
        let prepared: &'s Prepared<'a> = self.prepared;
        self.analyses.push(prepared.analyse(&p));
        if !self.analysed.contains(&(clusters, shape.metric)) {
            self.analysed.push((clusters, shape.metric));
        }
        self.analyses.len() - 1
    }

    /// Encodes and measures one point.
    fn trial(&mut self, shape: Shape, pca_error: f64, stage: &str) -> Result<usize, RateError> {
        let params = shape.params(pca_error.clamp(ERROR_MIN, ERROR_MAX), &self.options.base);
        if let Some(i) = self.trials.iter().position(|t| t.params == params) {
            return Ok(i);
        }
        let a = self.analysis(shape, params.pca_error);
        // A PCA error that takes the basis sizes an earlier trial's took (its other settings
        // the same) codes that trial's stream: its figures are taken, not encoded and measured
        // again (pcow: 8 of 67 trials), where its stream is still held if it can be chosen.
        let known = self.analyses[a].known_basis_sizes(&params);
        let same = known.as_ref().and_then(|k| {
            (0..self.trials.len()).find(|&j| {
                self.sizes[j] == *k && same_but_error(&self.trials[j].params, &params) && (!self.trials[j].feasible || self.encoded[j].is_some())
            })
        });
        let (bytes, m, encoded, sizes) = match same {
            Some(j) => {
                let t = &self.trials[j];
                (t.bytes, Measured { bpfv: t.bpfv, sted: t.sted, kg: t.kg }, self.encoded[j].clone(), self.sizes[j].clone())
            }
            None => {
                let (encoded, m) = evaluate(&self.analyses[a], self.anim, self.context, &params)?;
                let sizes = encoded.report.basis_sizes.clone();
                debug_assert!(known.as_ref().map_or(true, |k| *k == sizes), "known basis sizes {known:?} against those taken {sizes:?}");
                (encoded.bytes.len(), m, Some(encoded), sizes)
            }
        };
        let (bpfv, sted, kg) = (m.bpfv, m.sted, m.kg);
        let feasible = self.feasible(bpfv, sted, kg);
        self.trials.push(Trial { params, stage: stage.to_string(), bytes, bpfv, sted, kg, feasible });
        // An infeasible trial is never chosen: its stream is not kept.
        self.encoded.push(encoded.filter(|_| feasible));
        self.sizes.push(sizes);
        if let Some(p) = &self.options.progress {
            let best_bytes = self.trials.iter().filter(|t| t.feasible).map(|t| t.bytes).min();
            (p.0)(&TrialProgress { trials: self.trials.len(), spent: self.spent(), budget: self.budget, best_bytes, stage });
        }
        Ok(self.trials.len() - 1)
    }

    /// Solves for the PCA error of one shape, from `e0`, by a secant search on
    /// x = ln(error) against the excess; returns the shape's best feasible trial or, when
    /// none is, which way the feature bits should go.
    fn solve(&mut self, shape: Shape, e0: f64, stage: &str) -> Result<(Option<usize>, Side), RateError> {
        self.solved.push(shape);
        // A larger error makes the stream smaller and the errors larger: the excess falls
        // with x for the bpfv target and rises for the error targets.
        let falling = matches!(self.options.target, Target::Bpfv(_));
        let guess = if falling { SLOPE_BPFV } else { SLOPE_ERROR };
        // Where the bits should go when the error alone does not reach the target.
        let unmet = if falling { Side::NeedsCoarser } else { Side::NeedsFiner };
        // Start from the slope the last search learnt: shapes differ little in it.
        let mut slope = self.slope.unwrap_or(guess);
        let (lo, hi) = (ERROR_MIN.ln(), ERROR_MAX.ln());
        let mut ok: Option<(f64, f64)> = None;
        let mut bad: Option<(f64, f64)> = None;
        let mut mine: Vec<usize> = Vec::new();
        let mut x = e0.clamp(ERROR_MIN, ERROR_MAX).ln();
        let mut last: Option<(f64, f64)> = None;
        let mut side = Side::Unknown;
        for _ in 0..ERROR_STEPS {
            if self.spent() >= self.budget {
                break;
            }
            let i = self.trial(shape, x.exp(), stage)?;
            // The basis sizes move in whole vectors: an error that changes none of them gives
            // an earlier trial's stream again, and so does any error between the two.
            let (bytes, sted) = (self.trials[i].bytes, self.trials[i].sted);
            let repeated = mine.iter().any(|&j| self.trials[j].bytes == bytes && self.trials[j].sted == sted);
            mine.push(i);
            let h = self.excess(&self.trials[i]);
            let feasible = self.trials[i].feasible;
            let mut saturating = false;
            if let Some(j) = mine.len().checked_sub(2).map(|k| mine[k]) {
                // Learn the elasticity from this step (not across a plateau of the basis sizes).
                let dm = (self.measure(&self.trials[i]) / self.measure(&self.trials[j])).ln();
                let e = (self.objective(&self.trials[i]) / self.objective(&self.trials[j])).ln() / dm;
                if !repeated && dm.abs() > 0.01 && e < 0.0 && e.is_finite() {
                    // The basis sizes step in whole vectors: one step's figure is noisy, so it is
                    // kept within bounds of the guess (crane's is five times horse-gallop's)
                    // and averaged with the last.
                    let guess = self.elasticity_guess();
                    let e = e.clamp(10.0 * guess, 0.5 * guess);
                    self.elasticity = Some(self.elasticity.map_or(e, |l| 0.5 * (l + e)));
                }
            }
            if self.hopeless(i, h) {
                break;
            }
            if let Some((lx, lh)) = last {
                if (x - lx).abs() > 1e-9 {
                    let s = (h - lh) / (x - lx);
                    // A repeated stream is a plateau of the basis sizes, not the other bits'
                    // bound: it says nothing of saturation.
                    saturating = !repeated && s / guess < SATURATION;
                    // Keep the sign the axis promises; a flat or reversed step says nothing.
                    if s * slope > 0.0 && !saturating {
                        slope = s;
                        self.slope = Some(s);
                    }
                }
            }
            if !feasible && ok.is_none() && saturating {
                side = unmet;
                break;
            }
            let prev = last;
            last = Some((x, h));
            if feasible {
                if h > -TOLERANCE {
                    break; // within tolerance of the boundary
                }
                // Near the boundary and still no better than the best: the rest of the way
                // will not make up the difference.
                if h > -NEAR && self.incumbent.is_some_and(|b| !self.better(i, b, -self.slack)) {
                    break;
                }
                ok = Some((x, h));
            } else {
                bad = Some((x, h));
            }
            let next = match (ok, bad) {
                (Some((xa, ha)), Some((xb, hb))) => {
                    if (xa - xb).abs() < 0.02 {
                        break;
                    }
                    // Regula falsi inside the bracket, aimed 1% inside the feasible side (a
                    // point just over the boundary is wasted), kept off the bracket's ends.
                    // After a repeated stream (a plateau of the basis sizes), halve the bracket instead.
                    let t = if repeated { 0.5 * (xa + xb) } else { xa - (ha + 0.01) * (xb - xa) / (hb - ha) };
                    let (l, u) = (xa.min(xb), xa.max(xb));
                    t.clamp(l + 0.1 * (u - l), u - 0.1 * (u - l))
                }
                _ => {
                    // Aim slightly inside the feasible side, and never jump more than
                    // [`MAX_STEP`]. A step that gave the same stream was too short to change a
                    // basis size: twice it.
                    let t = match prev {
                        Some((px, _)) if repeated => x + 2.0 * (x - px),
                        _ => x - (h + 0.01) / slope,
                    };
                    t.clamp(x - MAX_STEP.ln(), x + MAX_STEP.ln()).clamp(lo, hi)
                }
            };
            if (next - x).abs() < 1e-3 {
                // Stuck at an end of the error range with the target unmet.
                if !feasible {
                    side = unmet;
                }
                break;
            }
            x = next;
        }
        if ok.is_none() && mine.iter().all(|&i| !self.trials[i].feasible) && bad.is_some() && side == Side::Unknown {
            // Ran out of steps on the infeasible side.
            side = unmet;
        }
        Ok((self.best_of(mine), side))
    }

    /// What the target minimises: bytes under an error target, STED under a bpfv target.
    fn objective(&self, t: &Trial) -> f64 {
        match self.options.target {
            Target::Bpfv(_) => t.sted,
            Target::Sted(_) | Target::Kg(_) => t.bytes as f64,
        }
    }

    fn elasticity_guess(&self) -> f64 {
        if matches!(self.options.target, Target::Bpfv(_)) { ELASTICITY_BPFV } else { ELASTICITY_ERROR }
    }

    /// What the target bounds.
    fn measure(&self, t: &Trial) -> f64 {
        match self.options.target {
            Target::Bpfv(_) => t.bpfv,
            Target::Sted(_) => t.sted,
            Target::Kg(_) => t.kg,
        }
    }

    /// Whether trial `i` (excess `h`) shows that its shape cannot beat the incumbent (within
    /// the slack): already worse on the infeasible side (the boundary lies further up), or
    /// no better once carried to the boundary along the elasticity, when that is near.
    fn hopeless(&self, i: usize, h: f64) -> bool {
        let Some(b) = self.incumbent else { return false };
        let (t, best) = (&self.trials[i], &self.trials[b]);
        let bound = (self.objective(best) * (1.0 + self.slack)).max(f64::MIN_POSITIVE).ln();
        let o = self.objective(t).max(f64::MIN_POSITIVE).ln();
        if !t.feasible && o >= bound {
            return true;
        }
        // Carried in the trial's favour: steeper from the feasible side, flatter from the
        // other, as the elasticity is only roughly known; and from the infeasible side only
        // when near.
        let e = self.elasticity.unwrap_or(self.elasticity_guess());
        let e = if t.feasible { e * ELASTICITY_DOUBT } else { e / ELASTICITY_DOUBT };
        (t.feasible || h.abs() <= PREDICT_REACH) && o - e * h >= bound
    }

    fn kg_ok(&self, t: &Trial) -> bool {
        matches!(self.options.target, Target::Kg(_)) || self.within_kg_bound(t.kg)
    }

    fn error_of(&self, t: &Trial) -> f64 {
        if matches!(self.options.target, Target::Kg(_)) { t.kg } else { t.sted }
    }

    fn frontier(&self) -> Vec<usize> {
        let mut order: Vec<usize> = (0..self.trials.len()).filter(|&i| self.kg_ok(&self.trials[i])).collect();
        order.sort_by(|&a, &b| self.trials[a].bytes.cmp(&self.trials[b].bytes).then(a.cmp(&b)));
        let mut out = Vec::new();
        let mut lowest = f64::INFINITY;
        for i in order {
            let e = self.error_of(&self.trials[i]);
            if e < lowest {
                lowest = e;
                out.push(i);
            }
        }
        out
    }

    fn reason(&self, chosen: usize) -> String {
        let t = &self.trials[chosen];
        let p = &t.params;
        let kg = match (self.options.target, self.options.max_kg) {
            (Target::Kg(_), _) | (_, None) => String::new(),
            (_, Some(m)) => format!(" and KG ≤ {m}"),
        };
        let what = match self.options.target {
            Target::Bpfv(b) => format!("the lowest STED with stream bpfv ≤ {b}{kg}"),
            Target::Sted(s) => format!("the smallest stream with STED ≤ {s}{kg}"),
            Target::Kg(g) => format!("the smallest stream with KG ≤ {g}"),
        };
        format!(
            "{what} among {} trials: {:.4} bpfv ({} B), STED {:.5}, KG {:.4}, with {} clusters, feature bits {}, basis bits {}, PCA error {:.4}",
            self.trials.len(),
            t.bpfv,
            t.bytes,
            t.sted,
            t.kg,
            p.clusters,
            p.feature_step_bits(),
            p.basis_step_bits(),
            p.pca_error
        )
    }

    /// The error for a target no trial met, with the nearest value reached.
    fn unreachable(&mut self) -> RateError {
        let target = self.options.target.value();
        let what = self.options.target.name();
        match self.options.target {
            Target::Bpfv(b) => {
                let smallest = self.trials.iter().map(|t| t.bpfv).fold(f64::INFINITY, f64::min);
                let within: Vec<&Trial> = self.trials.iter().filter(|t| t.bpfv <= b).collect();
                if within.is_empty() {
                    // Below the stream's fixed cost: say what the coarsest stream costs.
                    let coarse = Shape { clusters: 1, feature_q: BITS_MIN, delta_q: 0, rd: false, sizes: false, metric: false };
                    let nearest = match self.trial(coarse, ERROR_MAX, "coarsest") {
                        Ok(i) => self.trials[i].bpfv.min(smallest),
                        Err(_) => smallest,
                    };
                    let c = self.prepared.fixed_bytes();
                    RateError::Unreachable {
                        what,
                        target,
                        nearest,
                        detail: format!(
                            "the smallest stream this animation allows is {nearest:.4} bpfv (connectivity, vertex order and frame times alone take {c} B, {:.4} bpfv)",
                            metrics::bpfv(c, self.anim.vertex_count, self.anim.frame_count)
                        ),
                    }
                } else {
                    let lowest_kg = within.iter().map(|t| t.kg).fold(f64::INFINITY, f64::min);
                    let nearest = self
                        .trials
                        .iter()
                        .filter(|t| self.within_kg_bound(t.kg))
                        .map(|t| t.bpfv)
                        .fold(f64::INFINITY, f64::min);
                    RateError::Unreachable {
                        what,
                        target,
                        nearest,
                        detail: format!(
                            "within {b} bpfv KG stays above the bound {} (lowest {lowest_kg:.3}); the smallest stream found within the bound is {nearest:.4} bpfv (or raise the bound with --max-kg)",
                            self.options.max_kg.unwrap_or(f64::INFINITY)
                        ),
                    }
                }
            }
            Target::Sted(_) | Target::Kg(_) => {
                // Report the finest setting's error when the search did not reach the end.
                let fine = Shape { clusters: self.options.base.clusters, feature_q: BITS_MAX, delta_q: 4, rd: false, sizes: false, metric: false };
                let _ = self.trial(fine, ERROR_MIN, "finest");
                let kg_target = matches!(self.options.target, Target::Kg(_));
                let nearest = self
                    .trials
                    .iter()
                    .filter(|t| kg_target || self.within_kg_bound(t.kg))
                    .map(|t| if kg_target { t.kg } else { t.sted })
                    .fold(f64::INFINITY, f64::min);
                let bound = if kg_target { String::new() } else { self.options.max_kg.map_or(String::new(), |m| format!(" with KG ≤ {m}")) };
                RateError::Unreachable {
                    what,
                    target,
                    nearest,
                    detail: format!("the lowest {what} reached{bound} is {nearest:.6} (finest setting tried: {} feature bits, PCA error {ERROR_MIN})", BITS_MAX / 4),
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The sizes a trial knows before it is encoded are the sizes the encode takes, and two
    /// PCA errors that take the same sizes code the same bytes: what lets the search take an
    /// earlier trial's figures.
    #[test]
    fn known_basis_sizes_are_those_taken_and_fix_the_stream() {
        let anim = crate::samples::generate("waving_cloth").expect("a generated sample");
        let prepared = prepare(&anim).unwrap();
        for basis_size in [BasisSize::Equation3, BasisSize::Lagrangian(SIZES_RHO)] {
            let base = Params { clusters: 6, basis_size, ..Params::default() };
            let analysis = prepared.analyse(&base);
            let mut streams: Vec<(Vec<Vec<usize>>, Vec<u8>)> = Vec::new();
            let mut known_count = 0;
            // Repeats, and errors near each other (the same sizes at another error).
            for e in [0.02, 0.004, 0.02, 0.0041, 0.001, 0.0199, 0.004, 0.03] {
                let params = Params { pca_error: e, ..base.clone() };
                let known = analysis.known_basis_sizes(&params);
                let encoded = analysis.finish(&params).unwrap();
                let sizes = encoded.report.basis_sizes.clone();
                if let Some(k) = known {
                    assert_eq!(k, sizes, "{basis_size:?} at {e}");
                    known_count += 1;
                }
                if let Some((_, bytes)) = streams.iter().find(|(s, _)| *s == sizes) {
                    assert!(*bytes == encoded.bytes, "{basis_size:?} at {e}: the sizes {sizes:?} coded another stream");
                }
                streams.push((sizes, encoded.bytes));
            }
            // Equal-slope sizes are always known; equation 3's once an error was measured.
            let expected = if basis_size == BasisSize::Equation3 { 3 } else { 8 };
            assert!(known_count >= expected, "{basis_size:?}: {known_count} of 8 known");
            let distinct = streams.iter().map(|(s, _)| s).collect::<std::collections::BTreeSet<_>>().len();
            assert!(distinct >= 3 && distinct < streams.len(), "{basis_size:?}: {distinct} distinct sizes of {}", streams.len());
        }
    }
}
