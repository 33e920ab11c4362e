//! Reports: tables rendered from cell values (Markdown, CSV, LaTeX booktabs, JSON), figures
//! (bar charts and heat maps as SVG and PNG, with their words in both; Fig. B2's
//! waypoint-overlay contact sheet), success cells (one evaluation's, replicates pooled) and
//! interval estimates of success rates (Wilson, paired bootstrap). Plain domain code: cells
//! arrive as JSON objects of named numbers, pictures as `RgbImage`s.

pub mod figure;
pub mod heat_map;
pub mod overlay_sheet;
pub mod raster_text;
pub mod statistics;
pub mod success;
pub mod table;
