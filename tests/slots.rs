//! Slots recycle: releases overwrite removed particles on both paths, with exact counts.

use avalanche_examples::headless::{finish_for_manual_updates, headless_plugins};
use bevy::prelude::*;
use bevy_avalanche::prelude::*;
use bevy_avalanche::sim::ReleaseFailed;
use bevy_avalanche::sim::slots::ParticleSlots;
use bevy_avalanche::sim::spawn::release_particles;

/// A zone at the +x edge of flat ground whose snow leaves the terrain at 40 m/s within a few
/// frames: a release, then its removal, over and over.
fn zone() -> ReleaseZone {
    ReleaseZone { velocity: Vec3::new(40.0, 0.0, 0.0), ..ReleaseZone::rect(Vec2::new(58.0, 32.0), Vec2::new(4.5, 8.0), 1.0) }
}

/// Snow that stays where it is released, in the middle of the ground, while the other comes and
/// goes: its slots must never be taken.
fn stay() -> ReleaseZone {
    ReleaseZone::rect(Vec2::new(20.0, 32.0), Vec2::splat(3.0), 1.0)
}

/// Releases the zone 100 times, each once the last release has left, beside snow that stays, with
/// room for the staying snow and 1/0.9 of one release; returns (released per release, staying
/// particles, final stats, slots in use at most, the staying snow as read back at the end).
fn hundred_releases(mut app: App, backend: BackendChoice) -> (u64, u64, SimStats, u32, Vec<Vec3>) {
    let map = Heightmap::flat(64, 1.0, 0.0);
    let planes = TerrainPlanes::from_heightmap(&map, 1);
    let per_release = release_particles(&zone(), &planes, 0.5, u64::MAX).unwrap().len() as u64;
    let staying = release_particles(&stay(), &planes, 0.5, u64::MAX).unwrap().len() as u64;
    let handle = app.world_mut().resource_mut::<Assets<Heightmap>>().add(map);
    app.world_mut().spawn(AvalancheTerrain::new(handle));
    app.world_mut().spawn(stay());
    let capacity = staying as u32 + (per_release as f64 / 0.9).ceil() as u32;
    app.insert_resource(SimConfig { capacity, grid_dims: UVec3::new(64, 32, 64), backend, ..default() });
    app.world_mut().resource_mut::<Time<AvalancheSim>>().context_mut().mode = ClockMode::FixedSubsteps(8);
    let zone = app.world_mut().spawn((zone(), Armed)).id();
    finish_for_manual_updates(&mut app);
    app.update();
    let mut most = 0;
    for release in 0..100u64 {
        app.world_mut().write_message(TriggerRelease { zone });
        let mut frames = 0;
        loop {
            app.update();
            frames += 1;
            let stats = app.world().resource::<SimStats>();
            most = most.max(app.world().resource::<ParticleSlots>().in_use);
            if stats.released == (release + 1) * per_release + staying
                && stats.live as u64 == staying
                && stats.removed_outside as u64 == stats.released - staying
            {
                break;
            }
            assert!(frames < 60, "release {release}: {stats:?}");
        }
    }
    let failed = app.world_mut().resource_mut::<Messages<ReleaseFailed>>().drain().count();
    assert_eq!(failed, 0, "no release ran out of slots");
    let stats = app.world().resource::<SimStats>().clone();
    // The particles themselves, as a game reading them back sees them.
    app.insert_resource(SimReadback { enabled: true, interval: 1 });
    let mut left = Vec::new();
    for _ in 0..10 {
        app.update();
        left = app.world().resource::<ParticleSnapshot>().particles.iter().filter(|p| p.is_alive()).map(|p| p.position()).collect();
        if !left.is_empty() {
            break;
        }
    }
    (per_release, staying, stats, most, left)
}

fn check(per_release: u64, staying: u64, stats: &SimStats, most: u32, left: &[Vec3]) {
    assert_eq!(stats.released, 100 * per_release + staying, "{stats:?}");
    assert_eq!(stats.removed_outside as u64, 100 * per_release, "every leaving particle removed, and counted once");
    assert_eq!(stats.removed_non_finite, 0);
    assert_eq!(stats.live as u64, staying);
    assert!(most as u64 <= staying + (per_release as f64 / 0.9).ceil() as u64, "slots in use at most {most}");
    // The staying snow is all there, where it was released (it settles by millimetres).
    assert_eq!(left.len() as u64, staying, "live particles read back");
    assert!(left.iter().all(|p| (p.xz() - Vec2::new(20.0, 32.0)).abs().max_element() <= 3.01), "a staying particle moved or was replaced");
}

#[test]
fn a_hundred_releases_at_nine_tenths_of_the_capacity_recycle_their_slots_on_the_cpu() {
    let mut app = App::new();
    app.add_plugins((MinimalPlugins, AssetPlugin::default(), AvalanchePlugins));
    let (per_release, staying, stats, most, left) = hundred_releases(app, BackendChoice::Cpu);
    assert_eq!(stats.backend, SimBackend::Cpu);
    check(per_release, staying, &stats, most, &left);
}

#[test]
fn a_hundred_releases_at_nine_tenths_of_the_capacity_recycle_their_slots_on_the_gpu_as_on_the_cpu() {
    let mut app = App::new();
    app.add_plugins((headless_plugins().disable::<bevy::log::LogPlugin>(), AvalanchePlugins));
    let (per_release, staying, stats, most, left) = hundred_releases(app, BackendChoice::Auto);
    assert_eq!(stats.backend, SimBackend::Gpu);
    check(per_release, staying, &stats, most, &left);
    // The CPU path ends the same: the same counts, and the staying snow where the GPU's is.
    let mut app = App::new();
    app.add_plugins((MinimalPlugins, AssetPlugin::default(), AvalanchePlugins));
    let (_, _, cpu, _, cpu_left) = hundred_releases(app, BackendChoice::Cpu);
    assert_eq!(
        (stats.released, stats.live, stats.removed_outside, stats.removed_non_finite),
        (cpu.released, cpu.live, cpu.removed_outside, cpu.removed_non_finite)
    );
    let worst = left.iter().map(|p| cpu_left.iter().map(|q| p.distance(*q)).fold(f32::INFINITY, f32::min)).fold(0.0, f32::max);
    assert!(worst < 0.01, "a staying GPU particle lies {worst} m from every CPU one");
}

/// The GPU path's rule: counters read back after the last frame's substeps may miss particles
/// removed in its last substep that still sit among the live ones, so releases go past them only
/// by counters two or more frames old; counters from before a reset count for nothing.
#[test]
fn releases_on_the_gpu_go_by_counters_two_frames_old() {
    let mut slots = ParticleSlots::default();
    slots.next_frame();
    (slots.released, slots.in_use) = (100, 100);
    slots.next_frame();
    assert!(slots.removed_by(1, 60));
    assert_eq!(slots.first_free_on_gpu(), 100, "last frame's counters are not used yet");
    slots.next_frame();
    assert_eq!(slots.first_free_on_gpu(), 40, "100 released, 60 removed two frames ago");
    assert!(!slots.removed_by(1, 70), "older than counters already recorded");
    slots.reset();
    assert!(!slots.removed_by(2, 70), "taken before the reset");
    assert_eq!(slots.first_free_on_gpu(), 0);
}
