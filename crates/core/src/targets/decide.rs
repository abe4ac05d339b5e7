//! The targets' rule: where each state point stands against its targets,
//! what it asks for, and what the budget pays for.

use std::collections::BTreeMap;

use super::{
    Action, Decision, Extent, LengthError, Outcome, Point, PointProgress, TargetState, EXTENDED,
    MAX_EXTENSIONS, MIN_SEEDS,
};
use crate::analysis::state_point::{MIN_LAG_OVER_TAU, MIN_RUN_OVER_TAU};
use crate::campaign::Target;
use crate::num::Num;

/// Why a run too short for its tau is not extended.
#[derive(Clone, Debug, PartialEq)]
enum Longer {
    Fits,
    To(f64, f64, String),
    Cannot(String),
}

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
    // The state points of each (p0, v0), in their order, found once.
    let mut of_v0: BTreeMap<(Num, Num), Vec<usize>> = BTreeMap::new();
    for (i, p) in points.iter().enumerate() {
        of_v0.entry((Num(p.p0), Num(p.v0))).or_default().push(i);
    }
    for l in lengths {
        let over = l.rel_err.map(|e| e / xi_target);
        let members = of_v0
            .get(&(Num(l.p0), Num(l.v0)))
            .map_or(&[][..], Vec::as_slice);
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

/// A state point that may get seeds: how many, and the error they remove
/// per core-second.
struct Candidate {
    index: usize,
    add: usize,
    priority: f64,
    reason: String,
}

/// A longer run for a state point, whole or not at all.
struct Extension {
    index: usize,
    t_run: f64,
    t_lag_max: f64,
    reason: String,
    cost: f64,
}

/// What the state points ask for, before the budget has its say.
#[derive(Default)]
struct Asks {
    candidates: Vec<Candidate>,
    extensions: Vec<Extension>,
    /// A target is not met, and (of those) one that seeds cannot meet.
    unmet: bool,
    blocked: bool,
}

/// The decisions for `points` under `target`: seeds where an error is above
/// its target, within `max_seeds` and the budget.
pub fn decide(target: &Target, points: &[Point], lengths: &[LengthError]) -> Outcome {
    let mut standings: Vec<Standing> = points.iter().map(|p| standing(p, target)).collect();
    if let Some(xi_target) = target.xi_rel_err {
        carry_lengths(xi_target, points, lengths, &mut standings);
    }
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
    let mut progress: Vec<PointProgress> = points
        .iter()
        .zip(&standings)
        .map(|(p, standing)| PointProgress {
            p0: p.p0,
            v0: p.v0,
            n: p.n,
            seeds: p.done,
            pending: p.pending,
            error_over_target: standing.ratio(),
            worst: standing.name(),
        })
        .collect();
    let asks = asks(target, points, &standings, &mut progress);
    let spending = spend(
        budget - spent - queued,
        asks.extensions,
        asks.candidates,
        points,
    );
    let pending = points.iter().any(|p| p.pending > 0);
    let state = if !asks.unmet && !pending {
        TargetState::Met
    } else if !spending.decisions.is_empty() || pending {
        TargetState::Working
    } else if spending.budget_blocked {
        TargetState::BudgetSpent
    } else if asks.blocked {
        TargetState::Blocked
    } else {
        TargetState::MaxSeeds
    };
    Outcome {
        state,
        decisions: spending.decisions,
        points: progress,
        spent_core_hours: spent / 3600.0,
        projected_core_hours: (spent + queued + spending.added) / 3600.0,
    }
}

/// What each state point asks for: a longer run, seeds, or nothing (met,
/// waiting on its jobs, at `max_seeds`, or beyond what seeds can do, which
/// `progress` then says).
fn asks(
    target: &Target,
    points: &[Point],
    standings: &[Standing],
    progress: &mut [PointProgress],
) -> Asks {
    let max_seeds = target.max_seeds() as usize;
    let mut asks = Asks::default();
    for (i, (p, standing)) in points.iter().zip(standings).enumerate() {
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
            progress[i].worst = Some(why.clone());
            asks.unmet = true;
            asks.blocked = true;
            continue;
        }
        if p.pending == 0 && p.done > 0 {
            if let Longer::To(t_run, t_lag_max, reason) = longer {
                asks.unmet = true;
                // From the end of each run when the lags stay, else from
                // the end of its equilibration.
                let runs = if t_lag_max == p.extent.t_lag_max {
                    t_run / p.extent.t_run - 1.0
                } else {
                    t_run / p.extent.t_run
                };
                asks.extensions.push(Extension {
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
        asks.unmet = true;
        if matches!(standing, Standing::Blocked(_)) {
            asks.blocked = true;
            continue;
        }
        let jobs = p.done + p.pending + p.failed;
        if p.pending > 0 || jobs >= max_seeds {
            continue;
        }
        asks.candidates
            .push(seed_candidate(i, p, standing, max_seeds - jobs));
    }
    asks
}

/// The seeds an unmet, idle state point asks for (at most `room`): enough
/// to bring its error to the target, at most doubling its seeds.
fn seed_candidate(index: usize, p: &Point, standing: &Standing, room: usize) -> Candidate {
    let ratio = standing.ratio();
    let name = standing.name();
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
        // Too few seeds to trust the error: double them, or go straight
        // to the fewest trusted.
        None => (
            n.max(MIN_SEEDS.saturating_sub(p.done)),
            1.0,
            name.clone().unwrap_or_else(|| "error unknown".into()),
        ),
    };
    let add = add.min(room);
    let gain = ratio.map_or(1.0, |r| r - after.max(1.0));
    let cost = add as f64 * p.job_seconds.max(1e-9);
    Candidate {
        index,
        add,
        priority: gain / cost,
        reason: format!(
            "{why}; {} -> {} seeds",
            p.done + p.pending,
            p.done + p.pending + add
        ),
    }
}

/// What the budget pays for.
struct Spending {
    decisions: Vec<Decision>,
    /// Something asked for was not paid for.
    budget_blocked: bool,
    /// Core-seconds of what was.
    added: f64,
}

/// Pays, from `left` core-seconds, for the extensions first (whole or not
/// at all), then for seeds where they remove the most error per
/// core-second (cut to what is left).
fn spend(
    mut left: f64,
    extensions: Vec<Extension>,
    mut candidates: Vec<Candidate>,
    points: &[Point],
) -> Spending {
    candidates.sort_by(|a, b| b.priority.total_cmp(&a.priority));
    let mut spending = Spending {
        decisions: Vec::new(),
        budget_blocked: false,
        added: 0.0,
    };
    for e in extensions {
        if e.cost > left {
            spending.budget_blocked = true;
            continue;
        }
        left -= e.cost;
        spending.added += e.cost;
        let p = &points[e.index];
        spending.decisions.push(Decision {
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
            spending.budget_blocked = true;
            continue;
        }
        left -= affordable as f64 * p.job_seconds;
        spending.added += affordable as f64 * p.job_seconds;
        spending.decisions.push(Decision {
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
    spending
}
