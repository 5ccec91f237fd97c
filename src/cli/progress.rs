//! Progress bars of long commands.

use indicatif::{ProgressBar, ProgressStyle};

/// A bar over `scenes` scenes with elapsed time, rate and estimated time left (drawn on
/// stderr, hidden when it is not a terminal).
pub fn scenes_bar(scenes: usize) -> ProgressBar {
    let bar = ProgressBar::new(scenes as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} scenes ({per_sec}, eta {eta})",
        )
        .expect("valid progress template"),
    );
    bar
}
