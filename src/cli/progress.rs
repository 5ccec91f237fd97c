//! Progress bars of long commands.

use indicatif::{ProgressBar, ProgressStyle};

/// A bar over `scenes` scenes with elapsed time, rate and estimated time left (drawn on
/// stderr, hidden when it is not a terminal).
pub fn scenes_bar(scenes: usize) -> ProgressBar {
    bar(scenes, "scenes")
}

/// The same over `images` images.
pub fn images_bar(images: usize) -> ProgressBar {
    bar(images, "images")
}

/// The same over `picks` picks.
pub fn picks_bar(picks: usize) -> ProgressBar {
    bar(picks, "picks")
}

/// The same over `worlds` dropped worlds.
pub fn worlds_bar(worlds: usize) -> ProgressBar {
    bar(worlds, "worlds")
}

/// The same over `views` calibration views.
pub fn views_bar(views: usize) -> ProgressBar {
    bar(views, "views")
}

fn bar(len: usize, unit: &str) -> ProgressBar {
    let bar = ProgressBar::new(len as u64);
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{{spinner}} [{{elapsed_precise}}] {{bar:40}} {{pos}}/{{len}} {unit} ({{per_sec}}, eta {{eta}})"
        ))
        .expect("valid progress template"),
    );
    bar
}
