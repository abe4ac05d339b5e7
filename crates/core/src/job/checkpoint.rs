//! Checkpoints: a job stopped at a sample boundary (or between stretches of
//! its equilibration), with everything it needs to go on: the trajectory's
//! state (mesh, polarities, the noise stream), the sampler's open time
//! origins and sums, the snapshot's tracker, and how far it got. Continued
//! under the same spec, or a longer `t_run`, the job's result is bitwise
//! that of a run without the stop.
//!
//! On disk a checkpoint is one line `avmfss-checkpoint 1 sha256=<hex>`
//! followed by its JSON (numbers round-trip exactly); a file whose payload
//! does not match its checksum is refused.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::sim::observe::Sampler;
use crate::sim::snapshot::DisplacementTracker;
use crate::sim::SimState;

use super::identity::job_hash;
use super::spec::{FieldError, JobSpec};

/// Where a stopped job stands.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Checkpoint {
    /// The resolved spec of the run it was taken of.
    pub spec: JobSpec,
    pub sim_version: String,
    pub sim: SimState,
    /// Steps of the equilibration done.
    pub equil_steps: u64,
    /// The T1 count at the end of the equilibration (once it ended).
    pub t1_equil: u64,
    /// Samples of the sampled run done (its sampler exists once it began).
    pub samples: u64,
    pub sampler: Option<Sampler>,
    pub tracker: Option<DisplacementTracker>,
    /// Wall time spent on the job so far.
    pub wall_seconds: f64,
    /// CPU time of the threads that ran it so far (absent from checkpoints
    /// of releases before it was measured: 0).
    #[serde(default)]
    pub cpu_seconds: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not a checkpoint: {why}")]
    Format { path: PathBuf, why: String },
}

const MAGIC: &str = "avmfss-checkpoint 1 sha256=";

impl Checkpoint {
    /// Whether this checkpoint can continue `spec`: the same job but, at
    /// most, a longer run. The error names what differs.
    pub fn continues(&self, spec: &JobSpec) -> Result<(), FieldError> {
        let wanted = spec.resolved();
        if self.sim_version != crate::sim::SIM_VERSION {
            return Err(FieldError::new(
                "checkpoint",
                format!(
                    "was written by simulator {}, this is {}",
                    self.sim_version,
                    crate::sim::SIM_VERSION
                ),
            ));
        }
        let mut same = self.spec.clone();
        same.run.t_run = wanted.run.t_run;
        // Threads change no bit of a trajectory.
        same.run.threads = wanted.run.threads;
        // Taken before the sampled run began (in or at the end of the
        // equilibration), it fixes nothing of what is measured: the run's
        // length and the observables may change, `t_lag_max` included.
        if self.sampler.is_none() {
            same.observe = wanted.observe.clone();
        } else if wanted.run.t_run < self.spec.run.t_run {
            return Err(FieldError::new(
                "t_run",
                format!(
                    "the checkpoint is of a run of t_run = {}; a continuation cannot be shorter, got {}",
                    self.spec.run.t_run, wanted.run.t_run
                ),
            ));
        }
        if same != wanted {
            return Err(FieldError::new(
                "checkpoint",
                format!(
                    "was taken of job {} and cannot continue this spec: only t_run may change (and, from the end of the equilibration, the observables; t_lag_max is resolved from t_run when left out: give it explicitly to extend a run)",
                    job_hash(&self.spec)
                ),
            ));
        }
        Ok(())
    }

    /// Writes the checkpoint to `path` (through a temporary file and a
    /// rename, so a crash leaves the old file or the new, never half).
    pub fn write(&self, path: &Path) -> Result<(), CheckpointError> {
        let io = |source| CheckpointError::Io {
            path: path.to_path_buf(),
            source,
        };
        let payload = serde_json::to_vec(self).expect("a checkpoint serialises");
        let digest = hex(&Sha256::digest(&payload));
        let mut bytes = format!("{MAGIC}{digest}\n").into_bytes();
        bytes.extend_from_slice(&payload);
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let partial = path.with_extension("partial");
        std::fs::write(&partial, &bytes).map_err(io)?;
        std::fs::rename(&partial, path).map_err(io)
    }

    /// Reads a checkpoint written by [`Checkpoint::write`], checking its sum.
    pub fn read(path: &Path) -> Result<Checkpoint, CheckpointError> {
        let format = |why: String| CheckpointError::Format {
            path: path.to_path_buf(),
            why,
        };
        let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let newline = bytes
            .iter()
            .position(|&b| b == b'\n')
            .ok_or_else(|| format("no header line".into()))?;
        let header = std::str::from_utf8(&bytes[..newline]).map_err(|e| format(e.to_string()))?;
        let digest = header
            .strip_prefix(MAGIC)
            .ok_or_else(|| format(format!("the header is '{header}'")))?;
        let payload = &bytes[newline + 1..];
        if hex(&Sha256::digest(payload)) != digest {
            return Err(format(
                "its checksum does not match: the file is damaged".into(),
            ));
        }
        serde_json::from_slice(payload).map_err(|e| format(e.to_string()))
    }

    /// The latest checkpoint of job `hash` in `dir` that continues `spec`, if
    /// any (files that do not, or are damaged, are logged and passed over).
    pub fn latest(dir: &Path, hash: &str, spec: &JobSpec) -> Option<Checkpoint> {
        let mut found: Vec<Checkpoint> = Checkpoint::files_of(dir, hash)
            .into_iter()
            .filter_map(|path| match Checkpoint::read(&path) {
                Ok(c) => match c.continues(spec) {
                    Ok(()) => Some(c),
                    // Expected where a job keeps two (the end of a run does
                    // not continue longer lags; its equilibration does).
                    Err(e) => {
                        tracing::debug!(
                            job = hash,
                            "checkpoint {} passed over: {e}",
                            path.display()
                        );
                        None
                    }
                },
                Err(e) => {
                    tracing::warn!(job = hash, "checkpoint passed over: {e}");
                    None
                }
            })
            .collect();
        found.sort_by_key(|c| c.sim.steps);
        found.pop()
    }

    /// The checkpoint files of job `hash` in `dir`.
    pub fn files_of(dir: &Path, hash: &str) -> Vec<PathBuf> {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return Vec::new();
        };
        entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with(&format!("{hash}-")) && n.ends_with(".ckpt"))
            })
            .collect()
    }

    /// The file name of a checkpoint of job `hash` at simulated time `t`.
    pub fn file_name(hash: &str, t: f64) -> String {
        format!("{hash}-t{t:.3}.ckpt")
    }

    /// The checkpoint a job of `hash` continues from: its own latest (it
    /// was paused), else the latest of the job it extends that continues
    /// `spec` (the end of the shorter run, or of its equilibration).
    pub fn to_continue(
        dir: &Path,
        hash: &str,
        extends: Option<&str>,
        spec: &JobSpec,
    ) -> Option<Checkpoint> {
        Checkpoint::latest(dir, hash, spec)
            .or_else(|| extends.and_then(|parent| Checkpoint::latest(dir, parent, spec)))
    }
}

/// The checkpoints a finished job keeps for a longer run of it: the end of
/// its equilibration (a run with longer lags starts there) and its end (a
/// longer run with the same lags goes on from there).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Kept {
    /// Absent when the run itself began from a later checkpoint.
    pub equilibrated: Option<Box<Checkpoint>>,
    pub last: Box<Checkpoint>,
}

impl Kept {
    /// File names of the kept checkpoints of job `hash`; a finished job's
    /// other checkpoints are spent.
    pub fn file_names(hash: &str) -> [String; 2] {
        [
            format!("{hash}-equilibrated.ckpt"),
            format!("{hash}-final.ckpt"),
        ]
    }

    /// Writes them to `dir` under [`Kept::file_names`].
    pub fn write(&self, dir: &Path, hash: &str) -> Result<(), CheckpointError> {
        let [equilibrated, last] = Kept::file_names(hash);
        if let Some(c) = &self.equilibrated {
            c.write(&dir.join(equilibrated))?;
        }
        self.last.write(&dir.join(last))
    }
}

/// Removes the spent checkpoints of a finished job: all of `hash`'s but,
/// with `keep`, those [`Kept::write`] wrote, and all of the job it extends
/// (its own kept ones now carry the longer run).
pub fn remove_spent(dir: &Path, hash: &str, extends: Option<&str>, keep: bool) {
    let kept = Kept::file_names(hash);
    // A run continued from the end of a shorter one did not pass its
    // equilibration: the shorter run's end of it is still the one a run
    // with longer lags starts from.
    if let (true, Some(parent)) = (keep, extends) {
        let own = dir.join(&kept[0]);
        if !own.exists() {
            let _ = std::fs::rename(dir.join(&Kept::file_names(parent)[0]), own);
        }
    }
    let spent = Checkpoint::files_of(dir, hash).into_iter().filter(|p| {
        !(keep
            && p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| kept.iter().any(|k| k == n)))
    });
    let parent = extends
        .map(|h| Checkpoint::files_of(dir, h))
        .unwrap_or_default();
    for path in spent.chain(parent) {
        let _ = std::fs::remove_file(path);
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
