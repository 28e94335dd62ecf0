//! Settled snow bakes into the terrain: a heap at rest leaves the simulation within the set time,
//! the deposit holds exactly its volume, later snow lands on the deposit, and the app keeps, draws,
//! saves and clears it; on both paths.

use avalanche_examples::headless::{finish_for_manual_updates, headless_plugins};
use bevy::math::{UVec3, Vec2, Vec3};
use bevy::prelude::*;
use bevy_avalanche::params::ActiveParams;
use bevy_avalanche::prelude::*;
use bevy_avalanche::sim::deposit::deposit_height_per_count;
use bevy_avalanche::sim::headless::HeadlessSim;
use bevy_avalanche::sim::layout::{Particle, SimUniform};
use bevy_avalanche::terrain::TerrainPlanes;

use crate::common::{Rng, block, flat, grid, headless, uniform};

/// The dry preset's granular contacts on Coulomb ground, with a flow density that makes each test
/// particle (157 kg) one cubic metre of snow: a lattice block's volume.
fn granular() -> ActiveParams {
    let terrain = TerrainContact { friction_law: FrictionLaw::Coulomb, coulomb_mu: 0.5, attraction: 0.0, flow_density: 157.0, ..SnowPreset::DRY_ICY.terrain };
    ActiveParams::try_new(SnowPreset::DRY_ICY.dem, terrain, SimSettings::default(), 157.0).unwrap()
}

const BAKING: SnowBaking = SnowBaking { rest_speed: 0.1, rest_time: 1.0, readback_interval: 1 };

fn baking_uniform(a: &ActiveParams, planes: &TerrainPlanes, n: u32) -> SimUniform {
    let mut u = uniform(a, &grid(UVec3::new(32, 16, 32)), planes, n);
    SnowBaking::write_uniform(Some(&BAKING), &mut u);
    u
}

fn path<'a>(on_gpu: bool, planes: &'a TerrainPlanes, u: SimUniform, capacity: u32) -> HeadlessSim<'a> {
    headless(on_gpu, grid(UVec3::new(32, 16, 32)), capacity, planes, u)
}

/// Volume (m³) under the deposit's piecewise-linear surface: each triangle of each cell, its area
/// times the mean of its corners' depths (independent of how the counts were made).
fn integrated_volume(planes: &TerrainPlanes, counts: &[u32]) -> f64 {
    let per = deposit_height_per_count(planes.cell_size) as f64;
    let w = (planes.cells.x + 1) as usize;
    let d = |x: usize, z: usize| counts[z * w + x] as f64 * per;
    let area = (planes.cell_size as f64).powi(2) / 2.0;
    let mut v = 0.0;
    for z in 0..planes.cells.y as usize {
        for x in 0..planes.cells.x as usize {
            v += area * (d(x, z) + d(x + 1, z) + d(x + 1, z + 1)) / 3.0;
            v += area * (d(x, z) + d(x, z + 1) + d(x + 1, z + 1)) / 3.0;
        }
    }
    v
}

struct Baked {
    counts: Vec<u32>,
    /// When every live particle was last slower than the rest speed without a break, and when the
    /// last one baked (s).
    all_slow_s: f32,
    all_baked_s: f32,
    first_bake_s: f32,
}

/// Drops a 6 × 3 × 6 block 1 m onto flat ground and runs frames of 0.1 s (substeps, then the bake
/// pass) until every particle has baked, or 15 s.
fn drop_and_bake(on_gpu: bool) -> Baked {
    let planes = flat(32);
    let a = granular();
    let heap = block(Vec3::new(13.5, 1.6, 13.5), 6, 3, 6, &mut Rng(5));
    let u = baking_uniform(&a, &planes, heap.len() as u32);
    let mut sim = path(on_gpu, &planes, u, heap.len() as u32);
    sim.add(&heap);
    let frame = (0.1 / u.dt).round() as u32;
    let (mut t, mut all_slow_s, mut first_bake_s) = (0.0, 0.0, None);
    while t < 15.0 {
        sim.step(frame);
        sim.bake();
        t += frame as f32 * u.dt;
        let live: Vec<Particle> = sim.particles().unwrap().into_iter().filter(Particle::is_alive).collect();
        if live.len() < heap.len() {
            first_bake_s.get_or_insert(t);
        }
        if live.is_empty() {
            break;
        }
        if live.iter().any(|p| p.velocity().length() >= BAKING.rest_speed) {
            all_slow_s = t;
        }
    }
    assert_eq!(sim.counters().unwrap().baked as usize, heap.len(), "every particle of the heap baked within 15 s");
    Baked { counts: sim.deposit().unwrap(), all_slow_s, all_baked_s: t, first_bake_s: first_bake_s.unwrap() }
}

fn check_heap(b: &Baked) {
    assert!(b.first_bake_s >= BAKING.rest_time, "a particle baked {} s in, before resting {} s", b.first_bake_s, BAKING.rest_time);
    // The heap is last seen moving at the end of one frame, so it comes to rest within the next
    // and is baked at the end of the frame in which the rest time runs out.
    let frame = 0.1 + 1e-3;
    let due = b.all_slow_s + frame + BAKING.rest_time + frame;
    assert!(b.all_baked_s <= due, "all baked at {} s; at rest from {} s at the latest, so due by {due} s", b.all_baked_s, b.all_slow_s + frame);
    // 108 particles of 157 kg at 157 kg/m³.
    let volume = integrated_volume(&flat(32), &b.counts);
    assert!((volume - 108.0).abs() <= 0.02 * 108.0, "deposit volume {volume} m³ for 108 m³ baked");
}

#[test]
fn a_heap_at_rest_bakes_within_the_set_time_into_a_deposit_of_its_volume() {
    let cpu = drop_and_bake(false);
    check_heap(&cpu);
    let gpu = drop_and_bake(true);
    check_heap(&gpu);
    // The same particles give the same counts; where they land differs by the paths' rounding.
    assert_eq!(gpu.counts.iter().map(|&c| c as u64).sum::<u64>(), cpu.counts.iter().map(|&c| c as u64).sum::<u64>());
    let centre = |c: &[u32]| {
        let w = 33;
        let s = c.iter().enumerate().fold(Vec2::ZERO, |a, (i, &n)| a + Vec2::new((i % w) as f32, (i / w) as f32) * n as f32);
        s / c.iter().map(|&n| n as f32).sum::<f32>()
    };
    assert!(centre(&gpu.counts).distance(centre(&cpu.counts)) < 0.3, "deposit centres {} (GPU) and {} (CPU)", centre(&gpu.counts), centre(&cpu.counts));
    let peak = |c: &[u32]| *c.iter().max().unwrap() as f32;
    assert!((peak(&gpu.counts) / peak(&cpu.counts) - 1.0).abs() < 0.25, "deepest sample {} (GPU) vs {} (CPU)", peak(&gpu.counts), peak(&cpu.counts));
}

#[test]
fn later_snow_lands_on_the_deposit_not_in_it() {
    for on_gpu in [false, true] {
        let planes = flat(32);
        let a = granular();
        let mut rng = Rng(9);
        let heap = block(Vec3::new(13.5, 0.55, 13.5), 6, 3, 6, &mut rng);
        let slab = block(Vec3::new(14.5, 6.0, 14.5), 4, 2, 4, &mut rng);
        let u = baking_uniform(&a, &planes, (heap.len() + slab.len()) as u32);
        let mut sim = path(on_gpu, &planes, u, (heap.len() + slab.len()) as u32);
        sim.add(&heap);
        let frame = (0.1 / u.dt).round() as u32;
        for _ in 0..60 {
            sim.step(frame);
            sim.bake();
        }
        assert_eq!(sim.counters().unwrap().baked as usize, heap.len(), "the heap baked (GPU: {on_gpu})");
        let deposit = SnowDeposit::from_counts(&planes, sim.deposit().unwrap()).unwrap();
        let surface = deposit.surface().unwrap().clone();
        let top = deposit.depth_at(16.0, 16.0);
        assert!(top > 1.5, "a deposit {top} m deep under the second slab");
        // No more baking: the second slab stays particles, to be measured.
        let mut u = *sim.uniform();
        u.bake_time = 0.0;
        sim.set_uniform(u).unwrap();
        sim.add(&slab);
        sim.step((3.0 / u.dt) as u32);
        let live: Vec<Particle> = sim.particles().unwrap().into_iter().filter(Particle::is_alive).collect();
        assert_eq!(live.len(), slab.len(), "the second slab stays on the terrain");
        for p in &live {
            let ground = surface.height_at(p.position().x, p.position().z).unwrap();
            assert!(p.position().y >= ground + 0.9 * p.radius(), "a particle at {} sank into the deposit (surface {ground} m, GPU: {on_gpu})", p.position());
        }
        let resting = live.iter().filter(|p| p.position().y - p.radius() > 1.0).count();
        assert!(resting * 2 > live.len(), "most of the slab rests on the deposit, above the bare ground ({resting} of {})", live.len());
    }
}

/// A slab 2 m deep (1 m particles) on flat ground, baking with `baking` under the dry preset's
/// granular contacts, 40 substeps a frame; a `SnowBurial` entity at its centre 0.5 m up.
fn baking_app(mut app: App, backend: BackendChoice, baking: SnowBaking, dem: DemParams) -> (App, Entity) {
    let handle = app.world_mut().resource_mut::<Assets<Heightmap>>().add(Heightmap::flat(64, 1.0, 0.0));
    app.world_mut().spawn(AvalancheTerrain::new(handle));
    app.insert_resource(SimConfig { capacity: 4096, grid_dims: UVec3::new(64, 32, 64), backend, ..default() });
    app.insert_resource(dem);
    app.insert_resource(TerrainContact { friction_law: FrictionLaw::Coulomb, coulomb_mu: 0.5, ..SnowPreset::DRY_ICY.terrain });
    app.insert_resource(baking);
    app.world_mut().resource_mut::<Time<AvalancheSim>>().context_mut().mode = ClockMode::FixedSubsteps(40);
    app.world_mut().spawn(ReleaseZone::rect(Vec2::splat(30.0), Vec2::splat(10.0), 2.0));
    let body = app.world_mut().spawn((Transform::from_xyz(30.0, 0.5, 30.0), SnowBurial::default())).id();
    finish_for_manual_updates(&mut app);
    (app, body)
}

/// Runs frames until the deposit holds every released particle, or `frames`.
fn bake_all(app: &mut App, frames: u32) -> bool {
    for _ in 0..frames {
        app.update();
        let stats = app.world().resource::<SimStats>();
        let volume = app.world().resource::<SnowDeposit>().volume();
        if stats.released > 0 && stats.baked as u64 == stats.released && volume > 0.0 && (volume - 2.0 * 400.0).abs() < 1.0 {
            return true;
        }
    }
    false
}

fn check_app(app: &mut App, body: Entity) {
    let stats = app.world().resource::<SimStats>().clone();
    assert_eq!(stats.live, 0, "no particle left moving");
    let zone = app.world().resource::<ZoneStats>().zones[0];
    let baked = bevy_avalanche::sim::layout::ZoneRemovals { baked: stats.baked, ..default() };
    assert_eq!((zone.released, zone.removals), (stats.released, baked), "the zone's particles all baked, and are counted so");
    let deposit = app.world().resource::<SnowDeposit>().clone();
    for (x, z) in [(30.0, 30.0), (24.0, 36.0)] {
        assert!((deposit.depth_at(x, z) - 2.0).abs() < 0.25, "deposit {} m deep at ({x}, {z}) under a 2 m slab", deposit.depth_at(x, z));
    }
    assert_eq!(deposit.depth_at(50.0, 30.0), 0.0, "nothing beside the slab");
    // The query and the burial see the deposit.
    assert!((app.world().resource::<SnowDepth>().at(30.0, 30.0) - 2.0).abs() < 0.25);
    let buried = app.world().get::<SnowBurial>(body).unwrap().depth;
    assert!((buried - 1.5).abs() <= 1.0, "buried {buried} m under 2 m of deposit, 0.5 m up");
    // Saved as a grid that reads back as the same depths.
    let dir = std::env::temp_dir().join(format!("bevy_avalanche_deposit_{:?}_{}", stats.backend, std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    deposit.save_asc(&dir.join("deposit.asc")).unwrap();
    let (_, map) = bevy_avalanche::terrain::asc::parse_asc(&std::fs::read_to_string(dir.join("deposit.asc")).unwrap()).unwrap();
    let depths = deposit.depths();
    assert_eq!(map.heights.len(), depths.len());
    assert!(map.heights.iter().zip(&depths).all(|(a, b)| (a - b).abs() <= 1e-5 * b.max(1.0)), "the saved grid holds the depths");
    let names: Vec<String> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    assert_eq!(names, ["deposit.asc"], "written whole, through a temporary file renamed over it");
    // Cleared on request, on the path and in the app.
    app.world_mut().write_message(ClearDeposit);
    for _ in 0..6 {
        app.update();
    }
    assert!(app.world().resource::<SnowDeposit>().is_empty(), "the deposit is cleared");
    assert_eq!(app.world().resource::<SnowDepth>().at(30.0, 30.0), 0.0);
}

#[test]
fn the_app_bakes_a_settled_slab_and_clears_it_on_the_cpu() {
    let mut app = App::new();
    app.add_plugins((MinimalPlugins, AssetPlugin::default(), bevy::transform::TransformPlugin, AvalanchePlugins));
    let (mut app, body) = baking_app(app, BackendChoice::Cpu, SnowBaking { rest_time: 0.5, ..default() }, SnowPreset::DRY_ICY.dem);
    assert!(bake_all(&mut app, 400), "the slab baked: {:?}", app.world().resource::<SimStats>());
    check_app(&mut app, body);
}

/// The highest vertex of the terrain's meshes (m).
fn terrain_top(app: &mut App) -> f32 {
    let mut chunks = app.world_mut().query::<&Mesh3d>();
    let handles: Vec<Handle<Mesh>> = chunks.iter(app.world()).map(|m| m.0.clone()).collect();
    let meshes = app.world().resource::<Assets<Mesh>>();
    handles
        .iter()
        .filter_map(|h| meshes.get(h))
        .filter_map(|m| m.attribute(Mesh::ATTRIBUTE_POSITION).and_then(|a| a.as_float3()).map(|p| p.iter().map(|v| v[1]).fold(f32::MIN, f32::max)))
        .fold(f32::MIN, f32::max)
}

#[test]
fn the_app_bakes_a_settled_slab_on_the_gpu_draws_it_as_terrain_and_clears_it() {
    let mut app = App::new();
    app.add_plugins((headless_plugins().disable::<bevy::log::LogPlugin>(), AvalanchePlugins));
    let (mut app, body) = baking_app(app, BackendChoice::Auto, SnowBaking { rest_time: 0.5, readback_interval: 2, ..default() }, SnowPreset::DRY_ICY.dem);
    app.insert_resource(SimReadback { enabled: true, interval: 1 });
    assert!(bake_all(&mut app, 400), "the slab baked: {:?}", app.world().resource::<SimStats>());
    assert_eq!(app.world().resource::<SimStats>().backend, SimBackend::Gpu);
    app.update();
    let top = terrain_top(&mut app);
    assert!((top - 2.0).abs() < 0.5, "the terrain mesh rises to {top} m over the 2 m deposit");
    check_app(&mut app, body);
    let top = terrain_top(&mut app);
    assert!(top.abs() < 1e-3, "the cleared terrain mesh is flat again (top {top} m)");
}

#[test]
fn invalid_baking_or_the_papers_law_bakes_nothing() {
    let cases = [
        (SnowBaking { rest_speed: f32::NAN, ..default() }, SnowPreset::DRY_ICY.dem),
        (SnowBaking { rest_time: 0.0, ..default() }, SnowPreset::DRY_ICY.dem),
        (SnowBaking { rest_time: f32::INFINITY, ..default() }, SnowPreset::DRY_ICY.dem),
        (SnowBaking { rest_time: 0.5, ..default() }, DemParams { model: ContactModel::Paper, ..SnowPreset::DRY_ICY.dem }),
    ];
    for (baking, dem) in cases {
        assert!(baking.validate().is_err() || dem.model == ContactModel::Paper);
        let mut app = App::new();
        app.add_plugins((MinimalPlugins, AssetPlugin::default(), bevy::transform::TransformPlugin, AvalanchePlugins));
        let (mut app, _) = baking_app(app, BackendChoice::Cpu, baking, dem);
        for _ in 0..150 {
            app.update();
        }
        let stats = app.world().resource::<SimStats>();
        assert!(stats.released > 0);
        assert_eq!((stats.baked, stats.live as u64), (0, stats.released), "{baking:?} with {:?}: nothing baked", dem.model);
        assert!(app.world().resource::<SnowDeposit>().is_empty());
    }
}

/// Removals are counted by the zone in each particle's tag and by cause, the same on both paths:
/// a block of zone 1 sliding off the terrain's edge, a block of zone 2 with one particle gone
/// non-finite that bakes, a block of zone 3 that bakes, and a particle of zone 5,000 (past the
/// zones counted one by one) sliding off the other edge, counted under place 0.
#[test]
fn removals_are_counted_by_zone_and_cause_on_both_paths() {
    use bevy_avalanche::sim::layout::{ZONE_COUNTED, ZoneRemovals};
    let planes = flat(32);
    let edge = planes.size().x;
    let a = granular();
    let mut rng = Rng(11);
    let mut sliding = block(Vec3::new(edge - 4.0, 0.5, 5.0), 3, 2, 3, &mut rng);
    sliding.iter_mut().for_each(|p| p.vel_inv_mass.x = 12.0);
    let mut broken = block(Vec3::new(8.0, 0.5, 16.0), 3, 2, 3, &mut rng);
    broken[4].vel_inv_mass.y = f32::NAN;
    let resting = block(Vec3::new(18.0, 0.5, 16.0), 3, 2, 3, &mut rng);
    let stray = [Particle::new(Vec3::new(1.5, 0.5, 26.0), Vec3::new(-12.0, 0.0, 0.0), 0.5, 157.0)];
    let groups: [(&[Particle], u32); 4] = [(&sliding, 1), (&broken, 2 | 9 << 16), (&resting, 3), (&stray, 5000)];
    let n: usize = groups.iter().map(|(ps, _)| ps.len()).sum();
    let u = baking_uniform(&a, &planes, n as u32);
    let run = |on_gpu: bool| {
        let mut sim = path(on_gpu, &planes, u, n as u32);
        for (ps, tag) in groups {
            assert_eq!(sim.add_tagged(ps, &vec![tag; ps.len()]), ps.len());
        }
        for _ in 0..12 {
            sim.step(150);
            sim.bake();
        }
        (sim.zone_removals().unwrap(), sim.counters().unwrap())
    };
    let ((gpu, gpu_counters), (cpu, cpu_counters)) = (run(true), run(false));
    assert_eq!(gpu.len(), ZONE_COUNTED as usize);
    assert_eq!(gpu_counters, cpu_counters, "the counters");
    assert!(gpu == cpu, "the zones' counts: GPU {:?} against CPU {:?}", &gpu[..4], &cpu[..4]);
    let count = |outside: usize, non_finite: usize, baked: usize| ZoneRemovals {
        removed_outside: outside as u32,
        removed_non_finite: non_finite as u32,
        baked: baked as u32,
    };
    assert_eq!(cpu[1], count(sliding.len(), 0, 0), "zone 1 slid off the terrain");
    assert_eq!(cpu[2], count(0, 1, broken.len() - 1), "zone 2 lost one to NaN and baked the rest");
    assert_eq!(cpu[3], count(0, 0, resting.len()), "zone 3 baked");
    assert_eq!(cpu[0], count(1, 0, 0), "zone 5,000 counts under place 0");
    assert!(cpu[4..].iter().all(|z| z.gone() == 0), "no other zone lost anything");
    let sum = cpu.iter().fold(ZoneRemovals::default(), |s, z| {
        count((s.removed_outside + z.removed_outside) as usize, (s.removed_non_finite + z.removed_non_finite) as usize, (s.baked + z.baked) as usize)
    });
    assert_eq!((sum.removed_outside, sum.removed_non_finite, sum.baked), (cpu_counters.removed_outside, cpu_counters.removed_non_finite, cpu_counters.baked));
}
