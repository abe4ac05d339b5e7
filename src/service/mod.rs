//! The service: the queue that runs jobs on the local workers, the live
//! analysis that follows their results, the events the dashboard listens
//! to, this machine's cost model as the server holds it, and the server
//! that starts them together on one store.

pub mod cost;
pub mod events;
pub mod live;
pub mod queue;
pub mod server;
pub mod targets;
