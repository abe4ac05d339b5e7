//! Precision targets: which state points get more seeds, and how many,
//! from their seed-bootstrap errors and what a job costs there. Pure:
//! [`plan`] turns a campaign's runs and analysis into the jobs to queue,
//! [`decide`] is its rule; the service reads what a round needs, plans it
//! and writes it.
//!
//! A relative error falls as `1/sqrt(seeds)`, so a state point at `r` times
//! its target needs about `r^2` times its seeds. Each batch at most doubles
//! a state point's seeds (so an error estimated from few seeds cannot send
//! it far past its need), and batches go first where the error falls most
//! per core-second.
//!
//! With `auto_extend`, a state point whose runs are too short for its tau
//! (a lower bound, `t_run < 20 tau`, `t_lag_max < 3 tau`) has its finished
//! seeds continued to twice the run (and the lags, if they are short)
//! instead: more seeds of a run too short do not remove its bias.

use serde::Serialize;

use crate::campaign::Target;

mod decide;
mod round;

pub use decide::decide;
pub use round::{plan, Planned, Round, RoundInputs};

/// A state point as the targets see it.
#[derive(Clone, Debug, PartialEq)]
pub struct Point {
    pub p0: f64,
    pub v0: f64,
    pub n: usize,
    /// Jobs done, queued or running, and failed.
    pub done: usize,
    pub pending: usize,
    pub failed: usize,
    /// Core-seconds of one job here (measured, else predicted).
    pub job_seconds: f64,
    /// Relative seed-bootstrap errors, when known.
    pub tau_rel_err: Option<f64>,
    pub chi4_peak_rel_err: Option<f64>,
    /// tau is a lower bound: more seeds do not make it a value.
    pub tau_is_lower_bound: bool,
    /// How long its jobs run, against its tau.
    pub extent: Extent,
    /// Core-seconds of its earlier, shorter runs (since extended).
    pub earlier_seconds: f64,
}

/// The run of a state point's jobs, for `auto_extend`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Extent {
    pub t_run: f64,
    pub t_lag_max: f64,
    /// tau when measured (the bound when it is a lower bound).
    pub tau: Option<f64>,
    /// Times the runs were extended so far.
    pub extensions: u32,
    /// The longest `t_lag_max` a job here may have (its open time
    /// origins are bounded).
    pub lag_cap: f64,
}

/// What the reason of an extension says (the decision log is text).
pub const EXTENDED: &str = "runs extended from";

/// Most extensions of one state point's runs.
pub const MAX_EXTENSIONS: u32 = Target::MAX_EXTENSIONS;

/// A length of the collapses, per (p0, v0): the larger relative error of
/// xi_d and xi_s.
#[derive(Clone, Debug, PartialEq)]
pub struct LengthError {
    pub p0: f64,
    pub v0: f64,
    pub rel_err: Option<f64>,
    /// The collapse flagged it (the data do not fix it): more seeds are
    /// not what it lacks, so it draws none, and above its target it is
    /// `blocked`, not met.
    pub flagged: bool,
}

/// Fewest seeds whose bootstrap error is trusted: with two or three, the
/// spread of a few values can be far below the true error, and a target
/// would be declared met by chance.
pub const MIN_SEEDS: usize = 4;

/// Where the campaign stands against its targets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum TargetState {
    /// Every target is met.
    Met,
    /// Jobs are queued or running, or seeds were just added.
    Working,
    /// A target is not met and the budget leaves no room for more seeds.
    BudgetSpent,
    /// A target is not met where every state point has `max_seeds`.
    MaxSeeds,
    /// A target is not met where more seeds cannot help: a tau that is a
    /// lower bound (the run is too short), or jobs that keep failing.
    Blocked,
}

/// A state point against its targets.
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
pub struct PointProgress {
    pub p0: f64,
    pub v0: f64,
    #[serde(rename = "N")]
    pub n: usize,
    pub seeds: usize,
    pub pending: usize,
    /// The largest error over its target (tau, chi4 peak, or the xi of its
    /// v0 when this state point is the one that moves xi most); above 1 is
    /// not met; null while unknown.
    pub error_over_target: Option<f64>,
    /// Which target that is.
    pub worst: Option<String>,
}

/// What a state point gets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Action {
    /// This many more seeds.
    Seeds(usize),
    /// Every finished seed continued to a longer run.
    Extend { t_run: f64, t_lag_max: f64 },
}

/// What one state point gets, and why.
#[derive(Clone, Debug, PartialEq)]
pub struct Decision {
    pub p0: f64,
    pub v0: f64,
    pub n: usize,
    pub action: Action,
    pub reason: String,
}

/// What the targets decide now.
#[derive(Clone, Debug, PartialEq)]
pub struct Outcome {
    pub state: TargetState,
    pub decisions: Vec<Decision>,
    pub points: Vec<PointProgress>,
    /// Core-hours spent (done jobs) and those the queued jobs and these
    /// decisions will cost.
    pub spent_core_hours: f64,
    pub projected_core_hours: f64,
}

/// A decision as the campaign's log keeps it: what was queued where, when,
/// and why.
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
pub struct TargetDecision {
    /// Unix seconds.
    pub at: f64,
    pub p0: f64,
    pub v0: f64,
    #[serde(rename = "N")]
    pub n: usize,
    /// The jobs it queued: new seeds, or longer runs of the seeds done.
    pub jobs_added: i64,
    pub reason: String,
}

/// One seed's job of one of a state point's runs.
#[derive(Clone, Debug, PartialEq)]
pub struct SeedJob {
    pub hash: String,
    pub seed: u64,
    pub state: SeedState,
}

/// Where a seed's job stands, as the round needs it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SeedState {
    Done,
    Failed,
    /// Queued or running.
    Pending,
}
