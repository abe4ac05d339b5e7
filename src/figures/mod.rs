//! Figures as SVG, free of I/O and of HTTP: the plot renderer (`svg`) and
//! a campaign's figures (`campaign`), drawn from its analysis. The
//! dashboard serves them, `avmfss run` writes them, the studies draw with
//! the same renderer.

mod campaign;
pub mod svg;

pub use campaign::{figure, FIGURES};
