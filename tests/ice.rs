//! Ice slates on rapier: the fracture, the heightfield, breakable joints, and the snow's push.

use std::collections::HashSet;

use bevy::prelude::*;
use bevy_avalanche::ice::fracture::{jittered_seeds, voronoi};
use bevy_avalanche::ice::terrain::heightfield;
use bevy_avalanche::ice::{ICE_DENSITY, JointLoad};
use bevy_avalanche::prelude::*;
use bevy_rapier3d::prelude::*;
use bevy_rapier3d::rapier::parry::query::{Ray, RayCast};

#[test]
fn the_fracture_tiles_the_slab_into_connected_convex_slates() {
    let bounds = Rect::from_corners(Vec2::new(-18.0, -7.0), Vec2::new(18.0, 7.0));
    let seeds = jittered_seeds(bounds, 232, 1);
    assert_eq!(seeds.len(), 232);
    let (cells, edges) = voronoi(bounds, &seeds);
    let area: f32 = cells.iter().map(|c| c.area_centroid().0).sum();
    assert!((area - 36.0 * 14.0).abs() < 0.05, "cells cover {area} m² of 504");
    for c in &cells {
        let (a, centre) = c.area_centroid();
        assert!(a > 0.3, "a sliver of {a} m²");
        let outline: Vec<Vec2> = c.corners.iter().map(|p| *p - centre).collect();
        assert!(SnowShape::prism(&outline, 0.6).is_some(), "cell {:?} is not convex", c.corners);
    }
    // Every shared edge is seen from both cells, with the same end points.
    for e in &edges {
        let other = &cells[e.b];
        let n = other.corners.len();
        let found =
            (0..n).any(|k| other.neighbours[k] == Some(e.a) && other.corners[k].distance(e.to) < 1e-3 && other.corners[(k + 1) % n].distance(e.from) < 1e-3);
        assert!(found, "edge {e:?} not mirrored");
    }
    // The joints connect every slate.
    let mut seen = HashSet::from([0usize]);
    let mut frontier = vec![0usize];
    while let Some(i) = frontier.pop() {
        for e in edges.iter().filter(|e| e.a == i || e.b == i) {
            let j = if e.a == i { e.b } else { e.a };
            if seen.insert(j) {
                frontier.push(j);
            }
        }
    }
    assert_eq!(seen.len(), cells.len());
}

#[test]
fn the_heightfield_matches_the_collision_planes() {
    let map = bevy_avalanche::ice::cliff::IceCliff::default().build();
    let planes = TerrainPlanes::from_heightmap(&map, 1);
    let (collider, transform) = heightfield(&map);
    let shape = collider.raw.as_heightfield().expect("a heightfield");
    let mut worst = 0.0f32;
    for k in 0..400 {
        let (x, z) = (3.7 + (k % 20) as f32 * 7.9, 2.3 + (k / 20) as f32 * 11.1);
        let Some(h) = planes.height_at(x, z) else { continue };
        let origin = Vec3::new(x, 500.0, z) - transform.translation;
        let toi = shape.cast_local_ray(&Ray::new(origin, Vec3::NEG_Y), 1e4, true).expect("the ray hits the ground");
        worst = worst.max((500.0 - toi - h).abs());
    }
    assert!(worst < 1e-3, "heightfield and planes differ by {worst} m");
}

/// Avalanche plugins on the CPU path (no renderer) with rapier: the avalanche clock drives both.
fn physics_app() -> App {
    let mut app = App::new();
    app.add_plugins((MinimalPlugins, AssetPlugin::default(), TransformPlugin, AvalanchePlugins, IcePlugin));
    app.insert_resource(SimConfig { capacity: 8192, grid_dims: UVec3::new(64, 32, 64), backend: bevy_avalanche::sim::BackendChoice::Cpu, ..default() });
    app.world_mut().resource_mut::<Time<AvalancheSim>>().context_mut().mode = ClockMode::FixedSubsteps(5);
    let handle = app.world_mut().resource_mut::<Assets<Heightmap>>().add(Heightmap::flat(64, 1.0, 0.0));
    app.world_mut().spawn(AvalancheTerrain { heightmap: handle, mesh: false });
    app
}

fn joints(app: &mut App) -> usize {
    app.world_mut().query::<&BreakableJoint>().iter(app.world()).count()
}

fn slates(app: &mut App) -> Vec<(Entity, Vec3)> {
    app.world_mut().query::<(Entity, &IceSlate, &Transform)>().iter(app.world()).map(|(e, _, t)| (e, t.translation)).collect()
}

fn small_shelf() -> IceShelf {
    IceShelf { centre: Vec3::new(32.0, 0.01, 32.0), size: Vec2::new(9.0, 6.0), slates: 24, ..default() }
}

#[test]
fn a_fractured_slab_at_rest_stays_intact() {
    let mut app = physics_app();
    let shelf = small_shelf();
    app.world_mut().commands().queue(move |world: &mut World| {
        shelf.spawn(&mut world.commands(), |_| None);
    });
    app.update();
    let (before, joints_before) = (slates(&mut app), joints(&mut app));
    assert_eq!(before.len(), 24);
    assert!(joints_before > 24, "{joints_before} joints");
    for _ in 0..120 {
        app.update();
    }
    let after = slates(&mut app);
    assert_eq!(joints(&mut app), joints_before, "no joint broke under gravity");
    assert_eq!(after.len(), 24, "slates are conserved");
    let moved = before.iter().zip(&after).map(|(a, b)| a.1.distance(b.1)).fold(0.0f32, f32::max);
    assert!(moved < 0.05, "a slate moved {moved} m at rest");
}

#[test]
fn pushed_past_its_strength_the_slab_breaks_into_separate_slates() {
    let mut app = physics_app();
    let shelf = small_shelf();
    app.world_mut().commands().queue(move |world: &mut World| {
        shelf.spawn(&mut world.commands(), |_| None);
    });
    for _ in 0..10 {
        app.update();
    }
    let joints_before = joints(&mut app);
    let (pushed, start) = slates(&mut app)[0];
    // A steady lift of 3 MN on one slate of about 2.5 t: far beyond what its joints hold.
    app.world_mut().entity_mut(pushed).insert(ExternalForce { force: Vec3::new(0.0, 3.0e6, 0.0), torque: Vec3::ZERO });
    let mut cursor = app.world().resource::<Messages<JointBroken>>().get_cursor();
    let mut broken = 0;
    for _ in 0..60 {
        app.update();
        broken += cursor.read(app.world().resource::<Messages<JointBroken>>()).count();
    }
    let after = slates(&mut app);
    assert_eq!(after.len(), 24, "slates are conserved");
    assert!(broken > 0 && joints(&mut app) == joints_before - broken, "{broken} broken of {joints_before}");
    let end = after.iter().find(|(e, _)| *e == pushed).unwrap().1;
    assert!(end.distance(start) > 0.5, "the pushed slate came free: {start} -> {end}");
}

#[test]
fn a_joint_carries_the_weight_it_holds() {
    let mut app = physics_app();
    let anchor = app.world_mut().spawn((RigidBody::Fixed, Transform::from_xyz(10.0, 20.0, 10.0))).id();
    let slate = app
        .world_mut()
        .spawn((RigidBody::Dynamic, Collider::cuboid(0.5, 0.25, 0.5), ColliderMassProperties::Density(ICE_DENSITY), Transform::from_xyz(10.0, 19.0, 10.0)))
        .id();
    let joint = FixedJointBuilder::new().local_anchor1(Vec3::new(0.0, -0.5, 0.0)).local_anchor2(Vec3::new(0.0, 0.5, 0.0));
    let j = app.world_mut().spawn((ImpulseJoint::new(anchor, joint), BreakableJoint { max_force: 1e9, max_torque: 1e9 }, ChildOf(slate))).id();
    for _ in 0..90 {
        app.update();
    }
    let load = *app.world().get::<JointLoad>(j).expect("load measured");
    let weight = ICE_DENSITY * 0.5 * 9.81;
    assert!((load.force - weight).abs() < 0.05 * weight, "joint force {} N, weight {weight} N", load.force);
    assert!(load.torque < 0.05 * weight, "torque {} N·m with the weight under the anchor", load.torque);
}

/// A slate-sized free block on flat ground, and a slab of snow sliding into it along +x.
fn snow_against_block(two_way: bool) -> (App, Entity) {
    let mut app = physics_app();
    app.insert_resource(SnowCoupling { two_way, ..default() });
    app.insert_resource(SimSettings { gravity: Vec3::new(0.0, -9.81, 0.0), ..default() });
    // The paper's viscous terrain friction keeps the slab sliding far enough to pass the block.
    app.insert_resource(SnowPreset::PAPER.terrain);
    let shape = SnowShape::Cuboid { half_extents: Vec3::new(0.5, 1.5, 2.0) };
    let block = app
        .world_mut()
        .spawn((
            Transform::from_xyz(30.0, 1.501, 32.0),
            RigidBody::Dynamic,
            Collider::cuboid(0.5, 1.5, 2.0),
            ColliderMassProperties::Density(300.0),
            Friction::coefficient(0.05),
            Velocity::default(),
            SnowCollider::new(shape),
            SnowImpulse::default(),
        ))
        .id();
    let zone = ReleaseZone { velocity: Vec3::new(6.0, 0.0, 0.0), ..ReleaseZone::rect(Vec2::new(24.0, 32.0), Vec2::new(4.0, 1.8), 2.0) };
    app.world_mut().spawn(zone);
    (app, block)
}

#[test]
fn snow_pushes_a_free_slate_and_coupling_off_leaves_it_untouched() {
    let mut results = Vec::new();
    for two_way in [true, false] {
        let (mut app, block) = snow_against_block(two_way);
        app.update();
        let start = app.world().get::<Transform>(block).unwrap().translation;
        for _ in 0..80 {
            app.update();
        }
        let end = app.world().get::<Transform>(block).unwrap().translation;
        let snow = *app.world().get::<SnowImpulse>(block).unwrap();
        let particles = app.world().resource::<bevy_avalanche::sim::CpuBackend>().particles.clone();
        // Snow in the block's shadow: past its back face and within its width and height.
        let pose = *app.world().get::<Transform>(block).unwrap();
        let beyond = particles
            .iter()
            .filter(|p| {
                let local = pose.rotation.inverse() * (p.position() - pose.translation);
                p.is_alive() && local.x > 0.5 && local.z.abs() < 1.5 && local.y.abs() < 1.5
            })
            .count();
        results.push((two_way, end - start, snow, beyond, particles.len()));
    }
    let (_, moved, snow, beyond, n) = results[0];
    assert!(n > 50, "{n} particles");
    assert!(snow.total_linear.x > 0.0 && snow.total_linear.x > 3.0 * snow.total_linear.z.abs(), "{snow:?}");
    assert!(moved.x > 0.05, "the slate moved {moved} along the stream");
    assert!(beyond < n / 20, "{beyond} of {n} particles went through the slate");
    let (_, moved, snow, beyond, _) = results[1];
    assert_eq!(snow.total_linear, Vec3::ZERO, "coupling off: no impulse");
    assert!(moved.xz().length() < 1e-3 && moved.y.abs() < 5e-3, "coupling off: the slate moved {moved}");
    assert!(beyond > n / 4, "coupling off: the snow passes through ({beyond} of {n} beyond)");
}

#[test]
fn the_scripted_shelf_breaks_loose_and_falls_off_the_cliff() {
    use bevy_avalanche::ice::cliff::IceCliff;
    let mut app = App::new();
    app.add_plugins((MinimalPlugins, AssetPlugin::default(), TransformPlugin, AvalanchePlugins, IcePlugin));
    app.insert_resource(SimConfig { capacity: 1024, backend: bevy_avalanche::sim::BackendChoice::Cpu, ..default() });
    app.world_mut().resource_mut::<Time<AvalancheSim>>().context_mut().mode = ClockMode::FixedSubsteps(5);
    let cliff = IceCliff::default();
    let handle = app.world_mut().resource_mut::<Assets<Heightmap>>().add(cliff.build());
    app.world_mut().spawn(AvalancheTerrain { heightmap: handle, mesh: false });
    let shelf = IceShelf {
        centre: Vec3::new(0.5 * cliff.cells.x as f32, cliff.ledge_y() + 0.02, cliff.ledge.y + 3.0),
        hold_behind_z: Some(f32::INFINITY),
        ..default()
    };
    app.world_mut().commands().queue(move |world: &mut World| {
        shelf.spawn(&mut world.commands(), |_| None);
    });
    app.insert_resource(IceSequence { break_at: 0.2, release_at: 100.0, release: None, broken: false, released: false });
    app.update();
    let joints_before = joints(&mut app);
    let start = std::time::Instant::now();
    for _ in 0..150 {
        app.update();
    }
    let after = slates(&mut app);
    let fallen = after.iter().filter(|(_, p)| p.y < cliff.ledge_y() - 3.0).count();
    let broken = joints_before - joints(&mut app);
    eprintln!("{fallen} of {} slates fell, {broken} of {joints_before} joints broke, {:?}", after.len(), start.elapsed());
    assert_eq!(after.len(), 232);
    assert!(fallen > 100, "{fallen} slates fell off the cliff");
    assert!(broken > joints_before / 3, "{broken} of {joints_before} joints broke");
}

#[test]
fn degenerate_shelves_fracture_without_panicking() {
    for shelf in [
        IceShelf { slates: 0, ..default() },
        IceShelf { size: Vec2::ZERO, ..default() },
        IceShelf { size: Vec2::new(f32::NAN, 3.0), thickness: f32::NAN, ..default() },
        IceShelf { size: Vec2::new(-4.0, 2.0), slates: 3, ..default() },
    ] {
        let fractured = shelf.fracture();
        for (slate, transform) in &fractured.slates {
            // A slate that is not a proper convex prism gets no body; a proper one is convex.
            if let Some(shape) = SnowShape::prism(&slate.outline, slate.half_thickness) {
                assert!(shape.is_valid() && transform.translation.is_finite(), "{shelf:?}");
            }
        }
    }
}
