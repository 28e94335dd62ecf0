//! The default scene of the examples: the procedural mountain with a slab of snow near its top.

use bevy::prelude::*;

use crate::sim::spawn::ReleaseZone;
use crate::terrain::{AvalancheTerrain, Heightmap, ProceduralMountain};

/// Spawns the mountain and a release zone of `half_size` (m, x and z) and `depth` (m) in the
/// valley below the summit; returns the terrain entity.
pub fn spawn_demo_slope(commands: &mut Commands, maps: &mut Assets<Heightmap>, mountain: ProceduralMountain, half_size: Vec2, depth: f32) -> Entity {
    let size = mountain.cells as f32 * mountain.cell_size;
    let terrain = commands.spawn(AvalancheTerrain::new(maps.add(mountain.build()))).id();
    let centre = Vec2::new(0.5 * size, 0.12 * size + half_size.y);
    commands.spawn(ReleaseZone::rect(centre, half_size, depth));
    terrain
}

/// A dense, touching bed for benchmarks: about `n` particles of radius `r` packed face-centred
/// cubic (12 contacts each, overlap 0.5 % of the diameter) on a plane inclined by `slope_deg`
/// falling along +x, with room below to flow. Returns the terrain and the particles.
pub fn dense_bed(n: u32, r: f32, slope_deg: f32) -> (Heightmap, Vec<crate::sim::layout::Particle>) {
    use crate::sim::layout::Particle;
    use crate::sim::spawn::{DEFAULT_DENSITY, particle_mass};
    let d = 2.0 * r * 0.995;
    let a = d * std::f32::consts::SQRT_2;
    let layers = 4u32;
    let side = ((n as f32 / (4.0 * layers as f32)).sqrt().ceil() as u32).max(1);
    let extent = side as f32 * a;
    let cells = ((extent * 1.6 + 24.0) as u32).max(32);
    let theta = slope_deg.to_radians();
    let map = Heightmap::inclined(cells, 1.0, theta);
    let top = cells as f32 * theta.tan();
    let (u, normal) = (Vec3::new(theta.cos(), -theta.sin(), 0.0), Vec3::new(theta.sin(), theta.cos(), 0.0));
    let origin = Vec3::new(6.0, top - 6.0 * theta.tan(), 0.5 * (cells as f32 - extent)) + normal * r * 1.01;
    let basis = [Vec3::ZERO, Vec3::new(0.5, 0.5, 0.0), Vec3::new(0.5, 0.0, 0.5), Vec3::new(0.0, 0.5, 0.5)];
    let mass = particle_mass(r, DEFAULT_DENSITY);
    let mut out = Vec::with_capacity(n as usize);
    'fill: for k in 0..layers {
        for j in 0..side {
            for i in 0..side {
                for b in basis {
                    if out.len() as u32 == n {
                        break 'fill;
                    }
                    let l = (Vec3::new(i as f32, k as f32, j as f32) + b) * a;
                    out.push(Particle::new(origin + u * l.x + normal * l.y + Vec3::Z * l.z, Vec3::ZERO, r, mass));
                }
            }
        }
    }
    (map, out)
}

pub mod app;
