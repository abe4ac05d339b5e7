//! The local worker pool and the reaper.
//!
//! Each worker is a small async task that claims a job, hands the
//! simulation to a rayon thread (never the async runtime), heart-beats the
//! lease while it runs, and stores the result or the failure. On shutdown a
//! worker pauses its running job, writes its checkpoint beside the
//! database and gives the job back to the queue; whoever claims it next
//! continues from the checkpoint, so a restart loses no simulated time.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use tokio::sync::{broadcast, watch, Notify};
use tokio::task::JoinHandle;

use crate::job::checkpoint::{remove_spent, Checkpoint, Kept};
use crate::job::{run_job_with, Control, Finished, JobError, JobResult, JobSpec};
use crate::plan::{default_cache_path, record_job};
use crate::service::events::Event;
use crate::store::{JobCost, JobState, Store};

/// How a job's run on a worker thread ended: its outcome, or its panic.
type RunOutcome = std::thread::Result<Result<Finished, JobError>>;

/// Settings shared by the local pool, the reaper and remote workers.
#[derive(Clone, Copy, Debug)]
pub struct QueueConfig {
    /// Length of a lease; heartbeats renew it every third of it.
    pub lease_secs: f64,
    /// Attempts before a job is `failed` for good.
    pub max_attempts: i64,
    /// How often an idle worker looks for work when not woken.
    pub poll: Duration,
}

impl Default for QueueConfig {
    fn default() -> Self {
        QueueConfig {
            lease_secs: 60.0,
            max_attempts: 3,
            poll: Duration::from_millis(500),
        }
    }
}

/// The handles of everything the queue runs in the background.
pub struct Queue {
    pub store: Store,
    pub config: QueueConfig,
    pub events: broadcast::Sender<Event>,
    /// Woken when jobs are queued, so idle workers need not wait a poll.
    pub wake: Arc<Notify>,
    /// This server instance: the local workers' lease owners carry it.
    pub instance: String,
    /// Where paused jobs' checkpoints are kept.
    pub checkpoints: PathBuf,
}

impl Queue {
    /// Starts `workers` local workers on a rayon pool of as many threads,
    /// and the reaper. They stop when `shutdown` turns true.
    pub fn start(&self, workers: usize, shutdown: watch::Receiver<bool>) -> Vec<JoinHandle<()>> {
        let mut handles = vec![tokio::spawn(reaper(
            self.store.clone(),
            self.config,
            self.wake.clone(),
            shutdown.clone(),
        ))];
        if workers == 0 {
            return handles;
        }
        let threads = Arc::new(
            rayon::ThreadPoolBuilder::new()
                .num_threads(workers)
                .thread_name(|i| format!("avmfss-sim-{i}"))
                .build()
                .expect("a rayon pool"),
        );
        for i in 0..workers {
            let worker = LocalWorker {
                owner: format!("local-{}-{i}", self.instance),
                store: self.store.clone(),
                config: self.config,
                events: self.events.clone(),
                wake: self.wake.clone(),
                threads: threads.clone(),
                checkpoints: self.checkpoints.clone(),
            };
            handles.push(tokio::spawn(worker.run(shutdown.clone())));
        }
        handles
    }
}

struct LocalWorker {
    owner: String,
    store: Store,
    config: QueueConfig,
    events: broadcast::Sender<Event>,
    wake: Arc<Notify>,
    threads: Arc<rayon::ThreadPool>,
    checkpoints: PathBuf,
}

impl LocalWorker {
    async fn run(self, mut shutdown: watch::Receiver<bool>) {
        while !*shutdown.borrow() {
            match self.store.claim(&self.owner, self.config.lease_secs).await {
                Ok(Some(job)) => {
                    if let Err(e) = self.work(job, &mut shutdown).await {
                        tracing::error!(owner = %self.owner, "worker store error: {e}");
                        tokio::time::sleep(self.config.poll).await;
                    }
                }
                Ok(None) => {
                    tokio::select! {
                        _ = self.wake.notified() => {}
                        _ = tokio::time::sleep(self.config.poll) => {}
                        _ = shutdown.changed() => {}
                    }
                }
                Err(e) => {
                    tracing::error!(owner = %self.owner, "claim failed: {e}");
                    tokio::time::sleep(self.config.poll).await;
                }
            }
        }
    }

    async fn work(
        &self,
        job: crate::store::Claimed,
        shutdown: &mut watch::Receiver<bool>,
    ) -> Result<(), crate::store::StoreError> {
        let spec: JobSpec = match serde_json::from_str(&job.spec) {
            Ok(s) => s,
            Err(e) => {
                let error = format!("stored job spec unreadable: {e}");
                self.store.fail(&job.hash, &job.token, &error, 1).await?;
                return Ok(());
            }
        };
        // Set when another copy of the job was accepted: the run stops.
        let stop = Arc::new(AtomicBool::new(false));
        // Set on shutdown: the run stops with a checkpoint.
        let pause = Arc::new(AtomicBool::new(false));
        let mut rx = self.spawn_run(spec, &job, stop.clone(), pause.clone());
        let mut heartbeat =
            tokio::time::interval(Duration::from_secs_f64(self.config.lease_secs / 3.0));
        heartbeat.tick().await;
        let outcome = loop {
            tokio::select! {
                outcome = &mut rx => break outcome,
                _ = heartbeat.tick() => self.beat(&job, &stop).await,
                _ = shutdown.changed() => {
                    return self.pause_on_shutdown(&job, &mut rx, (&stop, &pause)).await;
                }
            }
        };
        match outcome {
            Ok(Ok(Ok(Finished::Done(result, kept)))) => self.finish(&job, &result, kept).await,
            Ok(Ok(Ok(Finished::Paused(_)))) => Ok(()),
            Ok(Ok(Err(JobError::Cancelled))) => Ok(()),
            Ok(Ok(Err(error))) => {
                self.failed(&job, &error.to_string(), error.is_deterministic())
                    .await
            }
            Ok(Err(_panic)) => self.failed(&job, "the simulation panicked", false).await,
            Err(_dropped) => {
                self.failed(&job, "the simulation thread vanished", false)
                    .await
            }
        }
    }

    /// The job run on the worker's threads under `stop` and `pause`, from
    /// its checkpoint where it has one; its outcome (or its panic) comes on
    /// the channel.
    fn spawn_run(
        &self,
        spec: JobSpec,
        job: &crate::store::Claimed,
        stop_run: Arc<AtomicBool>,
        pause_run: Arc<AtomicBool>,
    ) -> tokio::sync::oneshot::Receiver<RunOutcome> {
        let (tx, rx) = tokio::sync::oneshot::channel();
        let (dir, hash, extends) = (
            self.checkpoints.clone(),
            job.hash.clone(),
            job.extends.clone(),
        );
        let keep_final = job.keep_checkpoints;
        self.threads.spawn(move || {
            let outcome = std::panic::catch_unwind(|| {
                let resume = Checkpoint::to_continue(&dir, &hash, extends.as_deref(), &spec);
                if let Some(c) = &resume {
                    tracing::info!(job = %hash, t = c.sim.time, "continuing from its checkpoint");
                }
                let whole = resume.is_none();
                let outcome = run_job_with(
                    &spec,
                    Control {
                        stop: &stop_run,
                        pause: &pause_run,
                        save_now: &AtomicBool::new(false),
                        save: None,
                        resume,
                        keep_final,
                    },
                );
                // A job run from its start tells this host's cost model
                // what it cost.
                if let (true, Ok(Finished::Done(result, _))) = (whole, &outcome) {
                    if let Err(e) = record_job(&default_cache_path(), &spec, result.core_seconds())
                    {
                        tracing::warn!(job = %hash, "cost model not updated: {e:#}");
                    }
                }
                outcome
            });
            let _ = tx.send(outcome);
        });
        rx
    }

    /// One heartbeat of the job's lease. A failed beat (a busy or briefly
    /// broken database) is tried again at the next tick; even a lost lease
    /// does not stop the run, since its result is still accepted while the
    /// job is not done. A job done elsewhere sets `stop`.
    async fn beat(&self, job: &crate::store::Claimed, stop: &AtomicBool) {
        match self
            .store
            .heartbeat(&job.hash, &job.token, self.config.lease_secs)
            .await
        {
            Ok(true) => {}
            Ok(false) => match self.store.job_state(&job.hash).await {
                Ok(Some(JobState::Done)) => {
                    tracing::info!(job = %job.hash, "finished elsewhere; stopping the run");
                    stop.store(true, Ordering::Relaxed);
                }
                _ => tracing::warn!(job = %job.hash, "lease lost; finishing the run anyway"),
            },
            Err(e) => tracing::warn!(job = %job.hash, "heartbeat failed ({e}); trying again"),
        }
    }

    /// On shutdown the run pauses at its next sample (milliseconds); its
    /// checkpoint is kept and the job goes back to the queue. A run that
    /// finished just then delivers its result; one that does not pause in
    /// time is stopped.
    async fn pause_on_shutdown(
        &self,
        job: &crate::store::Claimed,
        rx: &mut tokio::sync::oneshot::Receiver<RunOutcome>,
        (stop, pause): (&AtomicBool, &AtomicBool),
    ) -> Result<(), crate::store::StoreError> {
        pause.store(true, Ordering::Relaxed);
        let paused =
            tokio::time::timeout(Duration::from_secs_f64(self.config.lease_secs), rx).await;
        match paused {
            Ok(Ok(Ok(Ok(Finished::Paused(c))))) => {
                let path = self
                    .checkpoints
                    .join(Checkpoint::file_name(&job.hash, c.sim.time));
                match c.write(&path) {
                    Ok(()) => {
                        tracing::info!(job = %job.hash, t = c.sim.time, "checkpoint written on shutdown")
                    }
                    Err(e) => tracing::error!(job = %job.hash, "checkpoint not written: {e}"),
                }
            }
            // It finished just now: the result counts.
            Ok(Ok(Ok(Ok(Finished::Done(result, kept))))) => {
                return self.finish(job, &result, kept).await;
            }
            _ => stop.store(true, Ordering::Relaxed),
        }
        self.store.release(&job.hash, &job.token).await?;
        tracing::info!(job = %job.hash, "returned to the queue on shutdown");
        Ok(())
    }

    /// Delivers a result; the checkpoints a longer run would continue from
    /// are kept if asked for, and the rest (its pauses', the shorter run's
    /// it continued) are spent.
    async fn finish(
        &self,
        job: &crate::store::Claimed,
        result: &JobResult,
        kept: Option<Kept>,
    ) -> Result<(), crate::store::StoreError> {
        // Only a result this delivery stored settles the checkpoints: one
        // that failed its checks keeps none, and another copy's deliverer
        // settles its own.
        if !self.deliver(job, result).await? {
            return Ok(());
        }
        if let Some(kept) = &kept {
            if let Err(e) = kept.write(&self.checkpoints, &job.hash) {
                tracing::error!(job = %job.hash, "kept checkpoints not written: {e}");
            }
        }
        remove_spent(
            &self.checkpoints,
            &job.hash,
            job.extends.as_deref(),
            kept.is_some(),
        );
        Ok(())
    }

    /// Stores a result; true when this copy was the one stored.
    async fn deliver(
        &self,
        job: &crate::store::Claimed,
        result: &JobResult,
    ) -> Result<bool, crate::store::StoreError> {
        // The pool's results pass the same checks as a pilot's.
        if let Err(e) = result.check(&job.hash) {
            let reason = format!("result.{}: {}", e.field, e.message);
            self.store.record_bad_result(&job.hash, &reason).await?;
            self.failed(
                job,
                &format!("the result failed its checks: {reason}"),
                false,
            )
            .await?;
            return Ok(false);
        }
        let text = serde_json::to_string(result).expect("results serialise");
        // A finished result is worth retrying for: a database error (a full
        // disk, a lock held too long) is tried again with backoff, up to a
        // lease length, before the job is left to the reaper.
        let mut wait = Duration::from_millis(100);
        let started = std::time::Instant::now();
        let stored = loop {
            match self
                .store
                .complete(
                    &job.hash,
                    &job.token,
                    &self.owner,
                    &text,
                    JobCost::of(result),
                )
                .await
            {
                Ok(stored) => break stored,
                Err(e) if started.elapsed().as_secs_f64() < self.config.lease_secs => {
                    tracing::warn!(job = %job.hash, "storing the result failed ({e}); retrying in {wait:?}");
                    tokio::time::sleep(wait).await;
                    wait = (wait * 2).min(Duration::from_secs(5));
                }
                Err(e) => return Err(e),
            }
        };
        match stored {
            Some(finished) => {
                let _ = self.events.send(Event::JobDone(finished));
                Ok(true)
            }
            None => {
                tracing::info!(job = %job.hash, "result not needed: another copy was accepted first");
                Ok(false)
            }
        }
    }

    /// Records a failed attempt; a deterministic failure (the same spec
    /// breaks the same way anywhere) is final at once, others are retried
    /// up to the attempt limit.
    async fn failed(
        &self,
        job: &crate::store::Claimed,
        error: &str,
        deterministic: bool,
    ) -> Result<(), crate::store::StoreError> {
        tracing::warn!(job = %job.hash, attempt = job.attempts, deterministic, "job failed: {error}");
        let attempts = if deterministic {
            1
        } else {
            self.config.max_attempts
        };
        self.store
            .fail(&job.hash, &job.token, error, attempts)
            .await?;
        let _ = self.events.send(Event::JobFailed {
            hash: job.hash.clone(),
            error: error.to_string(),
        });
        Ok(())
    }
}

/// Returns jobs with expired leases to the queue, every quarter lease.
async fn reaper(
    store: Store,
    config: QueueConfig,
    wake: Arc<Notify>,
    mut shutdown: watch::Receiver<bool>,
) {
    let period = Duration::from_secs_f64((config.lease_secs / 4.0).clamp(0.2, 15.0));
    while !*shutdown.borrow() {
        match store.reap(config.max_attempts).await {
            Ok(0) => {}
            Ok(k) => {
                tracing::info!("reaped {k} job(s) with expired leases");
                wake.notify_waiters();
            }
            Err(e) => tracing::error!("reaper: {e}"),
        }
        tokio::select! {
            _ = tokio::time::sleep(period) => {}
            _ = shutdown.changed() => {}
        }
    }
}
