//! The studies of what accuracy costs: [`accuracy`] (time step, integrator
//! and seeds against core-hours) and [`sensitivity`] (what each unstated
//! convention of the model does to tau and chi4); [`stability`] (where the
//! explicit step holds, and what a crush costs); [`calibrate`] (the
//! conventions fitted to a study's published curve).

pub mod accuracy;
pub mod calibrate;
pub mod sensitivity;
pub mod stability;
