//! The runout along a thalweg, as practitioners measure it (AvaFrame's AIMEC): every result cell
//! is projected onto the path, giving its (s, l) coordinates (distance along the path, offset
//! across it, both horizontal, m); each cross-section's peak is the largest value at that s; the
//! runout is the farthest s whose cross-section peak exceeds the threshold, the release the
//! nearest, and the travel angle α = atan(Δz / Δs) between them on the path's profile. Beside it
//! the α–β model's α (Lied & Bakkehøi 1980: α = 0.96·β − 1.4°, β the angle from the path's top
//! to the first point where the profile's slope falls below 10°) and where that α's energy line
//! meets the profile.

use bevy::math::Vec2;
use serde::Serialize;

use super::file::RunoutMeasure;
use super::rasters::RasterGrid;
use bevy_avalanche::terrain::TerrainPlanes;

/// The path, its profile and the cells' coordinates along it.
pub struct Thalweg {
    /// Vertices in world (x, z), top first.
    pub points: Vec<Vec2>,
    /// Distance along the path at each vertex (m).
    pub at: Vec<f32>,
}

impl Thalweg {
    pub fn new(points: Vec<Vec2>) -> Self {
        let mut at = vec![0.0];
        for w in points.windows(2) {
            at.push(at.last().unwrap() + w[0].distance(w[1]));
        }
        Self { points, at }
    }

    pub fn length(&self) -> f32 {
        *self.at.last().unwrap_or(&0.0)
    }

    /// The point at distance `s` along the path.
    pub fn point(&self, s: f32) -> Vec2 {
        let k = self.at.partition_point(|&a| a <= s).clamp(1, self.points.len() - 1);
        let (a, b) = (self.points[k - 1], self.points[k]);
        let len = self.at[k] - self.at[k - 1];
        a.lerp(b, if len > 0.0 { ((s - self.at[k - 1]) / len).clamp(0.0, 1.0) } else { 0.0 })
    }

    /// (s, |l|) of `p`: its nearest point on the path. `None` before the path's start or past its
    /// end (outside the path's cross-sections).
    pub fn project(&self, p: Vec2) -> Option<(f32, f32)> {
        let last = self.points.len() - 2;
        let mut best: Option<(f32, f32)> = None;
        for (k, w) in self.points.windows(2).enumerate() {
            let d = w[1] - w[0];
            let t = (p - w[0]).dot(d) / d.length_squared().max(1e-12);
            if (k == 0 && t < 0.0) || (k == last && t > 1.0) {
                continue;
            }
            let t = t.clamp(0.0, 1.0);
            let l = p.distance(w[0] + d * t);
            if best.is_none_or(|(_, bl)| l < bl) {
                best = Some((self.at[k] + t * d.length(), l));
            }
        }
        best
    }

    /// The terrain's height along the path every `step` m: (s, z).
    pub fn profile(&self, planes: &TerrainPlanes, step: f32) -> Vec<(f32, f32)> {
        let n = (self.length() / step).ceil() as usize;
        (0..=n)
            .filter_map(|i| {
                let s = (i as f32 * step).min(self.length());
                let p = self.point(s);
                planes.height_at(p.x, p.y).map(|z| (s, z))
            })
            .collect()
    }
}

/// The α–β model along the path.
#[derive(Debug, Clone, Serialize)]
pub struct AlphaBeta {
    /// Where the profile's slope first falls below 10° (m along the path).
    pub beta_point_s_m: f32,
    pub beta_deg: f32,
    /// α = 0.96·β − 1.4° (standard deviation 2.3°).
    pub alpha_deg: f32,
    /// Where the energy line at α from the path's top meets the profile (m along the path), if
    /// it does before the path ends.
    pub runout_s_m: Option<f32>,
}

/// The runout along the thalweg.
#[derive(Debug, Clone, Serialize)]
pub struct ThalwegRunout {
    pub measure: RunoutMeasure,
    /// In the measure's unit (kPa or m).
    pub threshold: f32,
    pub path_length_m: f32,
    /// The nearest and farthest s whose cross-section peak exceeds the threshold (m).
    pub release_s_m: f32,
    pub runout_s_m: f32,
    /// The path's point at the runout, in the terrain's coordinates.
    pub runout_point: [f64; 2],
    /// Terrain height on the path at the release and the runout (m, above the run's elevation
    /// origin: add `elevation_origin_m` for the DEM's).
    pub release_z_m: f32,
    pub runout_z_m: f32,
    pub drop_m: f32,
    /// α = atan(drop / (runout_s − release_s)).
    pub travel_angle_deg: f32,
    /// The runout lies within a step of the path's end: the path may be too short.
    pub reaches_path_end: bool,
    pub alpha_beta: Option<AlphaBeta>,
    /// s (m), terrain z (m) and the cross-section peak, every cell size along the path.
    #[serde(skip)]
    pub profile: Vec<(f32, f32, f32)>,
}

/// Slope (degrees) below which the α–β model's β point lies.
const BETA_SLOPE_DEG: f32 = 10.0;

/// The α–β model on a profile of (s, z) samples, `step` m apart.
pub fn alpha_beta(profile: &[(f32, f32)], step: f32) -> Option<AlphaBeta> {
    let &(s0, z0) = profile.first()?;
    // The slope over about 20 m, so a single DEM step does not decide it.
    let k = ((10.0 / step).round() as usize).max(1);
    let slope = |i: usize| {
        let (a, b) = (profile[i.saturating_sub(k)], profile[(i + k).min(profile.len() - 1)]);
        ((a.1 - b.1) / (b.0 - a.0).max(1e-6)).atan().to_degrees()
    };
    let steep_from = (0..profile.len()).find(|&i| slope(i) >= BETA_SLOPE_DEG)?;
    let i = (steep_from..profile.len()).find(|&i| slope(i) < BETA_SLOPE_DEG)?;
    let (sb, zb) = profile[i];
    let beta = ((z0 - zb) / (sb - s0)).atan().to_degrees();
    let alpha = 0.96 * beta - 1.4;
    let t = alpha.to_radians().tan();
    // The energy line runs above the terrain until it meets it.
    let runout_s_m = profile[i..].iter().find(|&&(s, z)| z >= z0 - (s - s0) * t).map(|&(s, _)| s);
    Some(AlphaBeta { beta_point_s_m: sb, beta_deg: beta, alpha_deg: alpha, runout_s_m })
}

/// Measures the runout of a peak raster (`values` on `grid`) along `path`: `None` when no cell
/// exceeds `threshold`. `half_width` limits the cells to those within it of the path.
pub fn measure(
    path: &Thalweg,
    grid: &RasterGrid,
    values: &[f32],
    planes: &TerrainPlanes,
    measure: RunoutMeasure,
    threshold: f32,
    half_width: Option<f32>,
) -> Option<ThalwegRunout> {
    let step = grid.cell;
    let profile = path.profile(planes, step);
    let mut cross = vec![0.0f32; profile.len()];
    for (i, &v) in values.iter().enumerate() {
        if !(v > 0.0) {
            continue;
        }
        let p = grid.origin + Vec2::new((i as u32 % grid.width) as f32, (i as u32 / grid.width) as f32) * grid.cell;
        let Some((s, l)) = path.project(p) else { continue };
        if half_width.is_some_and(|w| l > w) {
            continue;
        }
        // The profile sample whose cross-section (±step/2 along s) holds the cell.
        let k = profile.partition_point(|&(ps, _)| ps < s - 0.5 * step).min(profile.len() - 1);
        cross[k] = cross[k].max(v);
    }
    let above: Vec<usize> = (0..profile.len()).filter(|&k| cross[k] > threshold).collect();
    let (&upper, &lower) = (above.first()?, above.last()?);
    let ((s_up, z_up), (s_low, z_low)) = (profile[upper], profile[lower]);
    let drop = z_up - z_low;
    Some(ThalwegRunout {
        measure,
        threshold,
        path_length_m: path.length(),
        release_s_m: s_up,
        runout_s_m: s_low,
        runout_point: path.point(s_low).as_dvec2().to_array(),
        release_z_m: z_up,
        runout_z_m: z_low,
        drop_m: drop,
        travel_angle_deg: drop.atan2(s_low - s_up).to_degrees(),
        reaches_path_end: s_low >= path.length() - step,
        alpha_beta: alpha_beta(&profile, step),
        profile: profile.iter().zip(&cross).map(|(&(s, z), &c)| (s, z, c)).collect(),
    })
}
