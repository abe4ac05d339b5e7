//! `avmfss bench targets`: what one round of the precision targets costs on
//! a large grid (a round runs after every fold of the live analysis). The
//! state points are synthetic, each with four done seeds: with every error
//! met the round only stands them against their targets; with those of
//! every other v0 at 2.5x their target it also makes the jobs of their next
//! seeds.

use std::collections::HashMap;
use std::time::Instant;

use anyhow::{ensure, Result};

use crate::analysis::state_point::StatePointRow;
use crate::campaign::Target;
use crate::job::JobSpec;
use crate::plan::{CostModel, StatePointCost};
use crate::targets::{plan, RoundInputs};

#[derive(clap::Args)]
pub struct TargetsArgs {
    /// State points of the grid (ten N per v0).
    #[arg(long, default_value_t = 100_000)]
    state_points: usize,
    /// Rounds timed (the median is reported).
    #[arg(long, default_value_t = 3)]
    rounds: usize,
}

/// A grid of `count` state points with four done seeds each, and their rows:
/// tau's error 1 % where `met`, else 5 % at every other v0 (target 2 %).
fn grid(count: usize, met: bool) -> (Vec<StatePointCost>, Vec<StatePointRow>) {
    const SIZES: [usize; 10] = [64, 100, 144, 196, 256, 324, 400, 484, 576, 676];
    let (mut costs, mut rows) = (Vec::new(), Vec::new());
    for i in 0..count {
        let (v0, n) = (
            0.1 + (i / SIZES.len()) as f64 * 1e-4,
            SIZES[i % SIZES.len()],
        );
        let spec = JobSpec::new(n, v0, 3.8, 0);
        costs.push(StatePointCost {
            template: serde_json::to_string(&spec).expect("a spec serialises"),
            spec,
            template_id: Some(i as i64),
            jobs: 4,
            done: 4,
            failed: 0,
            core_seconds: 4.0,
            wall_seconds: 4.0,
            max_seed: 3,
        });
        let over = !met && (i / SIZES.len()) % 2 == 1;
        rows.push(StatePointRow {
            p0: 3.8,
            v0,
            n,
            seeds: 4,
            tau: Some(10.0),
            tau_err: Some(if over { 0.5 } else { 0.1 }),
            ..Default::default()
        });
    }
    (costs, rows)
}

pub fn run(args: &TargetsArgs) -> Result<()> {
    ensure!(args.state_points > 0, "--state-points: must be at least 1");
    ensure!(args.rounds > 0, "--rounds: must be at least 1");
    let target = Target {
        tau_rel_err: Some(0.02),
        ..Target::default()
    };
    let model = CostModel::nominal();
    let jobs = HashMap::new();
    println!(
        "one round of the targets on {} state points (median of {} rounds):",
        args.state_points, args.rounds
    );
    for met in [true, false] {
        let (costs, rows) = grid(args.state_points, met);
        let inputs = RoundInputs {
            target: &target,
            costs: &costs,
            statepoints: &rows,
            lengths: &[],
            model: &model,
            now: 0.0,
        };
        let mut seconds = Vec::new();
        let mut queued = 0;
        for _ in 0..args.rounds {
            let t = Instant::now();
            queued = plan(&inputs).round(&jobs)?.jobs.len();
            seconds.push(t.elapsed().as_secs_f64());
        }
        seconds.sort_by(f64::total_cmp);
        let above = rows.iter().filter(|r| r.tau_err == Some(0.5)).count();
        let what = if met {
            "every target met".to_string()
        } else {
            format!("{above} above their target")
        };
        println!(
            "  {what}: {:.3} s, {queued} jobs queued",
            seconds[seconds.len() / 2]
        );
    }
    Ok(())
}
