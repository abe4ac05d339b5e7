//! Scale-out: the pilot worker that pulls jobs from a server over HTTP, and
//! the Slurm launcher that starts pilots on a cluster.

pub mod slurm;
pub mod worker;
