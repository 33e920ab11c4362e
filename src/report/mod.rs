//! Reports: tables rendered from cell values (Markdown, CSV, LaTeX booktabs, JSON) and
//! figures (bar charts as SVG and PNG, Fig. B2's waypoint-overlay contact sheet), and interval
//! estimates of success rates (Wilson, paired bootstrap). Plain domain
//! code: cells arrive as JSON objects of named numbers, pictures as `RgbImage`s.

pub mod figure;
pub mod overlay_sheet;
pub mod statistics;
pub mod table;
