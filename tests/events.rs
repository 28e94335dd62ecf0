//! Gameplay events: contact started/ended for the bodies that opt in, on both paths.

use avalanche_examples::headless::{finish_for_manual_updates, headless_plugins};
use bevy::prelude::*;
use bevy_avalanche::prelude::*;

/// Snow released on a 35° incline flows +x past four spheres of radius 1.5 m: `hit` in its path
/// with events, `mute` in its path without them, `aside` with events 30 m to the side, `heavy`
/// in its path with a threshold no delivery reaches; after 120 frames a reset takes the snow
/// away. Returns each one's (started, ended) events.
fn run(mut app: App, backend: BackendChoice) -> [(Vec<SnowContactStarted>, Vec<SnowContactEnded>); 4] {
    let map = Heightmap::inclined(96, 1.0, 35f32.to_radians());
    let planes = TerrainPlanes::from_heightmap(&map, 1);
    let handle = app.world_mut().resource_mut::<Assets<Heightmap>>().add(map);
    app.world_mut().spawn(AvalancheTerrain::new(handle));
    app.world_mut().spawn((ReleaseZone::rect(Vec2::new(24.0, 40.0), Vec2::new(6.0, 10.0), 2.0), Armed));
    app.insert_resource(SimConfig { capacity: 4096, grid_dims: UVec3::new(64, 32, 64), backend, ..default() });
    app.world_mut().resource_mut::<Time<AvalancheSim>>().context_mut().mode = ClockMode::FixedSubsteps(20);
    let mut sphere = |x: f32, z: f32, events: Option<f32>| {
        let at = Vec3::new(x, planes.height_at(x, z).unwrap() + 1.5, z);
        let mut e = app.world_mut().spawn((SnowCollider::new(SnowShape::Sphere { radius: 1.5 }), Transform::from_translation(at), SnowImpulse::default()));
        if let Some(threshold) = events {
            e.insert(SnowContactEvents::new(threshold));
        }
        e.id()
    };
    let bodies = [sphere(42.0, 36.0, Some(1.0)), sphere(42.0, 44.0, None), sphere(42.0, 74.0, Some(1.0)), sphere(48.0, 40.0, Some(1e9))];
    finish_for_manual_updates(&mut app);
    let zone = app.world_mut().query_filtered::<Entity, With<ReleaseZone>>().single(app.world()).unwrap();
    app.update();
    app.world_mut().write_message(TriggerRelease { zone });
    let (mut started, mut ended) = (Vec::new(), Vec::new());
    for frame in 0..130 {
        if frame == 120 {
            // Snow heaped against a sphere stays; the reset takes it away.
            app.world_mut().write_message(ResetAvalanche);
        }
        app.update();
        started.extend(app.world_mut().resource_mut::<Messages<SnowContactStarted>>().drain());
        ended.extend(app.world_mut().resource_mut::<Messages<SnowContactEnded>>().drain());
    }
    assert_eq!(app.world().resource::<SimStats>().backend, if backend == BackendChoice::Cpu { SimBackend::Cpu } else { SimBackend::Gpu });
    bodies.map(|b| (started.iter().filter(|s| s.entity == b).copied().collect(), ended.iter().filter(|e| e.entity == b).copied().collect()))
}

fn check(events: &[(Vec<SnowContactStarted>, Vec<SnowContactEnded>); 4]) {
    let [(hit_started, hit_ended), mute, aside, heavy] = events;
    assert!(!hit_started.is_empty(), "the sphere in the flow's path was hit");
    assert!(hit_started.iter().all(|s| s.impulse > 1.0), "{hit_started:?}");
    assert_eq!(hit_ended.len(), hit_started.len(), "every contact ended, at the latest when the snow was reset");
    assert!(hit_ended.iter().zip(hit_started).all(|(e, s)| e.peak_impulse >= s.impulse));
    for (name, (s, e)) in [("without events", mute), ("aside", aside), ("above its threshold", heavy)] {
        assert!(s.is_empty() && e.is_empty(), "a sphere {name} got events: {s:?} {e:?}");
    }
}

#[test]
fn bodies_that_opt_in_hear_the_snow_start_and_stop_pushing_them_on_the_cpu() {
    let mut app = App::new();
    app.add_plugins((MinimalPlugins, AssetPlugin::default(), bevy::transform::TransformPlugin, AvalanchePlugins));
    check(&run(app, BackendChoice::Cpu));
}

#[test]
fn bodies_that_opt_in_hear_the_snow_start_and_stop_pushing_them_on_the_gpu() {
    let mut app = App::new();
    app.add_plugins((headless_plugins().disable::<bevy::log::LogPlugin>(), AvalanchePlugins));
    check(&run(app, BackendChoice::Auto));
}

/// A body that opts in after the snow has pushed it hears only what comes after: its earlier
/// totals are not one big first delivery.
#[test]
fn a_body_that_opts_in_late_starts_from_its_totals_then() {
    use bevy_avalanche::coupling::ImpulseDeliveries;
    let mut app = App::new();
    app.add_plugins((MinimalPlugins, AssetPlugin::default(), bevy::transform::TransformPlugin, AvalanchePlugins));
    app.world_mut().resource_mut::<Time<AvalancheSim>>().context_mut().paused = true;
    finish_for_manual_updates(&mut app);
    let pushed = SnowImpulse { total_linear: Vec3::new(900.0, 0.0, 0.0), contacts: 40, ..default() };
    let body = app.world_mut().spawn((SnowCollider::new(SnowShape::Sphere { radius: 1.0 }), pushed)).id();
    app.update();
    app.world_mut().entity_mut(body).insert(SnowContactEvents::new(10.0));
    // Deliveries of 5 N·s (under the threshold), then of 20 N·s.
    let mut started = Vec::new();
    for step in [5.0, 5.0, 20.0] {
        app.world_mut().resource_mut::<ImpulseDeliveries>().0 += 1;
        let mut impulse = app.world_mut().get_mut::<SnowImpulse>(body).unwrap();
        impulse.total_linear.x += step;
        impulse.contacts += 1;
        app.update();
        started.extend(app.world_mut().resource_mut::<Messages<SnowContactStarted>>().drain().map(|s| s.impulse));
    }
    assert_eq!(started.len(), 1, "one contact, from the 20 N·s delivery: {started:?}");
    assert!((started[0] - 20.0).abs() < 1e-3, "{started:?}");
}
