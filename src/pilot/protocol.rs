//! The wire types of the pilot routes (`/api/workers/...`): the server
//! decodes them, the pilot (`pilot::run`) encodes them, so the two
//! cannot drift apart. Unknown fields are refused; the version header is
//! read first, so a pilot of another release is told about the versions,
//! not about a field.

use serde::{Deserialize, Serialize};

use crate::job::checkpoint::{Checkpoint, Kept};
use crate::job::JobResult;

/// The header every pilot request carries its protocol version in.
pub const PROTOCOL_HEADER: &str = "avmfss-protocol";

/// This release's pilot protocol. Version 2 added the kept checkpoints
/// (`Lease::keep_checkpoints`, `Delivery::kept`) and the header itself;
/// version 3 `Failure::deterministic`.
pub const PROTOCOL_VERSION: u32 = 3;

/// The largest body a pilot may send (a result, a checkpoint): a result is
/// a few kB of sums, but a snapshot adds about 320 bytes a cell, and a
/// checkpoint holds every open time origin's positions.
pub const MAX_BODY_BYTES: usize = 64 << 20;

/// The oldest version the server still accepts: the earlier releases'
/// pilots (version 1, which sent no header, and 2) speak subsets of 3.
pub const OLDEST_PROTOCOL: u32 = 1;

/// `POST /api/workers/lease`.
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct LeaseRequest {
    /// A name for the worker, unique across workers (e.g. host and Slurm job).
    pub worker: String,
}

/// The answer to a lease: the spec to run and the lease that covers it.
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Lease {
    pub hash: String,
    /// The job spec; kept as JSON here, so that a pilot that cannot read
    /// it can still fail the job by its hash and token.
    #[schema(value_type = crate::job::JobSpec)]
    pub spec: serde_json::Value,
    pub token: String,
    pub attempts: i64,
    /// Heartbeat at least every third of this.
    pub lease_secs: f64,
    /// Where an earlier run of the job paused: continue from it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub checkpoint: Option<Box<Checkpoint>>,
    /// The job's campaign extends runs: deliver the checkpoints a longer
    /// run continues from with the result (`Delivery::kept`).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub keep_checkpoints: bool,
}

/// `POST /api/workers/checkpoint`: a paused job's checkpoint, handed back
/// with its lease (at the end of a pilot's allocation).
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Paused {
    pub hash: String,
    pub token: String,
    #[schema(value_type = Object)]
    pub checkpoint: Box<Checkpoint>,
    /// A periodic checkpoint: the run goes on and keeps its lease (renewed
    /// by this call); false (the default) hands the job back.
    #[serde(default)]
    pub keep_lease: bool,
}

/// `POST /api/workers/heartbeat`.
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Heartbeat {
    pub hash: String,
    pub token: String,
}

/// `POST /api/workers/result`.
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Delivery {
    pub hash: String,
    pub token: String,
    /// The pilot's name, recorded when its lease has moved on.
    pub worker: Option<String>,
    pub result: JobResult,
    /// Sent when the lease asked for them (`keep_checkpoints`): kept beside
    /// the database, so a longer run continues instead of starting over.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub kept: Option<Kept>,
}

/// `POST /api/workers/fail`.
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Failure {
    pub hash: String,
    pub token: String,
    pub error: String,
    /// The same spec fails the same way anywhere (it is refused, or the run
    /// broke): failed at once instead of retried. Absent (earlier pilots):
    /// retried.
    #[serde(default)]
    pub deterministic: bool,
}

/// The answer to a heartbeat that renewed the lease.
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Renewed {
    pub ok: bool,
    pub lease_secs: f64,
}

/// The answer to a result that was stored.
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Accepted {
    pub accepted: bool,
    /// The kept checkpoints sent with it were stored (false when none were
    /// sent, or when they were not of this job: the result counts anyway).
    #[serde(default)]
    pub checkpoints_kept: bool,
}

/// The answer to a failure that was recorded.
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Recorded {
    pub recorded: bool,
}
