//! The TrueType font the pictures draw their text with.

use std::path::Path;

use anyhow::{Result, anyhow};
use plotters::style::FontStyle;

/// Where the usual TrueType fonts live (Debian's fonts-dejavu-core first).
pub const PLOT_FONTS: [&str; 4] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];

/// The first of [`PLOT_FONTS`] on this machine, read; an error naming the places looked at.
pub fn plot_font() -> Result<(&'static str, Vec<u8>)> {
    let path = PLOT_FONTS.iter().find(|p| Path::new(p).exists()).ok_or_else(|| {
        anyhow!("no TrueType font found for the pictures (looked for {PLOT_FONTS:?}; Debian: apt install fonts-dejavu-core)")
    })?;
    let bytes = std::fs::read(path).map_err(|e| anyhow!("reading {path}: {e}"))?;
    Ok((path, bytes))
}

/// Registers [`plot_font`] as plotters' "sans-serif" (once per process is enough).
pub fn register() -> Result<()> {
    let (path, bytes) = plot_font()?;
    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
    plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).map_err(|_| anyhow!("{path} is not a usable TrueType font"))
}
