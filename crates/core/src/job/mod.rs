//! The job: one `(N, v0, p0, seed)` trajectory with its settings. One schema,
//! used by `avmfss simulate`, the campaign expansion and the service.

mod check;
pub mod checkpoint;
pub mod identity;
mod run;
pub mod sections;
mod spec;

pub use run::{run_job, run_job_until, run_job_with, Control, Finished, JobError};
pub use sections::{default_t_lag_max, Model, Observe, Run};
pub use spec::{whole, FieldError, JobResult, JobSpec, Observable, MAX_SNAPSHOT_CELLS};
