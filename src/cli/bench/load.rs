//! `avmfss bench load`: what a busy machine does to a job's measured cost.
//! The same job runs alone, then beside threads that spin on every core;
//! the wall time stretches with the load, the CPU time of the job's thread
//! (what the cost model learns from) should not.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::Result;

use crate::job::{run_job, JobSpec};

#[derive(clap::Args)]
pub struct LoadArgs {
    #[arg(long = "n", default_value_t = 256)]
    n: usize,
    /// Measured time of the job (after t_equil = 10): about a second at
    /// N = 256, long against the scheduler's slices.
    #[arg(long, default_value_t = 1000.0)]
    t_run: f64,
    /// Runs of the job alone and under load (the medians are reported).
    #[arg(long, default_value_t = 3)]
    runs: usize,
    /// Spinning threads beside the job [default: the number of cores].
    #[arg(long)]
    hogs: Option<usize>,
}

/// Median wall and CPU seconds of `runs` runs of `spec`.
fn timed(spec: &JobSpec, runs: usize) -> Result<(f64, f64)> {
    let (mut wall, mut cpu) = (Vec::new(), Vec::new());
    for _ in 0..runs.max(1) {
        let r = run_job(spec)?;
        wall.push(r.wall_seconds);
        cpu.push(r.cpu_seconds);
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    Ok((median(&mut wall), median(&mut cpu)))
}

pub fn run(args: &LoadArgs) -> Result<()> {
    let mut spec = JobSpec::new(args.n, 0.2, 3.78, 1);
    spec.run.t_equil = 10.0;
    spec.run.t_run = args.t_run;
    let hogs = args
        .hogs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let (wall_alone, cpu_alone) = timed(&spec, args.runs)?;
    let stop = Arc::new(AtomicBool::new(false));
    let spinning: Vec<_> = (0..hogs)
        .map(|_| {
            let stop = stop.clone();
            std::thread::spawn(move || {
                let mut x = 0u64;
                while !stop.load(Ordering::Relaxed) {
                    x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
                }
            })
        })
        .collect();
    let loaded = timed(&spec, args.runs);
    stop.store(true, Ordering::Relaxed);
    for h in spinning {
        let _ = h.join();
    }
    let (wall_loaded, cpu_loaded) = loaded?;
    println!(
        "job: N = {}, t_run = {}, median of {} runs each",
        args.n, args.t_run, args.runs
    );
    println!("alone:                 wall {wall_alone:.3} s, CPU {cpu_alone:.3} s");
    println!("beside {hogs} spinning thread(s): wall {wall_loaded:.3} s, CPU {cpu_loaded:.3} s");
    println!(
        "under load: wall x{:.2}, CPU x{:.2} (the cost model learns from the CPU time)",
        wall_loaded / wall_alone,
        cpu_loaded / cpu_alone
    );
    Ok(())
}
