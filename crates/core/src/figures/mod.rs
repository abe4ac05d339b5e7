//! Figures as SVG, free of I/O and of HTTP: the plot renderer (`svg`), a
//! campaign's figures (`campaign`), drawn from its analysis, and the numbers
//! behind them (`data`). The
//! dashboard serves them, `avmfss run` writes them, the studies draw with
//! the same renderer.

mod campaign;
pub mod data;
pub mod monolayer;
pub mod svg;

pub use campaign::{figure, Drawing, Figure, Section, FIGURES};
