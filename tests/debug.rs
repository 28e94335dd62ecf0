//! Debug drawing: zone outlines where the zones release, draped on the terrain; convex edges;
//! the plugin in a headless app.

use avalanche_examples::headless::{finish_for_manual_updates, headless_plugins};
use bevy::prelude::*;
use bevy_avalanche::coupling::SnowShape;
use bevy_avalanche::debug::{convex_edges, draped, zone_outline};
use bevy_avalanche::prelude::*;
use bevy_avalanche::sim::spawn::{release_particles_at, zone_placement};

#[test]
fn a_turned_zone_is_outlined_around_the_snow_it_releases() {
    let zone = ReleaseZone::rect(Vec2::ZERO, Vec2::new(10.0, 2.0), 1.0);
    let transform = GlobalTransform::from(Transform::from_xyz(50.0, 0.0, 40.0).with_rotation(Quat::from_rotation_y(0.6)));
    let place = zone_placement(Some(&transform));
    let outline = zone_outline(&zone.shape, place);
    assert_eq!(outline.len(), 5, "closed");
    assert_eq!(outline[0], outline[4]);
    let planes = TerrainPlanes::from_heightmap(&Heightmap::inclined(96, 1.0, 0.4), 1);
    let particles = release_particles_at(&zone, place, &planes, 0.5, u64::MAX).unwrap();
    // Every particle inside the outline (even-odd over the drawn polygon), none far from it.
    let polygon = ReleaseShape::Polygon(outline[..4].to_vec());
    assert!(particles.iter().all(|p| polygon.contains(p.position().xz())));
    assert!(particles.iter().any(|p| polygon.distance(p.position().xz()) == 0.0 && (p.position().xz() - place.translation).length() > 9.0));
    // Draped 0.3 m above the terrain, a point per cell at least.
    let line = draped(&outline, &planes);
    assert!(line.len() >= 48, "{} points", line.len());
    for p in line.iter().flatten() {
        assert!((p.y - planes.height_at(p.x, p.z).unwrap() - 0.3).abs() < 1e-3);
    }
}

#[test]
fn a_cubes_convex_edges_are_its_twelve() {
    let planes: Vec<Vec4> = [Vec3::X, -Vec3::X, Vec3::Y, -Vec3::Y, Vec3::Z, -Vec3::Z].iter().map(|n| n.extend(1.0)).collect();
    let corners: Vec<Vec3> = (0..8).map(|i| Vec3::new([-1.0, 1.0][i & 1], [-1.0, 1.0][(i >> 1) & 1], [-1.0, 1.0][i >> 2])).collect();
    let edges = convex_edges(&planes, &corners);
    assert_eq!(edges.len(), 12);
    assert!(edges.iter().all(|(a, b)| (a.distance(*b) - 2.0).abs() < 1e-6));
}

#[test]
fn the_debug_plugin_draws_in_a_headless_app() {
    let mut app = App::new();
    app.add_plugins((headless_plugins().disable::<bevy::log::LogPlugin>(), AvalanchePlugins, AvalancheDebugPlugin));
    let handle = app.world_mut().resource_mut::<Assets<Heightmap>>().add(Heightmap::inclined(64, 1.0, 0.5));
    app.world_mut().spawn(AvalancheTerrain::new(handle));
    app.insert_resource(SimConfig { capacity: 4096, grid_dims: UVec3::new(64, 32, 64), ..default() });
    app.world_mut().spawn((ReleaseZone::rect(Vec2::new(20.0, 32.0), Vec2::splat(4.0), 1.0), Armed));
    app.world_mut().spawn(ReleaseZone::rect(Vec2::new(40.0, 32.0), Vec2::splat(4.0), 1.0));
    for shape in [SnowShape::Sphere { radius: 1.0 }, SnowShape::Capsule { half_height: 2.0, radius: 0.5 }, SnowShape::Cuboid { half_extents: Vec3::ONE }] {
        app.world_mut().spawn((SnowCollider::new(shape), Transform::from_xyz(30.0, 20.0, 20.0)));
    }
    finish_for_manual_updates(&mut app);
    for _ in 0..3 {
        app.update();
    }
    app.world_mut().resource_mut::<AvalancheDebug>().zones = false;
    app.update();
    assert!(app.world().resource::<SimStats>().live > 0);
}
