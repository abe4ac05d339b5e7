//! Running a job: the initial mesh, the equilibration, the sampled run.

use std::collections::BTreeSet;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use crate::sim::initial::relax;
use crate::sim::observe::{Sampler, SamplingPlan, TAU_LEVEL};
use crate::sim::snapshot::{snapshot, DisplacementTracker};
use crate::sim::{initial_mesh, InitialState, JobStreams, SimError, Simulation, SIM_VERSION};

use super::checkpoint::{Checkpoint, Kept};
use super::spec::{FieldError, JobResult, JobSpec};

#[derive(Debug, thiserror::Error)]
pub enum JobError {
    /// The spec cannot be run; the message names the field.
    #[error("invalid job: {0}")]
    Spec(FieldError),
    /// The run went bad; it wrote no result.
    #[error("simulation failed: {0}")]
    Sim(SimError),
    /// Stopped on request (another copy of the job was accepted first).
    #[error("stopped: the job was finished elsewhere")]
    Cancelled,
}

impl JobError {
    /// A failure the same spec meets again on any machine: the spec is
    /// refused, or the run broke (trajectories are bitwise reproducible per
    /// seed). Trying it again would only spend the time again.
    pub fn is_deterministic(&self) -> bool {
        matches!(self, JobError::Spec(_) | JobError::Sim(_))
    }
}

/// Steps between two looks at the stop flag outside the sampled loop; a
/// multiple of the invariant-check interval, so the chunks change nothing.
const STOP_CHECK_STEPS: u64 = 10_000;

/// `steps` steps in chunks, stopping early when `stop` is set.
fn run_steps_until(sim: &mut Simulation, steps: u64, stop: &AtomicBool) -> Result<(), JobError> {
    let mut left = steps;
    while left > 0 {
        if stop.load(Ordering::Relaxed) {
            return Err(JobError::Cancelled);
        }
        let chunk = left.min(STOP_CHECK_STEPS);
        sim.run_steps(chunk)?;
        left -= chunk;
    }
    Ok(())
}

// Written out rather than `#[from]`, which would also make the inner error
// the `source` and print its message twice in an error chain.
impl From<FieldError> for JobError {
    fn from(e: FieldError) -> Self {
        JobError::Spec(e)
    }
}

impl From<SimError> for JobError {
    fn from(e: SimError) -> Self {
        JobError::Sim(e)
    }
}

/// The snapshot's candidate lags, in samples, for a run of `samples`: the
/// one asked for; else every lag of Fs (the job's own tau is chosen among
/// them once Fs is known), or only the longest when Fs is not measured.
pub(super) fn snapshot_candidates(spec: &JobSpec, samples: u64) -> BTreeSet<u64> {
    if !spec.observe.snapshot {
        return BTreeSet::new();
    }
    if let Some(lag) = spec.observe.snapshot_lag {
        return BTreeSet::from([
            ((lag / spec.observe.dt_sample).round() as u64).clamp(1, samples.max(1))
        ]);
    }
    let plan = spec.sampling_plan();
    let mut lags: BTreeSet<u64> = plan
        .lags
        .iter()
        .copied()
        .filter(|&k| k > 0 && k <= samples)
        .collect();
    if lags.is_empty() {
        lags.insert(samples.max(1));
    }
    if !plan.fs {
        // Known before the run: no marks but the longest lag's.
        let longest = *lags.last().expect("not empty");
        lags = BTreeSet::from([longest]);
    }
    lags
}

/// The lag the snapshot's displacements are over, in samples, among the
/// `candidates`: the job's own tau, the first lag where its Fs has fallen
/// to the level that defines tau, when it is a candidate; else the longest.
/// `n` and `sum_fs` are the job's sums per lag.
pub(super) fn snapshot_lag(
    spec: &JobSpec,
    candidates: &BTreeSet<u64>,
    n: &[u64],
    sum_fs: &[f64],
) -> Option<u64> {
    let longest = candidates.last().copied()?;
    let plan = spec.sampling_plan();
    if spec.observe.snapshot_lag.is_some() || !plan.fs {
        return Some(longest);
    }
    let own = plan
        .lags
        .iter()
        .zip(n.iter().zip(sum_fs))
        .find(|&(&lag, (&n, &sum))| lag > 0 && n > 0 && sum / n as f64 <= TAU_LEVEL)
        .map(|(&lag, _)| lag);
    Some(own.filter(|k| candidates.contains(k)).unwrap_or(longest))
}

/// A lag of `samples` in time units, without the rounding noise of the
/// product (`63 x 0.1` is 6.3, not 6.300000000000001).
pub(super) fn lag_time(samples: u64, dt_sample: f64) -> f64 {
    (samples as f64 * dt_sample * 1e9).round() / 1e9
}

/// The number of whole samples in a run of `spec`.
pub(super) fn sample_count(spec: &JobSpec) -> u64 {
    (spec.run.t_run / spec.run.dt).round() as u64 / spec.sampling_plan().steps_per_sample
}

/// Runs one job to its result. Deterministic: the same spec gives the same
/// result, bit for bit, but for `wall_seconds`.
pub fn run_job(spec: &JobSpec) -> Result<JobResult, JobError> {
    run_job_until(spec, &AtomicBool::new(false))
}

/// [`run_job`] that gives up with [`JobError::Cancelled`] soon after `stop`
/// turns true (it is read every sample and every 10 000 other steps); the
/// result, when there is one, is the same.
pub fn run_job_until(spec: &JobSpec, stop: &AtomicBool) -> Result<JobResult, JobError> {
    let never = AtomicBool::new(false);
    let control = Control {
        stop,
        pause: &never,
        save_now: &never,
        save: None,
        resume: None,
        keep_final: false,
    };
    match run_job_with(spec, control)? {
        Finished::Done(result, _) => Ok(*result),
        Finished::Paused(_) => unreachable!("no pause was asked for"),
    }
}

/// How a run may be stopped, and where it starts.
pub struct Control<'a> {
    /// Give up (no result, no checkpoint).
    pub stop: &'a AtomicBool,
    /// Stop with a checkpoint at the next sample (or stretch of the
    /// equilibration).
    pub pause: &'a AtomicBool,
    /// Hand a checkpoint to `save` at the next sample and go on (the flag is
    /// cleared): periodic checkpoints, so a killed run loses only the time
    /// since the last one.
    pub save_now: &'a AtomicBool,
    pub save: Option<&'a (dyn Fn(Box<Checkpoint>) + Sync)>,
    /// Continue from this checkpoint (of this job, or of a shorter run of it).
    pub resume: Option<Checkpoint>,
    /// Also hand back the checkpoints a longer run of the job can continue
    /// from ([`Kept`]).
    pub keep_final: bool,
}

/// How a run ended.
pub enum Finished {
    /// The result, and the kept checkpoints if they were asked for.
    Done(Box<JobResult>, Option<Kept>),
    /// Paused on request; continue with [`Control::resume`].
    Paused(Box<Checkpoint>),
}

/// Where a run stands: what a checkpoint of it holds.
struct Progress {
    sim: Simulation,
    /// Equilibration steps taken.
    equil_steps: u64,
    /// T1s of the equilibration (0 until it ends).
    t1_equil: u64,
    /// Samples taken.
    samples: u64,
    /// `None` until the sampled run begins.
    sampler: Option<Sampler>,
    /// The snapshot's displacements, once its window has begun.
    tracker: Option<DisplacementTracker>,
    /// What this job had cost before this run took it up.
    spent: Spent,
}

/// The sampled run's shape: its plan and samples, the snapshot's candidate
/// lags (in samples), and whether any sample is taken.
struct SampledRun<'a> {
    plan: &'a SamplingPlan,
    samples: u64,
    candidates: &'a BTreeSet<u64>,
    sampling: bool,
}

/// Time a job has cost: wall seconds, and CPU seconds of the thread that
/// ran it (a core's time, whatever else the machine runs: the wall time
/// grows with the machine's load, this does not).
#[derive(Clone, Copy, Debug)]
struct Spent {
    wall: f64,
    /// `None` once a part of the job ran unmeasured (a checkpoint of a
    /// release before CPU time was kept): its cost is then its wall time.
    cpu: Option<f64>,
}

impl Default for Spent {
    fn default() -> Self {
        Spent {
            wall: 0.0,
            cpu: Some(0.0),
        }
    }
}

impl Spent {
    /// What a result or checkpoint records: the CPU seconds, 0 where
    /// unmeasured. A job on a team of `threads` costs that many cores for
    /// its wall time (the members spin between passes, and their clocks
    /// are not the job's thread's).
    fn cpu_seconds(self, threads: u32) -> f64 {
        if threads > 1 {
            self.wall * f64::from(threads)
        } else {
            self.cpu.unwrap_or(0.0)
        }
    }
}

/// The clocks of one run of a job, started when the run took it up.
struct Clocks {
    wall: Instant,
    cpu: f64,
}

impl Clocks {
    fn start() -> Clocks {
        Clocks {
            wall: Instant::now(),
            cpu: thread_cpu_seconds(),
        }
    }

    /// `before` and this run so far.
    fn spent(&self, before: Spent) -> Spent {
        Spent {
            wall: before.wall + self.wall.elapsed().as_secs_f64(),
            cpu: before
                .cpu
                .map(|cpu| cpu + (thread_cpu_seconds() - self.cpu).max(0.0)),
        }
    }
}

/// CPU time of the calling thread, in seconds.
fn thread_cpu_seconds() -> f64 {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::ThreadCPUTime);
    t.tv_sec as f64 + 1e-9 * t.tv_nsec as f64
}

impl Progress {
    /// A fresh start: the seed's mesh (relaxed if the spec asks), nothing
    /// run yet.
    fn start(spec: &JobSpec) -> Result<Progress, JobError> {
        let mut streams = JobStreams::from_seed(spec.seed);
        let mut mesh = initial_mesh(spec.n, spec.p0, &mut streams)?;
        if spec.model.initial == InitialState::Relaxed {
            mesh = relax(mesh, &spec.dynamics())?.0;
        }
        Ok(Progress {
            sim: Simulation::new(mesh, spec.dynamics(), streams.noise)?,
            equil_steps: 0,
            t1_equil: 0,
            samples: 0,
            sampler: None,
            tracker: None,
            spent: Spent::default(),
        })
    }

    /// Where `c` left off, for a run of `spec` of `samples` samples whose
    /// snapshot window opens `longest` samples before its end. The
    /// checkpoint is this job's (a pause) or a shorter run's of it.
    fn resume(
        spec: &JobSpec,
        c: Checkpoint,
        samples: u64,
        longest: Option<u64>,
    ) -> Result<Progress, JobError> {
        c.continues(spec)?;
        if c.samples > samples {
            return Err(JobError::Spec(FieldError::new(
                "t_run",
                "the checkpoint is past the end of this run",
            )));
        }
        // The snapshot's tracker follows the end of the run it was taken
        // of; a longer run starts its own, later.
        let tracker = if c.spec.run.t_run == spec.run.t_run {
            c.tracker
        } else {
            if longest.is_some_and(|k| samples - k < c.samples) {
                return Err(JobError::Spec(FieldError::new(
                    "snapshot_lag",
                    "the longer run's snapshot window begins before the checkpoint; continue from an earlier one, or run the job anew",
                )));
            }
            None
        };
        // A pause of this job carries its time so far; the checkpoint of a
        // shorter run (a job of its own, with its own wall time) does not,
        // so the campaign counts each core-second once.
        let spent = if c.spec == spec.resolved() {
            Spent {
                wall: c.wall_seconds,
                // A checkpoint that ran without measuring CPU time.
                cpu: (c.cpu_seconds > 0.0 || c.wall_seconds == 0.0).then_some(c.cpu_seconds),
            }
        } else {
            Spent::default()
        };
        Ok(Progress {
            sim: Simulation::resume(c.sim, spec.dynamics())?,
            equil_steps: c.equil_steps,
            t1_equil: c.t1_equil,
            samples: c.samples,
            sampler: c.sampler,
            tracker,
            spent,
        })
    }

    /// The equilibration run on to its end under `control`; the checkpoint
    /// where it paused.
    fn equilibrate(
        &mut self,
        spec: &JobSpec,
        control: &Control<'_>,
        clocks: &Clocks,
    ) -> Result<Option<Box<Checkpoint>>, JobError> {
        let equil_total = (spec.run.t_equil / spec.run.dt).round() as u64;
        while self.equil_steps < equil_total {
            if control.stop.load(Ordering::Relaxed) {
                return Err(JobError::Cancelled);
            }
            if control.pause.load(Ordering::Relaxed) {
                return Ok(Some(self.checkpoint(spec, clocks)));
            }
            let chunk = (equil_total - self.equil_steps).min(STOP_CHECK_STEPS);
            self.sim.run_steps(chunk)?;
            self.equil_steps += chunk;
        }
        self.sim.check()?;
        self.t1_equil = self.sim.t1_count;
        Ok(None)
    }

    /// The sampled run on to its last sample under `control`, saving
    /// checkpoints when asked; the checkpoint where it paused.
    fn run_samples(
        &mut self,
        spec: &JobSpec,
        control: &Control<'_>,
        clocks: &Clocks,
        run: &SampledRun<'_>,
    ) -> Result<Option<Box<Checkpoint>>, JobError> {
        let longest = run.candidates.last().copied();
        // Every run goes sample by sample, sampled or not: the stretches change
        // nothing (invariants are checked by the step count), and a pause can
        // come at any of them.
        while self.samples < run.samples {
            if control.stop.load(Ordering::Relaxed) {
                return Err(JobError::Cancelled);
            }
            // A pause, or a periodic save: the same checkpoint of this sample.
            let pausing = control.pause.load(Ordering::Relaxed);
            let saving = control.save.is_some() && control.save_now.swap(false, Ordering::Relaxed);
            if pausing || saving {
                let here = self.checkpoint(spec, clocks);
                match control.save {
                    Some(save) if !pausing => save(here),
                    _ => return Ok(Some(here)),
                }
            }
            let left = run.samples - self.samples;
            if longest == Some(left) {
                self.tracker = Some(DisplacementTracker::start(&mut self.sim)?);
            }
            if let Some(t) = self
                .tracker
                .as_mut()
                .filter(|_| run.candidates.contains(&left))
            {
                t.mark(left);
            }
            self.sim.run_steps(run.plan.steps_per_sample)?;
            if run.sampling {
                let sampler = self.sampler.as_mut().expect("set before the sampled run");
                sampler.sample(&mut self.sim)?;
            }
            if let Some(t) = &mut self.tracker {
                t.observe(&mut self.sim)?;
            }
            self.samples += 1;
        }
        Ok(None)
    }

    /// The result of the run past its last sample: the snapshot taken, and
    /// the steps left after the last whole sample run (until `stop`).
    fn finish(
        self,
        spec: &JobSpec,
        clocks: &Clocks,
        run: &SampledRun<'_>,
        stop: &AtomicBool,
    ) -> Result<JobResult, JobError> {
        let plan = run.plan;
        let steps_per_sample = plan.steps_per_sample;
        let lags: Vec<f64> = plan
            .lags
            .iter()
            .map(|&l| l as f64 * spec.observe.dt_sample)
            .collect();
        let Progress {
            mut sim,
            t1_equil,
            sampler,
            tracker,
            spent,
            ..
        } = self;
        let observations = sampler.expect("set before the sampled run").finish();
        let sums = &observations.sums;
        let snapshot = snapshot_lag(spec, run.candidates, &sums.n, &sums.sum_fs).map(|lag| {
            let displacements = tracker.as_ref().and_then(|t| t.displacements_since(lag));
            snapshot(
                sim.mesh(),
                displacements.as_deref(),
                lag_time(lag, spec.observe.dt_sample),
            )
        });
        // Whatever is left after the last whole sample still runs, so every job
        // covers its t_run.
        let run_steps = (spec.run.t_run / spec.run.dt).round() as u64;
        run_steps_until(&mut sim, run_steps - run.samples * steps_per_sample, stop)?;
        sim.check()?;

        let tracked = plan.fs || plan.msd;
        let keep = |wanted: bool, v: Vec<f64>| if wanted { v } else { Vec::new() };
        let total = clocks.spent(spent);
        Ok(JobResult {
            spec: spec.resolved(),
            sim_version: SIM_VERSION.to_string(),
            n_alpha: spec.n / 2,
            lags: if tracked { lags } else { Vec::new() },
            n: if tracked {
                observations.sums.n
            } else {
                Vec::new()
            },
            sum_fs: keep(plan.fs, observations.sums.sum_fs.clone()),
            sum_fs2: keep(plan.fs, observations.sums.sum_fs2),
            sum_msd: keep(plan.msd, observations.sums.sum_msd),
            t1_count: sim.t1_count - t1_equil,
            t1_count_equil: t1_equil,
            steps: sim.steps,
            wall_seconds: total.wall,
            cpu_seconds: total.cpu_seconds(spec.run.threads),
            mean_shape_index: plan.shape.then_some(observations.mean_shape_index),
            area_sum_rel_error_max: sim.area_sum_rel_error_max,
            rescued_steps: sim.rescued_steps,
            substeps_max: sim.substeps_max,
            snapshot,
            structure: observations.structure,
        })
    }

    /// The checkpoint of this point of the run, `clocks` those of this run.
    fn checkpoint(&self, spec: &JobSpec, clocks: &Clocks) -> Box<Checkpoint> {
        let spent = clocks.spent(self.spent);
        Box::new(Checkpoint {
            spec: spec.resolved(),
            sim_version: SIM_VERSION.to_string(),
            sim: self.sim.state(),
            equil_steps: self.equil_steps,
            t1_equil: self.t1_equil,
            samples: self.samples,
            sampler: self.sampler.clone(),
            tracker: self.tracker.clone(),
            wall_seconds: spent.wall,
            cpu_seconds: spent.cpu_seconds(spec.run.threads),
        })
    }
}

/// Runs a job under `control`: from the start or from a checkpoint, to its
/// result or to a pause. A run paused and continued any number of times
/// gives the result of one run without pauses, bit for bit (but for
/// `wall_seconds` and `cpu_seconds`), and so does a shorter run's final checkpoint continued
/// to a longer `t_run`.
pub fn run_job_with(spec: &JobSpec, mut control: Control<'_>) -> Result<Finished, JobError> {
    spec.validate()?;
    let clocks = Clocks::start();
    let plan = spec.sampling_plan();
    let samples = sample_count(spec);
    let candidates = snapshot_candidates(spec, samples);
    let longest = candidates.last().copied();
    let mut at = match control.resume.take() {
        None => Progress::start(spec)?,
        Some(c) => Progress::resume(spec, c, samples, longest)?,
    };

    if at.sampler.is_none() {
        if let Some(paused) = at.equilibrate(spec, &control, &clocks)? {
            return Ok(Finished::Paused(paused));
        }
    }

    let equilibrated =
        (control.keep_final && at.sampler.is_none()).then(|| at.checkpoint(spec, &clocks));
    if at.sampler.is_none() {
        at.sampler = Some(Sampler::new(plan.clone(), &mut at.sim)?);
    }
    let run = SampledRun {
        plan: &plan,
        samples,
        candidates: &candidates,
        sampling: plan.fs || plan.msd || plan.shape || plan.structure_every > 0,
    };
    if let Some(paused) = at.run_samples(spec, &control, &clocks, &run)? {
        return Ok(Finished::Paused(paused));
    }
    let kept = control.keep_final.then(|| Kept {
        equilibrated,
        last: at.checkpoint(spec, &clocks),
    });
    let result = at.finish(spec, &clocks, &run, control.stop)?;
    Ok(Finished::Done(Box::new(result), kept))
}
