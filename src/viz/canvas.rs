//! An RGB picture to draw points, lines and small labels on, saved as PNG: the one drawing
//! surface of every picture the tools write (replay views, mocap contact sheets, simulator
//! frames, segment top views).

use std::io::BufWriter;
use std::path::Path;

pub type Rgb = [u8; 3];

pub struct Canvas {
    pub w: usize,
    pub h: usize,
    pub rgb: Vec<u8>,
}

/// 3x5 pixel glyphs for the digits and a few letters, one row of 3 bits per entry (high bit
/// left): enough for track ids and metre labels without a font dependency.
const GLYPHS: &[(char, [u8; 5])] = &[
    ('0', [7, 5, 5, 5, 7]),
    ('1', [2, 6, 2, 2, 7]),
    ('2', [7, 1, 7, 4, 7]),
    ('3', [7, 1, 7, 1, 7]),
    ('4', [5, 5, 7, 1, 1]),
    ('5', [7, 4, 7, 1, 7]),
    ('6', [7, 4, 7, 5, 7]),
    ('7', [7, 1, 1, 1, 1]),
    ('8', [7, 5, 7, 5, 7]),
    ('9', [7, 5, 7, 1, 7]),
    ('m', [0, 0, 7, 7, 5]),
    ('s', [0, 3, 6, 1, 6]),
    ('.', [0, 0, 0, 0, 2]),
    ('-', [0, 0, 7, 0, 0]),
    ('#', [5, 7, 5, 7, 5]),
    (' ', [0, 0, 0, 0, 0]),
];

impl Canvas {
    pub fn new(w: usize, h: usize, background: Rgb) -> Canvas {
        let mut rgb = Vec::with_capacity(w * h * 3);
        for _ in 0..w * h {
            rgb.extend_from_slice(&background);
        }
        Canvas { w, h, rgb }
    }

    /// One pixel; outside the canvas is ignored (callers draw unclipped geometry).
    pub fn put(&mut self, x: i64, y: i64, c: Rgb) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            let i = (y as usize * self.w + x as usize) * 3;
            self.rgb[i..i + 3].copy_from_slice(&c);
        }
    }

    /// A filled square of side 2 * radius + 1 (radius 0: one pixel).
    pub fn dot(&mut self, x: f32, y: f32, radius: i64, c: Rgb) {
        if !(x.is_finite() && y.is_finite()) {
            return;
        }
        let (x, y) = (x.round() as i64, y.round() as i64);
        for dy in -radius..=radius {
            for dx in -radius..=radius {
                self.put(x + dx, y + dy, c);
            }
        }
    }

    /// A line of `width` pixels (1 or more), clipped to the canvas.
    pub fn line(&mut self, a: (f32, f32), b: (f32, f32), c: Rgb, width: i64) {
        if !(a.0.is_finite() && a.1.is_finite() && b.0.is_finite() && b.1.is_finite()) {
            return;
        }
        let steps = (b.0 - a.0)
            .abs()
            .max((b.1 - a.1).abs())
            .ceil()
            .clamp(1.0, 10_000.0) as i64;
        for s in 0..=steps {
            let t = s as f32 / steps as f32;
            let (x, y) = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
            for dx in 0..width {
                for dy in 0..width {
                    self.put(
                        x.round() as i64 + dx - width / 2,
                        y.round() as i64 + dy - width / 2,
                        c,
                    );
                }
            }
        }
    }

    /// `text` (digits, `m s . - #`, space) at pixel (x, y) top-left, each glyph pixel drawn
    /// as a `scale`-sided square. Other characters are skipped.
    pub fn text(&mut self, x: i64, y: i64, text: &str, scale: i64, c: Rgb) {
        let mut cx = x;
        for ch in text.chars() {
            if let Some((_, rows)) = GLYPHS.iter().find(|g| g.0 == ch) {
                for (r, bits) in rows.iter().enumerate() {
                    for col in 0..3 {
                        if bits & (4 >> col) != 0 {
                            for dy in 0..scale {
                                for dx in 0..scale {
                                    self.put(cx + col * scale + dx, y + r as i64 * scale + dy, c);
                                }
                            }
                        }
                    }
                }
                cx += 4 * scale;
            }
        }
    }

    /// Copies `other` into this canvas with its top-left corner at (x, y).
    pub fn blit(&mut self, other: &Canvas, x: usize, y: usize) {
        for row in 0..other.h.min(self.h.saturating_sub(y)) {
            let n = other.w.min(self.w.saturating_sub(x)) * 3;
            let src = row * other.w * 3;
            let dst = ((y + row) * self.w + x) * 3;
            self.rgb[dst..dst + n].copy_from_slice(&other.rgb[src..src + n]);
        }
    }

    pub fn save(&self, path: &Path) -> Result<(), String> {
        write_png(path, self.w, self.h, &self.rgb)
    }
}

/// Writes 8-bit RGB pixels (row-major, w * h * 3 bytes) as a PNG file.
pub fn write_png(path: &Path, w: usize, h: usize, rgb: &[u8]) -> Result<(), String> {
    let file = std::fs::File::create(path)
        .map_err(|e| format!("{}: cannot create: {e}", path.display()))?;
    let mut enc = png::Encoder::new(BufWriter::new(file), w as u32, h as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut wr = enc
        .write_header()
        .map_err(|e| format!("{}: {e}", path.display()))?;
    wr.write_image_data(rgb)
        .map_err(|e| format!("{}: {e}", path.display()))
}

/// A distinct, bright colour per track id (hues spread by the golden angle so that
/// neighbouring ids differ).
pub fn track_colour(id: u32) -> Rgb {
    let h = (id as f32 * 137.508).rem_euclid(360.0) / 60.0;
    let x = 1.0 - (h % 2.0 - 1.0).abs();
    let (r, g, b) = match h as u32 {
        0 => (1.0, x, 0.0),
        1 => (x, 1.0, 0.0),
        2 => (0.0, 1.0, x),
        3 => (0.0, x, 1.0),
        4 => (x, 0.0, 1.0),
        _ => (1.0, 0.0, x),
    };
    [
        (55.0 + 200.0 * r) as u8,
        (55.0 + 200.0 * g) as u8,
        (55.0 + 200.0 * b) as u8,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drawing_is_clipped_and_saved_as_a_readable_png() {
        let mut c = Canvas::new(8, 6, [0, 0, 0]);
        c.line((-5.0, 2.0), (20.0, 2.0), [255, 0, 0], 1);
        c.dot(7.0, 5.0, 3, [0, 255, 0]);
        c.dot(f32::NAN, 1.0, 1, [9, 9, 9]);
        assert_eq!(&c.rgb[(2 * 8) * 3..(2 * 8) * 3 + 3], &[255, 0, 0]);
        assert_eq!(&c.rgb[(5 * 8 + 7) * 3..], &[0, 255, 0]);
        let dir = std::env::temp_dir().join(format!("livehps-canvas-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("c.png");
        c.save(&p).unwrap();
        let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&p).unwrap()));
        let r = dec.read_info().unwrap();
        assert_eq!((r.info().width, r.info().height), (8, 6));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn text_draws_known_glyphs_only() {
        let mut c = Canvas::new(20, 7, [0, 0, 0]);
        c.text(0, 0, "1?", 1, [255, 255, 255]);
        let lit = c.rgb.chunks(3).filter(|p| p[0] == 255).count();
        // '1' has 1+2+1+1+3 lit pixels; '?' is skipped.
        assert_eq!(lit, 8);
    }

    #[test]
    fn neighbouring_track_ids_get_different_colours() {
        for id in 0..50 {
            assert_ne!(track_colour(id), track_colour(id + 1));
        }
    }
}
