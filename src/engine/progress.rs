//! The progress display on stderr: one bar per running node (with the op's own progress) on
//! a terminal, one line per finished node otherwise, nothing with `--quiet`.

use super::run_context::Progress;
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::time::Duration;

/// How progress is shown.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProgressMode {
    /// Bars on a terminal, lines otherwise.
    Auto,
    Lines,
    Quiet,
}

/// The display of one `run`.
pub struct Display {
    mode: ProgressMode,
    multi: Option<MultiProgress>,
}

/// A running node's bar.
pub struct NodeBar {
    bar: Option<ProgressBar>,
}

impl Display {
    pub fn new(mode: ProgressMode) -> Self {
        let bars = mode == ProgressMode::Auto && std::io::stderr().is_terminal();
        let multi = bars.then(|| MultiProgress::with_draw_target(ProgressDrawTarget::stderr()));
        let mode = match (mode, bars) {
            (ProgressMode::Auto, false) => ProgressMode::Lines,
            (m, _) => m,
        };
        Self { mode, multi }
    }

    /// A warning: shown even under `--quiet`, without garbling the bars.
    pub fn warn(&self, text: &str) {
        match &self.multi {
            Some(multi) if self.mode != ProgressMode::Quiet => {
                let _ = multi.println(text);
            }
            _ => eprintln!("{text}"),
        }
    }

    /// A message line that does not garble the bars.
    pub fn line(&self, text: &str) {
        match (&self.multi, self.mode) {
            (_, ProgressMode::Quiet) => {}
            (Some(multi), _) => {
                let _ = multi.println(text);
            }
            (None, _) => eprintln!("{text}"),
        }
    }

    /// Starts the bar of a node.
    pub fn start(&self, label: &str, op: &str) -> NodeBar {
        let Some(multi) = &self.multi else {
            return NodeBar { bar: None };
        };
        let bar = multi.add(ProgressBar::new_spinner());
        bar.set_style(
            ProgressStyle::with_template(
                "{spinner} {prefix:.bold} {wide_msg} {pos}/{len} {elapsed}",
            )
            .expect("valid template"),
        );
        bar.set_prefix(op.to_string());
        bar.set_message(label.to_string());
        bar.set_length(0);
        bar.enable_steady_tick(Duration::from_millis(120));
        NodeBar { bar: Some(bar) }
    }
}

impl NodeBar {
    pub fn update(&self, progress: &Progress) {
        if let Some(bar) = &self.bar {
            bar.set_length(progress.total);
            bar.set_position(progress.done);
            if !progress.message.is_empty() {
                bar.set_message(progress.message.clone());
            }
        }
    }

    pub fn finish(self) {
        if let Some(bar) = self.bar {
            bar.finish_and_clear();
        }
    }
}
