//! Precision targets: which state points get more seeds, and how many,
//! from their seed-bootstrap errors and what a job costs there. Pure; the
//! live analysis applies the decisions (`live`).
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

use crate::analysis::state_point::{MIN_LAG_OVER_TAU, MIN_RUN_OVER_TAU};
use crate::campaign::Target;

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

/// Why a run too short for its tau is not extended.
#[derive(Clone, Debug, PartialEq)]
enum Longer {
    Fits,
    To(f64, f64, String),
    Cannot(String),
}

/// What the reason of an extension says (the decision log is text).
pub const EXTENDED: &str = "runs extended from";

/// Most extensions of one state point's runs.
pub const MAX_EXTENSIONS: u32 = Target::MAX_EXTENSIONS;

impl Extent {
    /// The longer run of a state point whose run is too short for its tau,
    /// and why.
    fn longer(&self, lower_bound: bool) -> Longer {
        let Some(tau) = self.tau else {
            return Longer::Fits;
        };
        let lags_short = lower_bound || self.t_lag_max < MIN_LAG_OVER_TAU * tau;
        let run_short = self.t_run < MIN_RUN_OVER_TAU * tau;
        if !(lags_short || run_short) {
            return Longer::Fits;
        }
        if self.extensions >= MAX_EXTENSIONS {
            return Longer::Cannot(format!(
                "runs too short for tau after {MAX_EXTENSIONS} extensions"
            ));
        }
        let t_run = 2.0 * self.t_run;
        let t_lag_max = if lags_short {
            (2.0 * self.t_lag_max).min(t_run).min(self.lag_cap)
        } else {
            self.t_lag_max
        };
        if lags_short && t_lag_max <= self.t_lag_max {
            return Longer::Cannot(format!(
                "the lags are short and t_lag_max = {} is the most its origin_interval allows; raise origin_interval",
                self.t_lag_max
            ));
        }
        let why = if lower_bound {
            "tau is a lower bound".to_string()
        } else if lags_short {
            format!("t_lag_max < {MIN_LAG_OVER_TAU} tau")
        } else {
            format!("t_run < {MIN_RUN_OVER_TAU} tau")
        };
        Longer::To(
            t_run,
            t_lag_max,
            format!(
                "{why}: {EXTENDED} t_run = {} to {t_run}, t_lag_max = {} to {t_lag_max}",
                self.t_run, self.t_lag_max
            ),
        )
    }
}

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

/// A state point against its targets.
#[derive(Clone, Debug, PartialEq)]
enum Standing {
    /// No target applies to it.
    Free,
    /// The worst error over its target, and which.
    Known(f64, String),
    /// An error asked for is not known yet: too few seeds.
    Unknown(String),
    /// More seeds cannot meet it.
    Blocked(String),
}

impl Standing {
    fn met(&self) -> bool {
        matches!(self, Standing::Free) || matches!(self, Standing::Known(r, _) if *r <= 1.0)
    }

    fn ratio(&self) -> Option<f64> {
        match self {
            Standing::Known(r, _) => Some(*r),
            _ => None,
        }
    }

    fn name(&self) -> Option<String> {
        match self {
            Standing::Free => None,
            Standing::Known(_, n) | Standing::Unknown(n) | Standing::Blocked(n) => Some(n.clone()),
        }
    }

    /// The worse of two.
    fn or(self, other: Standing) -> Standing {
        use Standing::*;
        match (self, other) {
            (Blocked(a), _) | (_, Blocked(a)) => Blocked(a),
            (Unknown(a), _) | (_, Unknown(a)) => Unknown(a),
            (Known(a, x), Known(b, y)) => {
                if b > a {
                    Known(b, y)
                } else {
                    Known(a, x)
                }
            }
            (Free, o) | (o, Free) => o,
        }
    }
}

/// Where a state point stands against its own targets (tau, chi4 peak).
fn standing(p: &Point, t: &Target) -> Standing {
    // Jobs that keep failing: seeds would only fail too.
    if p.failed >= 2 && p.failed > p.done {
        return Standing::Blocked(format!("{} of its jobs failed", p.failed));
    }
    let one = |target: Option<f64>, err: Option<f64>, what: &str| match target {
        None => Standing::Free,
        Some(_) if p.done < MIN_SEEDS => {
            Standing::Unknown(format!("{what}: fewer than {MIN_SEEDS} seeds"))
        }
        Some(target) => match err {
            Some(e) => Standing::Known(e / target, what.to_string()),
            None => Standing::Unknown(format!("{what}: no error yet")),
        },
    };
    let extensible = t.auto_extend && p.extent.extensions < MAX_EXTENSIONS;
    let tau = if p.tau_is_lower_bound && t.tau_rel_err.is_some() && !extensible {
        Standing::Blocked("tau is a lower bound: run longer".into())
    } else {
        one(t.tau_rel_err, p.tau_rel_err, "tau")
    };
    tau.or(one(t.chi4_peak_rel_err, p.chi4_peak_rel_err, "chi4_peak"))
}

/// Gives each length above its target to one state point of its v0: the
/// one whose own error is largest (its resampling moves the collapse most).
fn carry_lengths(
    xi_target: f64,
    points: &[Point],
    lengths: &[LengthError],
    standings: &mut [Standing],
) {
    for l in lengths {
        let over = l.rel_err.map(|e| e / xi_target);
        let members: Vec<usize> = (0..points.len())
            .filter(|&i| points[i].p0 == l.p0 && points[i].v0 == l.v0)
            .collect();
        let noisiest = members.iter().copied().max_by(|&a, &b| {
            let e = |i: usize| {
                points[i]
                    .chi4_peak_rel_err
                    .or(points[i].tau_rel_err)
                    .unwrap_or(f64::INFINITY)
            };
            e(a).total_cmp(&e(b))
        });
        let Some(i) = noisiest else { continue };
        if l.flagged {
            // More seeds are not what it lacks; but a length whose error
            // is above its target (or unknown) is not met either.
            if over.is_none_or(|x| x > 1.0) {
                let why = Standing::Blocked(
                    "xi: the collapse is flagged (see the lengths' flags), so seeds cannot fix this length"
                        .into(),
                );
                standings[i] = std::mem::replace(&mut standings[i], Standing::Free).or(why);
            }
            continue;
        }
        let xi = match over {
            Some(x) => Standing::Known(x, "xi".into()),
            None => Standing::Unknown("xi: no error yet".into()),
        };
        standings[i] = std::mem::replace(&mut standings[i], Standing::Free).or(xi);
    }
}

/// The decisions for `points` under `target`: seeds where an error is above
/// its target, within `max_seeds` and the budget.
pub fn decide(target: &Target, points: &[Point], lengths: &[LengthError]) -> Outcome {
    let mut progress: Vec<PointProgress> = Vec::with_capacity(points.len());
    let mut standings: Vec<Standing> = points.iter().map(|p| standing(p, target)).collect();
    if let Some(xi_target) = target.xi_rel_err {
        carry_lengths(xi_target, points, lengths, &mut standings);
    }
    let max_seeds = target.max_seeds() as usize;
    // Failed jobs spent their time too (about a job's, at least until the
    // failure).
    let spent: f64 = points
        .iter()
        .map(|p| (p.done + p.failed) as f64 * p.job_seconds + p.earlier_seconds)
        .sum();
    let queued: f64 = points
        .iter()
        .map(|p| p.pending as f64 * p.job_seconds)
        .sum();
    let budget = target
        .budget_core_hours
        .map_or(f64::INFINITY, |h| h * 3600.0);
    // Candidates: unmet, idle, below max_seeds.
    struct Candidate {
        index: usize,
        add: usize,
        priority: f64,
        reason: String,
    }
    // A longer run for a state point, whole or not at all.
    struct Extension {
        index: usize,
        t_run: f64,
        t_lag_max: f64,
        reason: String,
        cost: f64,
    }
    let mut candidates = Vec::new();
    let mut extensions = Vec::new();
    let mut unmet = false;
    let mut blocked = false;
    for (i, p) in points.iter().enumerate() {
        let standing = &standings[i];
        progress.push(PointProgress {
            p0: p.p0,
            v0: p.v0,
            n: p.n,
            seeds: p.done,
            pending: p.pending,
            error_over_target: standing.ratio(),
            worst: standing.name(),
        });
        // A run too short for its tau comes first: seeds of it would
        // average the same bias.
        let longer = if target.auto_extend {
            p.extent.longer(p.tau_is_lower_bound)
        } else {
            Longer::Fits
        };
        if let Longer::Cannot(why) = &longer {
            // Still too short (at eight times the run, or with lags that
            // cannot grow): more of the same will not do.
            progress.last_mut().expect("pushed above").worst = Some(why.clone());
            unmet = true;
            blocked = true;
            continue;
        }
        if p.pending == 0 && p.done > 0 {
            if let Longer::To(t_run, t_lag_max, reason) = longer {
                unmet = true;
                // From the end of each run when the lags stay, else from
                // the end of its equilibration.
                let runs = if t_lag_max == p.extent.t_lag_max {
                    t_run / p.extent.t_run - 1.0
                } else {
                    t_run / p.extent.t_run
                };
                extensions.push(Extension {
                    index: i,
                    t_run,
                    t_lag_max,
                    reason,
                    cost: p.done as f64 * runs * p.job_seconds,
                });
                continue;
            }
        }
        if standing.met() {
            continue;
        }
        unmet = true;
        if matches!(standing, Standing::Blocked(_)) {
            blocked = true;
            continue;
        }
        let ratio = standing.ratio();
        let name = standing.name();
        let jobs = p.done + p.pending + p.failed;
        if p.pending > 0 || jobs >= max_seeds {
            continue;
        }
        let n = p.done.max(1);
        let (add, after, why) = match ratio {
            Some(r) => {
                let need = (n as f64 * r * r).ceil() as usize;
                let add = need.saturating_sub(n).clamp(1, n);
                (
                    add,
                    r * (n as f64 / (n + add) as f64).sqrt(),
                    format!(
                        "{} at {r:.2} x its target",
                        name.as_deref().unwrap_or("error")
                    ),
                )
            }
            // Too few seeds to trust the error: double them, or go
            // straight to the fewest trusted.
            None => (
                n.max(MIN_SEEDS.saturating_sub(p.done)),
                1.0,
                name.clone().unwrap_or_else(|| "error unknown".into()),
            ),
        };
        let add = add.min(max_seeds - jobs);
        let gain = ratio.map_or(1.0, |r| r - after.max(1.0));
        let cost = add as f64 * p.job_seconds.max(1e-9);
        candidates.push(Candidate {
            index: i,
            add,
            priority: gain / cost,
            reason: format!(
                "{why}; {} -> {} seeds",
                p.done + p.pending,
                p.done + p.pending + add
            ),
        });
    }
    candidates.sort_by(|a, b| b.priority.total_cmp(&a.priority));
    let mut left = budget - spent - queued;
    let mut decisions = Vec::new();
    let mut budget_blocked = false;
    let mut added = 0.0;
    // Extensions first, whole or not at all.
    for e in extensions {
        if e.cost > left {
            budget_blocked = true;
            continue;
        }
        left -= e.cost;
        added += e.cost;
        let p = &points[e.index];
        decisions.push(Decision {
            p0: p.p0,
            v0: p.v0,
            n: p.n,
            action: Action::Extend {
                t_run: e.t_run,
                t_lag_max: e.t_lag_max,
            },
            reason: format!("{}; {} seeds", e.reason, p.done),
        });
    }
    for c in candidates {
        let p = &points[c.index];
        let affordable = ((left / p.job_seconds.max(1e-9)).floor().max(0.0) as usize).min(c.add);
        if affordable == 0 {
            budget_blocked = true;
            continue;
        }
        left -= affordable as f64 * p.job_seconds;
        added += affordable as f64 * p.job_seconds;
        decisions.push(Decision {
            p0: p.p0,
            v0: p.v0,
            n: p.n,
            action: Action::Seeds(affordable),
            reason: if affordable < c.add {
                format!("{} (cut to {affordable} by the budget)", c.reason)
            } else {
                c.reason
            },
        });
    }
    let pending = points.iter().any(|p| p.pending > 0);
    let state = if !unmet && !pending {
        TargetState::Met
    } else if !decisions.is_empty() || pending {
        TargetState::Working
    } else if budget_blocked {
        TargetState::BudgetSpent
    } else if blocked {
        TargetState::Blocked
    } else {
        TargetState::MaxSeeds
    };
    Outcome {
        state,
        decisions,
        points: progress,
        spent_core_hours: spent / 3600.0,
        projected_core_hours: (spent + queued + added) / 3600.0,
    }
}
