//! The snowy ground material: a generated, seamlessly tiling base colour and normal (bump) map,
//! lit by Bevy's PBR (ambient, diffuse, specular).

use bevy::asset::RenderAssetUsages;
use bevy::image::{ImageAddressMode, ImageSampler, ImageSamplerDescriptor};
use bevy::prelude::*;
use bevy::render::render_resource::{Extent3d, TextureDimension, TextureFormat};
use fastnoise_lite::{FastNoiseLite, FractalType, NoiseType};
use rayon::prelude::*;

/// Texels per side of the generated textures.
pub const TEXTURE_SIZE: u32 = 256;
/// Metres covered by one repeat of the textures.
pub const TEXTURE_METRES: f32 = 8.0;

/// Seamless fractal noise on a `size`-periodic square: four offset copies blended bilinearly.
fn tiling_noise(size: u32, seed: i32, frequency: f32) -> Vec<f32> {
    let mut noise = FastNoiseLite::with_seed(seed);
    noise.set_noise_type(Some(NoiseType::OpenSimplex2));
    noise.set_fractal_type(Some(FractalType::FBm));
    noise.set_fractal_octaves(Some(4));
    noise.set_frequency(Some(frequency));
    let s = size as f32;
    (0..size * size)
        .into_par_iter()
        .map(|i| {
            let (x, y) = ((i % size) as f32, (i / size) as f32);
            let (u, v) = (x / s, y / s);
            let n = |dx: f32, dy: f32| noise.get_noise_2d(x + dx, y + dy);
            (1.0 - u) * (1.0 - v) * n(0.0, 0.0) + u * (1.0 - v) * n(-s, 0.0) + (1.0 - u) * v * n(0.0, -s) + u * v * n(-s, -s)
        })
        .collect()
}

fn repeating(image: &mut Image) {
    image.sampler = ImageSampler::Descriptor(ImageSamplerDescriptor {
        address_mode_u: ImageAddressMode::Repeat,
        address_mode_v: ImageAddressMode::Repeat,
        ..ImageSamplerDescriptor::linear()
    });
}

/// Base colour (sRGB) and tangent-space normal map (linear) of wind-packed snow.
pub fn snow_ground_images(seed: i32) -> (Image, Image) {
    let n = TEXTURE_SIZE;
    let height = tiling_noise(n, seed, 0.04);
    let grain = tiling_noise(n, seed + 1, 0.3);
    let at = |h: &[f32], x: i64, y: i64| h[(y.rem_euclid(n as i64) as u32 * n + x.rem_euclid(n as i64) as u32) as usize];
    let mut color = Vec::with_capacity((n * n * 4) as usize);
    let mut normal = Vec::with_capacity((n * n * 4) as usize);
    let bump = 1.2;
    for i in 0..(n * n) as i64 {
        let (x, y) = (i % n as i64, i / n as i64);
        let shade = 0.9 + 0.05 * at(&height, x, y) + 0.03 * at(&grain, x, y);
        let c = (shade.clamp(0.0, 1.0) * 255.0) as u8;
        color.extend_from_slice(&[c, c, (c as f32 * 1.02).min(255.0) as u8, 255]);
        let h = |x, y| at(&height, x, y) + 0.1 * at(&grain, x, y);
        let dx = (h(x + 1, y) - h(x - 1, y)) * bump;
        let dy = (h(x, y + 1) - h(x, y - 1)) * bump;
        let v = Vec3::new(-dx, -dy, 1.0).normalize() * 0.5 + 0.5;
        normal.extend_from_slice(&[(v.x * 255.0) as u8, (v.y * 255.0) as u8, (v.z * 255.0) as u8, 255]);
    }
    let size = Extent3d { width: n, height: n, depth_or_array_layers: 1 };
    let usage = RenderAssetUsages::RENDER_WORLD;
    let mut color = Image::new(size, TextureDimension::D2, color, TextureFormat::Rgba8UnormSrgb, usage);
    let mut normal = Image::new(size, TextureDimension::D2, normal, TextureFormat::Rgba8Unorm, usage);
    repeating(&mut color);
    repeating(&mut normal);
    (color, normal)
}

/// The terrain's material.
pub fn snow_ground_material(images: &mut Assets<Image>) -> StandardMaterial {
    let (color, normal) = snow_ground_images(11);
    StandardMaterial {
        base_color: Color::srgb(0.82, 0.85, 0.92),
        base_color_texture: Some(images.add(color)),
        normal_map_texture: Some(images.add(normal)),
        perceptual_roughness: 0.8,
        reflectance: 0.35,
        ..default()
    }
}
