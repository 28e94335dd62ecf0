//! Triggers: zones placed by their transforms, armed zones released by a message or a blast, the
//! blast's push on both paths, and triggers that are rejected.

use bevy::prelude::*;
use bevy_avalanche::params::ActiveParams;
use bevy_avalanche::prelude::*;
use bevy_avalanche::sim::build_uniform;
use bevy_avalanche::sim::headless::HeadlessSim;
use bevy_avalanche::sim::layout::Particle;
use bevy_avalanche::sim::trigger::TriggerError;

use crate::common::{flat, gpu, grid, particle};

/// Flat ground 96 m square, read back every frame, the clock paused (nothing moves unless pushed).
fn scene(app: &mut App, backend: BackendChoice) {
    let handle = app.world_mut().resource_mut::<Assets<Heightmap>>().add(Heightmap::flat(96, 1.0, 0.0));
    app.world_mut().spawn(AvalancheTerrain::new(handle));
    app.insert_resource(SimConfig { capacity: 8192, grid_dims: UVec3::new(64, 32, 64), backend, ..default() });
    app.insert_resource(SimReadback { enabled: true, interval: 1 });
    app.world_mut().resource_mut::<Time<AvalancheSim>>().context_mut().paused = true;
}

/// A CPU-path app (with transforms propagated) on the [`scene`].
fn app() -> App {
    let mut app = App::new();
    app.add_plugins((MinimalPlugins, AssetPlugin::default(), bevy::transform::TransformPlugin, AvalanchePlugins));
    scene(&mut app, BackendChoice::Cpu);
    app
}

fn particles(app: &App) -> Vec<Particle> {
    app.world().resource::<ParticleSnapshot>().particles.iter().copied().filter(|p| p.is_alive()).collect()
}

fn extent(ps: &[Particle]) -> (Vec2, Vec2) {
    ps.iter().map(|p| p.position().xz()).fold((Vec2::INFINITY, Vec2::NEG_INFINITY), |(lo, hi), p| (lo.min(p), hi.max(p)))
}

fn rejections(app: &mut App) -> Vec<TriggerError> {
    let mut messages = app.world_mut().resource_mut::<Messages<TriggerRejected>>();
    messages.drain().map(|m| m.error).collect()
}

#[test]
fn a_turned_zone_releases_where_its_transform_puts_it() {
    let mut app = app();
    // 20 m along local x, 4 m along local z; turned 90° about +Y, local +x points to world −z.
    let zone = ReleaseZone::rect(Vec2::ZERO, Vec2::new(10.0, 2.0), 1.0);
    app.world_mut().spawn((zone, Transform::from_xyz(50.0, 30.0, 40.0).with_rotation(Quat::from_rotation_y(std::f32::consts::FRAC_PI_2))));
    app.update();
    let ps = particles(&app);
    assert!(!ps.is_empty());
    let (lo, hi) = extent(&ps);
    // Lattice sites lie within the outline, at most one spacing (1.001 m) short of its edges.
    for (got, want) in [(lo, Vec2::new(48.0, 30.0)), (hi, Vec2::new(52.0, 50.0))] {
        assert!((got - want).abs().max_element() < 1.1, "extent {lo}..{hi}, outline (48, 30)..(52, 50)");
    }
    // Its mass is ρ·V of the 80 m² slab, 1 m thick.
    let mass: f32 = ps.iter().map(Particle::mass).sum();
    assert!((mass / (300.0 * 80.0) - 1.0).abs() < 1e-4, "mass {mass} kg");
}

#[test]
fn an_armed_zone_waits_for_its_trigger_and_a_spent_one_releases_again() {
    let mut app = app();
    let zone = app.world_mut().spawn((ReleaseZone::rect(Vec2::new(30.0, 30.0), Vec2::splat(3.0), 1.0), Armed)).id();
    for _ in 0..3 {
        app.update();
    }
    assert_eq!(app.world().resource::<SimStats>().slots, 0, "armed: nothing released");
    app.world_mut().write_message(TriggerRelease { zone });
    app.update();
    let once = app.world().resource::<SimStats>().slots;
    assert!(once > 0);
    app.update();
    assert_eq!(app.world().resource::<SimStats>().slots, once, "released once");
    app.world_mut().write_message(TriggerRelease { zone });
    app.update();
    assert_eq!(app.world().resource::<SimStats>().slots, 2 * once, "a spent zone lays its slab again");
    // A reset empties the snow; the armed zone waits again.
    app.world_mut().write_message(ResetAvalanche);
    app.update();
    assert_eq!(app.world().resource::<SimStats>().slots, 0);
}

#[test]
fn a_blast_releases_the_zones_it_reaches_and_pushes_the_snow_away_from_its_centre() {
    let mut app = app();
    let near = app.world_mut().spawn((ReleaseZone::rect(Vec2::new(20.0, 20.0), Vec2::splat(3.0), 1.0), Armed)).id();
    let far = app.world_mut().spawn((ReleaseZone::rect(Vec2::new(70.0, 70.0), Vec2::splat(3.0), 1.0), Armed)).id();
    app.update();
    // 5 m from the near zone's edge, 50 m from the far one's.
    let blast = SnowBlast { center: Vec3::new(28.0, 1.0, 20.0), radius: 8.0, impulse: 2000.0 };
    app.world_mut().write_message(blast);
    app.update();
    assert!(app.world().get::<Released>(near).is_some_and(|r| r.particles > 0), "the near zone released");
    assert!(app.world().get::<Released>(far).is_none(), "the far zone still armed");
    let ps = particles(&app);
    let mut pushed = 0;
    for p in &ps {
        let d = p.position() - blast.center;
        let expected = (1.0 - d.length() / blast.radius).max(0.0) * blast.impulse * p.vel_inv_mass.w;
        assert!((p.velocity().length() - expected).abs() < 1e-4 * expected.max(1.0), "speed {} vs {expected}", p.velocity().length());
        if expected > 0.0 {
            pushed += 1;
            assert!(p.velocity().normalize().dot(d.normalize()) > 0.9999, "pushed away from the centre");
        }
    }
    assert!(pushed > 10 && pushed < ps.len(), "{pushed} of {} pushed", ps.len());
}

#[test]
fn bad_triggers_are_rejected_and_change_nothing() {
    let mut app = app();
    let zone = app.world_mut().spawn((ReleaseZone::rect(Vec2::new(30.0, 30.0), Vec2::splat(3.0), 1.0), Armed)).id();
    app.world_mut().spawn(ReleaseZone::rect(Vec2::new(60.0, 60.0), Vec2::splat(2.0), 1.0));
    app.update();
    let before = particles(&app);
    assert!(!before.is_empty());
    let gone = app.world_mut().spawn_empty().id();
    app.world_mut().despawn(gone);
    app.world_mut().write_message(TriggerRelease { zone: gone });
    for blast in [
        SnowBlast { center: Vec3::new(f32::NAN, 0.0, 30.0), radius: 5.0, impulse: 1.0 },
        SnowBlast { center: Vec3::new(30.0, 0.0, 30.0), radius: 0.0, impulse: 1.0 },
        SnowBlast { center: Vec3::new(60.0, 0.0, 60.0), radius: 5.0, impulse: f32::INFINITY },
        SnowBlast { center: Vec3::new(60.0, 0.0, 60.0), radius: 5.0, impulse: -1.0 },
    ] {
        app.world_mut().write_message(blast);
    }
    app.update();
    let errors = rejections(&mut app);
    assert_eq!(errors.len(), 5, "{errors:?}");
    assert_eq!(errors[0], TriggerError::NotAZone(gone));
    for (error, field) in errors[1..].iter().zip(["center", "radius", "impulse", "impulse"]) {
        assert!(matches!(error, TriggerError::BadBlast { field: f, .. } if *f == field), "{error}");
    }
    assert_eq!(particles(&app), before, "nothing pushed");
    assert!(app.world().get::<Released>(zone).is_none(), "the armed zone still armed");
}

#[test]
fn blasts_on_the_gpu_push_as_the_cpu_oracle_does() {
    let planes = flat(32);
    let g = grid(UVec3::splat(32));
    let ps: Vec<Particle> =
        (0..400).map(|i| particle(Vec3::new(6.0 + (i % 20) as f32, 0.5 + (i / 200) as f32, 6.0 + (i / 20 % 10) as f32 * 1.5), Vec3::ZERO)).collect();
    let u = build_uniform(&ActiveParams::default(), &g, &planes, ps.len() as u32);
    let blasts = [
        SnowBlast { center: Vec3::new(10.0, 0.0, 10.0), radius: 6.0, impulse: 900.0 }.validate().unwrap(),
        SnowBlast { center: Vec3::new(20.0, 1.0, 12.0), radius: 4.0, impulse: 300.0 }.validate().unwrap(),
    ];
    let run = |mut sim: HeadlessSim| {
        sim.add(&ps);
        sim.blast(&blasts);
        sim.particles().unwrap()
    };
    let cpu = run(HeadlessSim::cpu(g, ps.len() as u32, &planes, u));
    let gpu = run(HeadlessSim::gpu_on(gpu().device.clone(), gpu().queue.clone(), g, ps.len() as u32, &planes, u).unwrap());
    let moved = cpu.iter().filter(|p| p.velocity().length() > 0.0).count();
    assert!(moved > 50 && moved < ps.len(), "{moved} pushed");
    for (c, g) in cpu.iter().zip(&gpu) {
        assert!((c.velocity() - g.velocity()).length() < 1e-5 * c.velocity().length().max(1.0), "{} vs {}", c.velocity(), g.velocity());
    }
}

/// The render world's blast pass, in a headless app on lavapipe: a blast that releases an armed
/// zone pushes its new snow as the CPU path's app does.
#[test]
fn a_blast_in_a_gpu_app_pushes_as_in_a_cpu_app() {
    use avalanche_examples::headless::{finish_for_manual_updates, headless_plugins};
    let blast = SnowBlast { center: Vec3::new(26.0, 1.0, 20.0), radius: 8.0, impulse: 2000.0 };
    let run = |mut app: App| {
        app.world_mut().spawn((ReleaseZone::rect(Vec2::new(20.0, 20.0), Vec2::splat(3.0), 1.0), Armed));
        finish_for_manual_updates(&mut app);
        app.update();
        app.world_mut().write_message(blast);
        for _ in 0..20 {
            app.update();
            if !particles(&app).is_empty() {
                break;
            }
        }
        let mut ps = particles(&app);
        ps.sort_by(|a, b| a.position().to_array().partial_cmp(&b.position().to_array()).unwrap());
        (ps, app.world().resource::<SimStats>().backend)
    };
    let mut gpu_app = App::new();
    gpu_app.add_plugins((headless_plugins().disable::<bevy::log::LogPlugin>(), AvalanchePlugins));
    scene(&mut gpu_app, BackendChoice::Auto);
    let (on_gpu, backend) = run(gpu_app);
    assert_eq!(backend, SimBackend::Gpu);
    let (on_cpu, backend) = run(app());
    assert_eq!(backend, SimBackend::Cpu);
    assert!(!on_cpu.is_empty());
    assert_eq!(on_gpu.len(), on_cpu.len());
    assert!(on_cpu.iter().any(|p| p.velocity().length() > 1.0), "the CPU app's snow was pushed");
    for (g, c) in on_gpu.iter().zip(&on_cpu) {
        assert!((g.velocity() - c.velocity()).length() < 1e-4 * c.velocity().length().max(1.0), "GPU {} vs CPU {}", g.velocity(), c.velocity());
    }
}

#[test]
fn a_zone_that_releases_on_entry_waits_for_a_body_over_it() {
    let mut app = app();
    let zone = app.world_mut().spawn((ReleaseZone::rect(Vec2::new(30.0, 30.0), Vec2::splat(4.0), 1.0), Armed, ReleaseOnEntry)).id();
    let other = app.world_mut().spawn((ReleaseZone::rect(Vec2::new(70.0, 30.0), Vec2::splat(4.0), 1.0), Armed)).id();
    let body = app.world_mut().spawn((SnowCollider::new(SnowShape::Sphere { radius: 1.0 }), Transform::from_xyz(20.0, 5.0, 30.0))).id();
    for _ in 0..3 {
        app.update();
    }
    assert!(app.world().get::<Released>(zone).is_none(), "the body is 6 m outside the zone");
    // Over the zone; then over the other zone, which does not release on entry.
    app.world_mut().get_mut::<Transform>(body).unwrap().translation = Vec3::new(28.0, 5.0, 31.0);
    app.update();
    assert!(app.world().get::<Released>(zone).is_some_and(|r| r.particles > 0), "released on entry");
    let slots = app.world().resource::<SimStats>().slots;
    app.world_mut().get_mut::<Transform>(body).unwrap().translation = Vec3::new(70.0, 5.0, 30.0);
    for _ in 0..3 {
        app.update();
    }
    assert!(app.world().get::<Released>(other).is_none(), "a zone without ReleaseOnEntry waits");
    assert_eq!(app.world().resource::<SimStats>().slots, slots, "released once");
}

/// Runs `app` (a [`scene`]) until its particle readback has caught up with its substeps.
fn caught_up(app: &mut App) {
    app.world_mut().resource_mut::<Time<AvalancheSim>>().context_mut().paused = true;
    for _ in 0..30 {
        app.update();
        if app.world().resource::<ParticleSnapshot>().substeps == app.world().resource::<SimStats>().substeps {
            return;
        }
    }
    panic!("the readback never caught up");
}

/// Every particle carries the number of the zone that released it and the second it did,
/// through a second of substeps (a reorder every one) and a later release, on both paths; the
/// zones' counts follow.
#[test]
fn every_particle_keeps_the_zone_and_second_that_released_it_on_both_paths() {
    use avalanche_examples::headless::{finish_for_manual_updates, headless_plugins};
    let centres = [Vec2::new(20.0, 20.0), Vec2::new(60.0, 60.0), Vec2::new(60.0, 20.0)];
    let run = |mut app: App| {
        let a = app.world_mut().spawn(ReleaseZone::rect(centres[0], Vec2::splat(3.0), 1.0)).id();
        let b = app.world_mut().spawn((ReleaseZone::rect(centres[1], Vec2::splat(2.0), 1.0), Armed)).id();
        let c = app.world_mut().spawn((ReleaseZone::rect(centres[2], Vec2::new(2.0, 4.0), 1.0), Armed)).id();
        finish_for_manual_updates(&mut app);
        app.update();
        app.world_mut().write_message(TriggerRelease { zone: b });
        app.update();
        // More than a second of substeps, then zone c.
        let mut time = app.world_mut().resource_mut::<Time<AvalancheSim>>();
        (time.context_mut().mode, time.context_mut().paused) = (ClockMode::FixedSubsteps(200), false);
        for _ in 0..40 {
            app.update();
            if app.world().resource::<Time<AvalancheSim>>().elapsed_secs() > 1.2 {
                break;
            }
        }
        caught_up(&mut app);
        let later = ParticleTag::second(app.world().resource::<SimStats>().sim_time);
        app.world_mut().write_message(TriggerRelease { zone: c });
        app.world_mut().resource_mut::<Time<AvalancheSim>>().context_mut().paused = false;
        for _ in 0..3 {
            app.update();
        }
        caught_up(&mut app);
        let world = app.world();
        let numbers = [a, b, c].map(|e| world.get::<ZoneNumber>(e).expect("numbered at its release").0);
        let snapshot = world.resource::<ParticleSnapshot>();
        assert_eq!(snapshot.tags.len(), snapshot.particles.len());
        let mut counts = std::collections::BTreeMap::new();
        for (p, tag) in snapshot.particles.iter().zip(&snapshot.tags).filter(|(p, _)| p.is_alive()) {
            let t = ParticleTag::unpack(*tag);
            let nearest = (0..3).min_by(|&i, &j| p.position().xz().distance(centres[i]).total_cmp(&p.position().xz().distance(centres[j]))).unwrap();
            assert_eq!(t.zone, numbers[nearest], "a particle at {} tagged {t:?}", p.position());
            *counts.entry((t.zone, t.released_s)).or_insert(0u32) += 1;
        }
        let zones = world.resource::<ZoneStats>();
        let counted = [a, b, c].map(|e| *zones.get(e).unwrap());
        let stats = world.resource::<SimStats>();
        assert_eq!(counted.iter().map(|z| z.released).sum::<u64>(), stats.released, "the zones' releases add up");
        assert_eq!(counted.iter().map(|z| z.live).sum::<u32>(), stats.live, "the zones' live snow adds up");
        assert!(counted.iter().all(|z| z.removals.gone() == 0), "nothing was removed: {counted:?}");
        assert_eq!(zones.counted_at_substep, stats.substeps);
        (numbers, later, counts, counted.map(|z| (z.released, z.live)), stats.backend)
    };
    let mut gpu_app = App::new();
    gpu_app.add_plugins((headless_plugins().disable::<bevy::log::LogPlugin>(), AvalanchePlugins));
    scene(&mut gpu_app, BackendChoice::Auto);
    let (on_gpu, on_cpu) = (run(gpu_app), run(app()));
    assert_eq!((on_gpu.4, on_cpu.4), (SimBackend::Gpu, SimBackend::Cpu));
    for (numbers, later, counts, counted, _) in [&on_gpu, &on_cpu] {
        assert_eq!(*numbers, [1, 2, 3], "numbered in the order they first released");
        assert!(*later >= 1, "zone c released a second or more after the others: {later}");
        let expected = [(numbers[0], 0), (numbers[1], 0), (numbers[2], *later)];
        assert_eq!(counts.keys().copied().collect::<Vec<_>>(), expected, "{counts:?}");
        for (key, (released, live)) in expected.iter().zip(counted) {
            assert_eq!((*released, *live), (counts[key] as u64, counts[key]), "zone {key:?}: nothing was removed");
        }
    }
    assert_eq!(on_gpu.2, on_cpu.2, "the same tags on both paths");
}

#[test]
fn a_tag_holds_its_zone_and_second_and_tells_the_age_across_the_wrap() {
    let tag = ParticleTag { zone: 65_535, released_s: 65_530 };
    assert_eq!(ParticleTag::unpack(tag.pack()), tag);
    assert_eq!(ParticleTag::unpack(7 | 3 << 16), ParticleTag { zone: 7, released_s: 3 });
    assert_eq!(tag.age_s(65_535.5), 5);
    assert_eq!(tag.age_s(65_536.0 + 10.0), 16, "the seconds wrap at 65,536");
    assert_eq!((ParticleTag::second(f32::NAN), ParticleTag::second(-3.0), ParticleTag::second(f32::INFINITY)), (0, 0, 0));
}
