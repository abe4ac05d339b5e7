//! Scale-out: pilots, processes that lease jobs from a server over HTTP and
//! run them on their own threads ([`run`]), the protocol they speak
//! ([`protocol`]), and the Slurm launcher that starts them on a cluster
//! ([`slurm`]). A pilot is not one of the server's local workers: those are
//! threads of the server's own queue.

pub mod protocol;
pub mod run;
pub mod slurm;
