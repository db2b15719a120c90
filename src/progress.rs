//! The progress bars of the long commands (`eval`, `generate`, `train`), one style for all.

use indicatif::{ProgressBar, ProgressStyle};

/// A bar of `len` `unit`s labelled `prefix` on stderr, or a hidden one when `show` is false. Its message
/// (`set_message`) follows the ETA.
#[must_use]
pub fn bar(show: bool, len: usize, unit: &str, prefix: &str) -> ProgressBar {
    let bar = if show { ProgressBar::new(len as u64) } else { ProgressBar::hidden() };
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{{prefix}} [{{bar:40}}] {{pos}}/{{len}} {unit}, {{elapsed}} elapsed, ETA {{eta}} {{msg}}"
        ))
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar.set_prefix(prefix.to_string());
    bar
}
