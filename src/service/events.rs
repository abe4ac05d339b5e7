//! The events the service tells its live views (the analysis refreshers,
//! the dashboard's event stream): produced by the queue, the pilot routes,
//! the campaign routes and the live analysis, so they belong to none of them.

use crate::store::FinishedJob;

/// What the service tells its live views.
#[derive(Clone, Debug, serde::Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Event {
    /// A job's result was accepted.
    JobDone(FinishedJob),
    /// An attempt failed (the job may be queued again).
    JobFailed { hash: String, error: String },
    /// A campaign was submitted, extended or cancelled.
    Campaign { id: i64 },
    /// A state point's analysis (and its p0's collapses and fits) changed.
    StatePoint {
        campaign: i64,
        p0: f64,
        v0: f64,
        #[serde(rename = "N")]
        n: usize,
    },
}

impl Event {
    /// The SSE event name (the same as the JSON `type`).
    pub fn name(&self) -> &'static str {
        match self {
            Event::JobDone(_) => "job_done",
            Event::JobFailed { .. } => "job_failed",
            Event::Campaign { .. } => "campaign",
            Event::StatePoint { .. } => "state_point",
        }
    }
}
