//! PNG maps of the result rasters: the values in a perceptual colour map (viridis) over a
//! hillshade of the terrain, north up, with a colour bar and its unit, a scale bar and a north
//! arrow in a legend strip below. Text is drawn from `font8x8`'s public-domain glyphs.

use bevy::math::Vec3;
use image::{Rgb, RgbImage};

use bevy_avalanche::terrain::Heightmap;

/// Lambertian shade of each sample, lit from the north-west at 45° (0 where there is no data; a
/// sample beside a hole is shaded as flat towards it).
pub fn hillshade(map: &Heightmap) -> Vec<f32> {
    let light = Vec3::new(-1.0, 1.4, -1.0).normalize();
    let (w, d) = (map.width as i64, map.depth as i64);
    let raw = |x: i64, z: i64| map.sample(x.clamp(0, w - 1) as u32, z.clamp(0, d - 1) as u32);
    (0..w * d)
        .map(|i| {
            let (x, z) = (i % w, i / w);
            let centre = raw(x, z);
            if centre.is_nan() {
                return 0.0; // no data: black
            }
            let h = |x, z| Some(raw(x, z)).filter(|v| !v.is_nan()).unwrap_or(centre);
            let dx = (h(x + 1, z) - h(x - 1, z)) / (2.0 * map.cell_size);
            let dz = (h(x, z + 1) - h(x, z - 1)) / (2.0 * map.cell_size);
            Vec3::new(-dx, 1.0, -dz).normalize().dot(light).clamp(0.1, 1.0)
        })
        .collect()
}

/// Height of the legend strip (px).
const LEGEND: u32 = 64;
/// Narrowest image (px), so the legend fits.
const MIN_WIDTH: u32 = 520;
const BLACK: Rgb<u8> = Rgb([0, 0, 0]);

fn viridis(t: f32) -> [f32; 3] {
    let c = colorous::VIRIDIS.eval_continuous(t.clamp(0.0, 1.0) as f64);
    [c.r, c.g, c.b].map(|v| v as f32 / 255.0)
}

fn fill(img: &mut RgbImage, x: u32, y: u32, w: u32, h: u32, c: Rgb<u8>) {
    for yy in y..(y + h).min(img.height()) {
        for xx in x..(x + w).min(img.width()) {
            img.put_pixel(xx, yy, c);
        }
    }
}

/// Draws ASCII `text` with its top-left at (x, y), glyphs 8·`scale` px.
fn text(img: &mut RgbImage, x: u32, y: u32, scale: u32, s: &str, c: Rgb<u8>) {
    use font8x8::UnicodeFonts;
    for (k, ch) in s.chars().enumerate() {
        let Some(glyph) = font8x8::BASIC_FONTS.get(ch) else { continue };
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                if bits >> col & 1 == 1 {
                    fill(img, x + (k as u32 * 8 + col) * scale, y + row as u32 * scale, scale, scale, c);
                }
            }
        }
    }
}

/// The largest 1, 2 or 5 × 10ⁿ not above `x`.
fn nice(x: f32) -> f32 {
    let p = 10f32.powf(x.log10().floor());
    [5.0, 2.0, 1.0].into_iter().map(|m| m * p).find(|&v| v <= x).unwrap_or(p)
}

fn label(v: f32) -> String {
    if v >= 100.0 {
        format!("{v:.0}")
    } else if v >= 1.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

/// The raster over the hillshade: grey where the value is zero or missing, viridis by
/// value / max elsewhere; `title` and `unit` label the colour bar.
pub fn map_image(map: &Heightmap, values: &[f32], title: &str, unit: &str) -> RgbImage {
    let shade = hillshade(map);
    let max = values.iter().copied().filter(|v| v.is_finite()).fold(0.0f32, f32::max).max(1e-6);
    // Each cell k × k pixels, so small DEMs still make a readable map.
    let k = (MIN_WIDTH.div_ceil(map.width)).clamp(1, (4096 / map.width.max(map.depth)).max(1));
    let (w, h) = (map.width * k, map.depth * k);
    let mut img = RgbImage::from_pixel(w.max(MIN_WIDTH), h + LEGEND, Rgb([255, 255, 255]));
    for z in 0..map.depth {
        for x in 0..map.width {
            let i = (z * map.width + x) as usize;
            let s = shade[i];
            let c = if values[i] > 0.0 { viridis(values[i] / max).map(|c| 0.3 * s + 0.7 * c) } else { [s * 0.9; 3] };
            fill(&mut img, x * k, z * k, k, k, Rgb(c.map(|v| (v.clamp(0.0, 1.0) * 255.0) as u8)));
        }
    }
    // Colour bar with its range and unit.
    let (bx, by, bw) = (8, h + 22, 200);
    text(&mut img, bx, h + 6, 1, &format!("{title} ({unit})"), BLACK);
    for i in 0..bw {
        let c = viridis(i as f32 / (bw - 1) as f32);
        fill(&mut img, bx + i, by, 1, 14, Rgb(c.map(|v| (v * 255.0) as u8)));
    }
    text(&mut img, bx, by + 20, 1, "0", BLACK);
    let top = label(max);
    text(&mut img, bx + bw - 8 * top.len() as u32, by + 20, 1, &top, BLACK);
    // Scale bar: a round length near a quarter of the map's width.
    let metres = nice(0.25 * map.width as f32 * map.cell_size);
    let px = ((metres / map.cell_size) * k as f32).round() as u32;
    let sx = bx + bw + 40;
    fill(&mut img, sx, by + 4, px, 4, BLACK);
    fill(&mut img, sx, by, 2, 12, BLACK);
    fill(&mut img, sx + px.saturating_sub(2), by, 2, 12, BLACK);
    let metres_label = if metres >= 1000.0 { format!("{} km", metres / 1000.0) } else { format!("{metres} m") };
    text(&mut img, sx, by + 20, 1, &metres_label, BLACK);
    // North arrow (row 0 of the grid is north): a triangle over an N.
    let ax = img.width() - 30;
    for row in 0..16 {
        fill(&mut img, ax + 8 - row / 2, h + 6 + row, row + 1 - row % 2, 1, BLACK);
    }
    text(&mut img, ax + 1, h + 26, 2, "N", BLACK);
    img
}

/// Draws a line of `width` px from a to b (pixel coordinates).
fn line(img: &mut RgbImage, a: (f32, f32), b: (f32, f32), width: u32, c: Rgb<u8>) {
    let steps = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as u32).max(1);
    for k in 0..=steps {
        let t = k as f32 / steps as f32;
        let (x, y) = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
        if x >= 0.0 && y >= 0.0 {
            fill(img, (x as u32).saturating_sub(width / 2), (y as u32).saturating_sub(width / 2), width, width, c);
        }
    }
}

/// The thalweg's profile: the terrain along the path (black) with the cross-sections whose peak
/// exceeds the threshold shaded, the energy line of the measured travel angle from the release
/// to the runout point (red) and the α–β model's from the path's top (blue). Heights are the
/// DEM's (`elevation_origin` added).
pub fn profile_image(t: &super::thalweg::ThalwegRunout, elevation_origin: f64) -> RgbImage {
    let (w, h, margin) = (900u32, 420u32, 48u32);
    let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    let p = &t.profile;
    if p.len() < 2 {
        return img;
    }
    let (s_max, z_lo, z_hi) = p.iter().fold((0.0f32, f32::MAX, f32::MIN), |(s, lo, hi), &(ps, z, _)| (s.max(ps), lo.min(z), hi.max(z)));
    let span = (z_hi - z_lo).max(1.0);
    let (pw, ph) = ((w - 2 * margin) as f32, (h - 2 * margin) as f32);
    let at = |s: f32, z: f32| (margin as f32 + s / s_max.max(1.0) * pw, margin as f32 + (1.0 - (z - z_lo) / span) * ph);
    // Where the flow exceeded the threshold: each cross-section shaded down to the axis.
    let column = (pw / (p.len() - 1) as f32).ceil() as u32;
    for &(s, z, peak) in p {
        if peak > t.threshold {
            let (x, y) = at(s, z);
            fill(&mut img, (x as u32).saturating_sub(column / 2), y as u32, column, (h - margin).saturating_sub(y as u32), Rgb([200, 220, 255]));
        }
    }
    for pair in p.windows(2) {
        line(&mut img, at(pair[0].0, pair[0].1), at(pair[1].0, pair[1].1), 2, BLACK);
    }
    let red = Rgb([200, 30, 30]);
    line(&mut img, at(t.release_s_m, t.release_z_m), at(t.runout_s_m, t.runout_z_m), 2, red);
    let (rx, ry) = at(t.runout_s_m, t.runout_z_m);
    fill(&mut img, rx as u32 - 4, ry as u32 - 4, 9, 9, red);
    let mut legend = vec![(format!("travel angle {:.1} deg: runout s = {:.0} m", t.travel_angle_deg, t.runout_s_m), red)];
    if let Some(ab) = &t.alpha_beta {
        let blue = Rgb([30, 60, 200]);
        let (s0, z0) = (p[0].0, p[0].1);
        let end = ab.runout_s_m.unwrap_or(s_max);
        line(&mut img, at(s0, z0), at(end, z0 - (end - s0) * ab.alpha_deg.to_radians().tan()), 1, blue);
        let (bx, by) = at(ab.beta_point_s_m, p.iter().find(|q| q.0 >= ab.beta_point_s_m).map_or(z0, |q| q.1));
        fill(&mut img, bx as u32 - 3, by as u32 - 3, 7, 7, blue);
        legend.push((format!("alpha-beta {:.1} deg (beta {:.1} deg at s = {:.0} m)", ab.alpha_deg, ab.beta_deg, ab.beta_point_s_m), blue));
    }
    // Axes and labels.
    line(&mut img, (margin as f32, (h - margin) as f32), ((w - margin) as f32, (h - margin) as f32), 1, BLACK);
    line(&mut img, (margin as f32, margin as f32), (margin as f32, (h - margin) as f32), 1, BLACK);
    text(&mut img, margin, h - margin + 8, 1, "0", BLACK);
    let s_label = format!("s = {s_max:.0} m along the path");
    text(&mut img, w - margin - 8 * s_label.len() as u32, h - margin + 8, 1, &s_label, BLACK);
    text(&mut img, 4, margin - 12, 1, &format!("z {:.0} m", z_hi as f64 + elevation_origin), BLACK);
    text(&mut img, 4, h - margin - 10, 1, &format!("{:.0}", z_lo as f64 + elevation_origin), BLACK);
    for (k, (s, c)) in legend.iter().enumerate() {
        text(&mut img, w - margin - 8 * s.len() as u32, margin + 4 + 12 * k as u32, 1, s, *c);
    }
    img
}
