//! Pictures of the results (docs/evaluation.md), as PNG (for a quick look, READMEs) and SVG (for
//! the paper). Report layer (figures from plain data): imports only `io`, `env` (data types such as
//! poses) and the rest of `report`, never an algorithm.
//!
//! - [`plots`]: the figures: [`balance_map`], [`heatmap`] (gate maps), [`trajectory`],
//!   [`learning_curves`] and [`line_plot`].
//! - [`animate`]: animation frames of a system's pose ([`animate::render_rgb`]) and real-time
//!   GIFs ([`animate::write_gif`]).
//! - [`curves`]: [`aggregate_runs`], which turns per-seed episode returns into the smoothed
//!   mean with the best and worst seed that a learning curve shows.
//! - `canvas` (private): the embedded font, colours, ranges and tick labels shared by all
//!   figures, and the one place that writes files.

pub mod animate;
mod canvas;
pub mod curves;
mod maps;
pub mod plots;

pub use curves::{CurveSeries, aggregate_runs, learning_curve};
pub use plots::{TrajectorySeries, balance_map, heatmap, learning_curves, line_plot, trajectory};
