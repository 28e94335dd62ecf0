//! Bad input gets a clear error or a documented recovery, never a panic or a NaN on the GPU.

use bevy::math::{UVec3, Vec2, Vec3};
use bevy::prelude::*;
use bevy_avalanche::AvalancheCorePlugin;
use bevy_avalanche::params::{ActiveParams, DemParams, ParamsRejected, SimSettings, TerrainContact};
use bevy_avalanche::sim::gpu::{GpuSim, GpuSimError};
use bevy_avalanche::sim::spawn::{ReleaseError, ReleaseShape, ReleaseZone, release_particles};
use bevy_avalanche::terrain::{Heightmap, HeightmapError, TerrainPlanes};

use crate::common::{flat, gpu, grid};

fn params_app() -> App {
    let mut app = App::new();
    app.add_plugins((MinimalPlugins, AvalancheCorePlugin));
    app.update();
    app
}

fn rejected(app: &mut App) -> usize {
    app.world_mut().resource_mut::<Messages<ParamsRejected>>().drain().count()
}

#[test]
fn each_invalid_coefficient_is_rejected_and_the_last_valid_set_kept() {
    type Edit = fn(&mut DemParams, &mut TerrainContact, &mut SimSettings);
    let edits: [(&str, Edit); 19] = [
        ("spring NaN", |d, _, _| d.spring = f32::NAN),
        ("spring 0", |d, _, _| d.spring = 0.0),
        ("damping < 0", |d, _, _| d.damping = -1.0),
        ("shear inf", |d, _, _| d.shear = f32::INFINITY),
        ("attraction < 0", |d, _, _| d.attraction = -5.0),
        ("pair restitution 0", |d, _, _| d.restitution = 0.0),
        ("pair restitution > 1", |d, _, _| d.restitution = 1.5),
        ("particle friction NaN", |d, _, _| d.friction = f32::NAN),
        ("tangential ratio 0", |d, _, _| d.tangential_ratio = 0.0),
        ("rolling friction < 0", |d, _, _| d.rolling_friction = -0.1),
        ("restitution 1", |_, t, _| t.restitution = 1.0),
        ("friction < 0", |_, t, _| t.friction = -0.1),
        ("coulomb NaN", |_, t, _| t.coulomb_mu = f32::NAN),
        ("voellmy 0", |_, t, _| t.voellmy_xi = 0.0),
        ("terrain attraction inf", |_, t, _| t.attraction = f32::INFINITY),
        ("dt 0", |_, _, s| s.dt = 0.0),
        ("dt NaN", |_, _, s| s.dt = f32::NAN),
        ("gravity inf", |_, _, s| s.gravity.y = f32::NEG_INFINITY),
        ("no substeps", |_, _, s| s.max_substeps_per_frame = 0),
    ];
    let mut app = params_app();
    let before = *app.world().resource::<ActiveParams>();
    for (name, edit) in edits {
        let world = app.world_mut();
        let (mut d, mut t, mut s) = (*world.resource::<DemParams>(), *world.resource::<TerrainContact>(), *world.resource::<SimSettings>());
        edit(&mut d, &mut t, &mut s);
        world.insert_resource(d);
        world.insert_resource(t);
        world.insert_resource(s);
        app.update();
        assert_eq!(rejected(&mut app), 1, "{name} is rejected");
        assert_eq!(*app.world().resource::<ActiveParams>(), before, "{name}: the last valid set is kept");
        assert_eq!(*app.world().resource::<DemParams>(), before.dem, "{name}: authoring resource restored");
        assert_eq!(*app.world().resource::<TerrainContact>(), before.terrain);
    }
}

#[test]
fn valid_changes_are_taken_and_a_too_large_dt_is_lowered_to_the_contact_time() {
    let mut app = params_app();
    app.world_mut().resource_mut::<DemParams>().spring = 1.0e7;
    // Elastic enough that the contact time, not the dashpots, bounds Δt (see granular.rs for those).
    app.world_mut().resource_mut::<DemParams>().restitution = 0.5;
    app.world_mut().resource_mut::<SimSettings>().dt = 0.01;
    app.update();
    assert_eq!(rejected(&mut app), 0);
    let active = *app.world().resource::<ActiveParams>();
    assert_eq!(active.dem.spring, 1.0e7);
    let t_c = active.dem.contact_time(active.min_mass);
    assert!((active.stable_dt() - t_c / 16.0).abs() < 1e-9, "dt {} vs t_c/16 {}", active.stable_dt(), t_c / 16.0);
}

#[test]
fn empty_and_corrupt_heightmaps_are_errors() {
    assert!(matches!(Heightmap::new(1, 5, 1.0, Vec2::ZERO, vec![0.0; 5]), Err(HeightmapError::TooSmall { .. })));
    assert!(matches!(Heightmap::new(3, 3, 1.0, Vec2::ZERO, vec![0.0; 8]), Err(HeightmapError::WrongCount { .. })));
    let mut inf = vec![0.0; 9];
    inf[4] = f32::INFINITY;
    assert!(matches!(Heightmap::new(3, 3, 1.0, Vec2::ZERO, inf), Err(HeightmapError::NonFinite { ix: 1, iz: 1, .. })));
    let mut nan = vec![0.0; 9];
    nan[4] = f32::NAN;
    assert!(Heightmap::new(3, 3, 1.0, Vec2::ZERO, nan).unwrap().is_hole(1, 1), "NaN is a sample without data");
    assert!(matches!(Heightmap::new(3, 3, 1.0, Vec2::ZERO, vec![f32::NAN; 9]), Err(HeightmapError::NoData)));
    assert!(matches!(Heightmap::new(3, 3, 0.0, Vec2::ZERO, vec![0.0; 9]), Err(HeightmapError::BadCellSize(_))));
    use bevy_avalanche::terrain::{asc::parse_asc, png::parse_png};
    assert!(matches!(parse_png(b"", 1.0, 0.0, 1.0), Err(HeightmapError::Png(_))));
    assert!(matches!(parse_png(b"\x89PNG\r\n\x1a\nnot really", 1.0, 0.0, 1.0), Err(HeightmapError::Png(_))));
    assert!(matches!(parse_asc(""), Err(HeightmapError::Asc { .. })));
    assert!(matches!(parse_asc("\u{0}\u{1}garbage"), Err(HeightmapError::Asc { .. })));
}

#[test]
fn missing_heightmap_file_reports_and_keeps_running() {
    use bevy_avalanche::terrain::{AvalancheTerrain, TerrainLoadFailed};
    let mut app = App::new();
    app.add_plugins((MinimalPlugins, AssetPlugin::default(), bevy_avalanche::AvalanchePlugins));
    let handle = app.world().resource::<AssetServer>().load::<Heightmap>("does/not/exist.asc");
    app.world_mut().spawn(AvalancheTerrain::new(handle));
    let mut failures = 0;
    for _ in 0..200 {
        app.update();
        failures += app.world_mut().resource_mut::<Messages<TerrainLoadFailed>>().drain().count();
        if failures > 0 {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    assert_eq!(failures, 1, "one TerrainLoadFailed message");
    assert!(app.world().get_resource::<TerrainPlanes>().is_none());
    app.update();
}

#[test]
fn zero_size_and_invalid_release_zones_release_nothing() {
    let planes = flat(32);
    let zone = |shape, depth, radius| ReleaseZone { shape, depth, radius, density: 300.0, ..ReleaseZone::rect(Vec2::ZERO, Vec2::ONE, 1.0) };
    let rect = |half: Vec2| ReleaseShape::Rect { center: Vec2::splat(16.0), half_size: half };
    let cases = [
        (zone(rect(Vec2::ZERO), 0.0, 0.5), "zero depth"),
        (zone(ReleaseShape::Polygon(vec![]), 2.0, 0.5), "empty polygon"),
        (zone(rect(Vec2::new(100.0, 100.0)), 2.0, 0.0), "zero radius"),
        (zone(rect(Vec2::splat(4.0)), 2.0, 2.0), "radius over the grid's"),
        (zone(ReleaseShape::Rect { center: Vec2::splat(-500.0), half_size: Vec2::splat(3.0) }, 2.0, 0.5), "off the terrain"),
    ];
    for (z, what) in cases {
        assert!(release_particles(&z, &planes, 0.5, 1 << 20).is_err(), "{what}");
    }
    let point = zone(rect(Vec2::ZERO), 2.0, 0.5);
    assert_eq!(release_particles(&point, &planes, 0.5, 1 << 20).unwrap().len(), 2, "a zero-area rectangle is one column");
    let mut nan = point.clone();
    nan.density = f32::NAN;
    assert!(matches!(release_particles(&nan, &planes, 0.5, 10), Err(ReleaseError::BadDensity(_))));
}

#[test]
fn more_particles_than_the_device_allows_is_an_error() {
    let g = gpu();
    let err = GpuSim::new(&g.device, grid(UVec3::splat(8)), u32::MAX).err().expect("u32::MAX slots cannot fit");
    assert!(matches!(err, GpuSimError::BufferTooLarge { what: "the particle array", .. }), "{err}");
    let err = GpuSim::new(&g.device, grid(UVec3::new(3, 8, 8)), 16).err().expect("non power of two grid");
    assert!(matches!(err, GpuSimError::Grid(_)));
    let zone = ReleaseZone::rect(Vec2::splat(16.0), Vec2::splat(8.0), 2.0);
    assert!(matches!(release_particles(&zone, &flat(32), 0.5, 100), Err(ReleaseError::TooMany(_, 100))));
    // A zone vastly larger than the terrain releases over the terrain only, promptly.
    let huge = ReleaseZone::rect(Vec2::ZERO, Vec2::splat(1e9), 2.0);
    assert_eq!(release_particles(&huge, &flat(32), 0.5, 1 << 20).unwrap().len(), 32 * 32 * 2);
}

#[test]
fn a_mesher_too_large_for_the_device_is_an_error() {
    use bevy_avalanche::mesher::MesherSettings;
    use bevy_avalanche::mesher::gpu::{GpuMesher, MesherError};
    let g = gpu();
    let sim = GpuSim::new(&g.device, grid(UVec3::splat(8)), 16).unwrap();
    let huge = MesherSettings { max_triangles: u32::MAX, dims: UVec3::splat(16), ..Default::default() }.uniform(157.0, 0.5);
    let err = GpuMesher::new(&g.device, &g.queue, &sim, &sim.particles, huge).err().expect("too many triangles");
    assert!(matches!(err, MesherError::TooLarge(e) if e.what == "vertex buffer"));
    let wide = MesherSettings { dims: UVec3::splat(2048), ..Default::default() }.uniform(157.0, 0.5);
    assert!(GpuMesher::new(&g.device, &g.queue, &sim, &sim.particles, wide).is_err(), "2048³ samples cannot fit");
}

#[test]
fn broken_snow_colliders_are_skipped_and_the_snow_stays_finite() {
    use bevy_avalanche::prelude::*;
    use bevy_avalanche::sim::bodies::FrameBodies;
    let mut app = App::new();
    app.add_plugins((MinimalPlugins, AssetPlugin::default(), TransformPlugin, AvalanchePlugins));
    app.insert_resource(SimConfig { capacity: 4096, grid_dims: UVec3::new(64, 32, 64), backend: BackendChoice::Cpu, ..default() });
    app.world_mut().resource_mut::<Time<AvalancheSim>>().context_mut().mode = ClockMode::FixedSubsteps(4);
    let handle = app.world_mut().resource_mut::<Assets<Heightmap>>().add(Heightmap::inclined(64, 1.0, 30f32.to_radians()));
    app.world_mut().spawn(AvalancheTerrain { heightmap: handle, mesh: false });
    app.world_mut().spawn(ReleaseZone::rect(Vec2::new(20.0, 32.0), Vec2::new(5.0, 5.0), 2.0));
    // A NaN pose, a NaN radius, a NaN plane and infinite velocity, beside one valid rock.
    app.world_mut().spawn((Transform::from_xyz(f32::NAN, 0.0, 0.0), SnowCollider::new(SnowShape::Sphere { radius: 1.0 })));
    app.world_mut().spawn((Transform::from_xyz(30.0, 20.0, 32.0), SnowCollider::new(SnowShape::Sphere { radius: f32::NAN })));
    app.world_mut().spawn((
        Transform::from_xyz(32.0, 20.0, 32.0),
        SnowCollider::new(SnowShape::Convex { planes: vec![Vec4::new(0.0, 1.0, 0.0, f32::NAN)], corners: vec![Vec3::ONE] }),
    ));
    app.world_mut().spawn((
        Transform::from_xyz(34.0, 20.0, 32.0),
        SnowCollider::new(SnowShape::Capsule { half_height: 1.0, radius: 0.5 }),
        SnowBodyVelocity { linear: Vec3::INFINITY, angular: Vec3::ZERO },
    ));
    app.world_mut().spawn((Transform::from_xyz(36.0, 16.0, 32.0), SnowCollider::new(SnowShape::Sphere { radius: 2.0 })));
    for _ in 0..30 {
        app.update();
    }
    let scene = app.world().resource::<FrameBodies>().0.clone();
    let kept: Vec<_> = scene.bodies.iter().filter(|b| b.shape != bevy_avalanche::sim::bodies::layout::SHAPE_NONE).collect();
    assert_eq!(kept.len(), 1, "only the valid rock is a collider");
    assert!(scene.planes.iter().all(|p| p.is_finite()));
    let stats = app.world().resource::<SimStats>();
    assert!(stats.live > 100 && stats.removed_non_finite == 0 && stats.centroid.is_finite(), "{stats:?}");
}

/// Generated heightmaps take out-of-range arguments without a panic, falling back as documented:
/// at least one cell a side, a 1 m cell, height 0 where a height is not finite, slopes within
/// ±89°.
#[test]
fn generated_heightmaps_fall_back_on_bad_arguments() {
    use bevy_avalanche::terrain::ProceduralMountain;
    let flat = Heightmap::flat(0, f32::NAN, f32::INFINITY);
    assert_eq!((flat.width, flat.depth, flat.cell_size), (2, 2, 1.0));
    assert!(flat.heights.iter().all(|&h| h == 0.0));
    let level = Heightmap::inclined(4, -1.0, f32::NAN);
    assert!(level.cell_size == 1.0 && level.heights.iter().all(|&h| h == 0.0), "{:?}", level.heights);
    let steep = Heightmap::inclined(4, 1.0, 10.0);
    let drop = steep.heights[0] - steep.heights[1];
    assert!((drop - 89f32.to_radians().tan()).abs() < 1e-3, "clamped to 89°: a drop of {drop} m a cell");
    let m = ProceduralMountain { cells: 0, cell_size: f32::NAN, height: f32::INFINITY, seed: 1 }.build();
    assert_eq!((m.width, m.depth, m.cell_size), (2, 2, 1.0));
    assert!(m.heights.iter().all(|h| h.is_finite()));
    // What they give loads as terrain.
    assert!(Heightmap::new(m.width, m.depth, m.cell_size, m.origin, m.heights.clone()).is_ok());
}
