//! Gameplay queries: snow depth at a point and the burial of entities, on both paths.

use avalanche_examples::headless::{finish_for_manual_updates, headless_plugins};
use bevy::prelude::*;
use bevy_avalanche::prelude::*;

/// A slab 2 m deep (1 m particles, two layers) laid on flat ground over x, z ∈ 20..40, the clock
/// paused; entities with `SnowBurial` at the slab's centre 0.5 m up, beside it, and above it.
/// Returns the depth field and the three burial depths once the particles are known.
fn slab(mut app: App, backend: BackendChoice) -> (SnowDepth, [f32; 3]) {
    let handle = app.world_mut().resource_mut::<Assets<Heightmap>>().add(Heightmap::flat(64, 1.0, 0.0));
    app.world_mut().spawn(AvalancheTerrain::new(handle));
    app.insert_resource(SimConfig { capacity: 4096, grid_dims: UVec3::new(64, 32, 64), backend, ..default() });
    app.insert_resource(SimReadback { enabled: true, interval: 1 });
    app.world_mut().resource_mut::<Time<AvalancheSim>>().context_mut().paused = true;
    app.world_mut().spawn(ReleaseZone::rect(Vec2::splat(30.0), Vec2::splat(10.0), 2.0));
    let bodies = [Vec3::new(30.0, 0.5, 30.0), Vec3::new(50.0, 0.5, 30.0), Vec3::new(30.0, 3.0, 30.0)]
        .map(|p| app.world_mut().spawn((Transform::from_translation(p), SnowBurial::default())).id());
    finish_for_manual_updates(&mut app);
    for _ in 0..20 {
        app.update();
        if app.world().resource::<SnowDepth>().at(30.0, 30.0) > 0.0 {
            break;
        }
    }
    let depth = app.world().resource::<SnowDepth>().clone();
    (depth, bodies.map(|b| app.world().get::<SnowBurial>(b).unwrap().depth))
}

fn check(depth: &SnowDepth, burial: [f32; 3]) {
    // ρ·V over the slab's area: 2 m of snow wherever the 3 × 3 cells lie within it.
    for (x, z) in [(30.0, 30.0), (22.0, 37.0), (35.5, 24.5)] {
        assert!((depth.at(x, z) - 2.0).abs() < 0.1, "depth {} at ({x}, {z})", depth.at(x, z));
    }
    assert_eq!(depth.at(50.0, 30.0), 0.0, "no snow beside the slab");
    assert_eq!(depth.at(-5.0, 30.0), 0.0, "off the terrain");
    // The slab's top is 2 m up; within one particle diameter.
    assert!((burial[0] - 1.5).abs() <= 1.0, "buried {} m under the slab", burial[0]);
    assert_eq!(burial[1], 0.0, "beside the slab");
    assert_eq!(burial[2], 0.0, "above the slab");
}

#[test]
fn snow_depth_and_burial_on_the_cpu() {
    let mut app = App::new();
    app.add_plugins((MinimalPlugins, AssetPlugin::default(), bevy::transform::TransformPlugin, AvalanchePlugins));
    let (depth, burial) = slab(app, BackendChoice::Cpu);
    check(&depth, burial);
}

#[test]
fn snow_depth_and_burial_on_the_gpu_match_the_cpu() {
    let mut app = App::new();
    app.add_plugins((headless_plugins().disable::<bevy::log::LogPlugin>(), AvalanchePlugins));
    let (depth, burial) = slab(app, BackendChoice::Auto);
    check(&depth, burial);
    let mut cpu_app = App::new();
    cpu_app.add_plugins((MinimalPlugins, AssetPlugin::default(), bevy::transform::TransformPlugin, AvalanchePlugins));
    let (cpu, cpu_burial) = slab(cpu_app, BackendChoice::Cpu);
    for x in (18..43).step_by(3) {
        for z in (18..43).step_by(3) {
            assert!((depth.at(x as f32, z as f32) - cpu.at(x as f32, z as f32)).abs() < 1e-4, "({x}, {z})");
        }
    }
    assert_eq!(burial, cpu_burial);
}
