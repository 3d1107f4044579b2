//! A PNG contact sheet: both cameras side by side over an episode, one row per sampled step, so a person can
//! look at what the cameras saw.

use std::io::BufWriter;
use std::path::Path;

use anyhow::{Context, Result};

use crate::render::Image;

/// Tiles images into rows of `columns`, `gap` pixels apart on a dark background.
pub fn tile(images: &[Image], columns: usize, gap: u32) -> Image {
    let (w, h) = images
        .first()
        .map(|i| (i.width, i.height))
        .unwrap_or((1, 1));
    let columns = columns.max(1);
    let rows = images.len().div_ceil(columns).max(1);
    let width = columns as u32 * (w + gap) + gap;
    let height = rows as u32 * (h + gap) + gap;
    let mut rgb = vec![24u8; (width * height * 3) as usize];
    for (k, image) in images.iter().enumerate() {
        let (col, row) = ((k % columns) as u32, (k / columns) as u32);
        let (x0, y0) = (gap + col * (w + gap), gap + row * (h + gap));
        for y in 0..image.height.min(h) {
            let src = (y * image.width * 3) as usize;
            let dst = (((y0 + y) * width + x0) * 3) as usize;
            let n = (image.width.min(w) * 3) as usize;
            rgb[dst..dst + n].copy_from_slice(&image.rgb[src..src + n]);
        }
    }
    Image { width, height, rgb }
}

pub fn write_png(image: &Image, path: &Path) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut encoder = png::Encoder::new(BufWriter::new(file), image.width, image.height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header()?;
    writer.write_image_data(&image.rgb)?;
    writer.finish()?;
    Ok(())
}
