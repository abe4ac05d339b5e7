//! The wire types of the pilot routes (`/api/workers/...`): the server
//! decodes them, the pilot (`remote::worker`) encodes them, so the two
//! cannot drift apart. Unknown fields are refused.

use serde::{Deserialize, Serialize};

use crate::job::checkpoint::Checkpoint;
use crate::job::JobResult;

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
}

/// `POST /api/workers/fail`.
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Failure {
    pub hash: String,
    pub token: String,
    pub error: String,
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
}

/// The answer to a failure that was recorded.
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Recorded {
    pub recorded: bool,
}
