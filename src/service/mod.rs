//! The service: the queue that runs jobs on the local workers, the live
//! analysis that follows their results, the events the dashboard listens
//! to, and the server that starts them together on one store.

pub mod events;
pub mod live;
pub mod queue;
pub mod server;
