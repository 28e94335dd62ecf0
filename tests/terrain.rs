//! Heightmap readers, collision planes and the procedural mountain.

use bevy::math::{Vec2, Vec3};
use bevy_avalanche::terrain::asc::{parse_asc, write_asc};
use bevy_avalanche::terrain::png::parse_png;
use bevy_avalanche::terrain::{Heightmap, HeightmapError, PlaneCache, ProceduralMountain, TerrainPlanes};

const GRID: &str = "ncols 3\nnrows 2\nxllcorner 1000\nyllcorner 2000\ncellsize 10\nNODATA_value -9999\n1 2 3\n4 5 6\n";

#[test]
fn asc_corner_and_centre_origins() {
    let (h, map) = parse_asc(GRID).unwrap();
    assert_eq!((map.width, map.depth, map.cell_size), (3, 2, 10.0));
    assert_eq!(map.heights, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0], "row 0 is the north row");
    assert_eq!(h.lower_left_center.to_array(), [1005.0, 2005.0], "corner origin shifts half a cell");
    let centred = GRID.replace("xllcorner", "xllcenter").replace("yllcorner", "YLLCENTER");
    let (h, _) = parse_asc(&centred).unwrap();
    assert_eq!(h.lower_left_center.to_array(), [1000.0, 2000.0]);
}

#[test]
fn asc_crlf_and_nodata_and_counts() {
    let (_, a) = parse_asc(&GRID.replace('\n', "\r\n")).unwrap();
    assert_eq!(a.heights.len(), 6);
    let (_, hole) = parse_asc(&GRID.replace("5 6", "-9999 6")).unwrap();
    assert!(hole.is_hole(1, 1) && !hole.is_hole(0, 1), "NODATA is a hole");
    assert_eq!(hole.height_range(), (1.0, 6.0), "holes have no height");
    let planes = TerrainPlanes::from_heightmap(&hole, 1);
    assert!(!planes.contains(5.0, 15.0) && planes.plane_at(5.0, 15.0).is_none(), "the cells touching it are no terrain");
    let empty = GRID.replace("1 2 3\n4 5 6", "-9999 -9999 -9999\n-9999 -9999 -9999");
    assert!(parse_asc(&empty).unwrap_err().to_string().contains("no data"));
    let short = GRID.replace("4 5 6", "4 5");
    assert!(parse_asc(&short).unwrap_err().to_string().contains("5 values"));
    let long = GRID.replace("4 5 6", "4 5 6 7");
    assert!(parse_asc(&long).unwrap_err().to_string().contains("more than"));
    let unknown = GRID.replace("cellsize", "cellsise");
    assert!(parse_asc(&unknown).unwrap_err().to_string().contains("unknown header key `cellsise`"));
    let missing = GRID.replace("nrows 2\n", "");
    assert!(parse_asc(&missing).unwrap_err().to_string().contains("nrows"));
}

#[test]
fn asc_round_trip() {
    let (h, map) = parse_asc(GRID).unwrap();
    let text = write_asc(&h, &map.heights);
    let (h2, map2) = parse_asc(&text).unwrap();
    assert_eq!((h, map), (h2, map2));
}

#[test]
fn png_16_bit_heights() {
    let mut img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::new(4, 3);
    for (x, y, p) in img.enumerate_pixels_mut() {
        *p = image::Luma([(x * 20000 + y * 1000) as u16]);
    }
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png).unwrap();
    let map = parse_png(&bytes, 2.0, -10.0, 55.535).unwrap();
    assert_eq!((map.width, map.depth, map.cell_size), (4, 3, 2.0));
    let expected = -10.0 + 65.535 * (3.0 * 20000.0 + 2.0 * 1000.0) / 65535.0;
    assert!((map.sample(3, 2) - expected).abs() < 1e-4, "{} vs {expected}", map.sample(3, 2));
    assert!(matches!(parse_png(&bytes, 1.0, f32::NAN, 1.0), Err(HeightmapError::Png(_))));
}

#[test]
fn planes_reproduce_an_inclined_plane_exactly() {
    let angle = 30f32.to_radians();
    let map = Heightmap::inclined(16, 0.5, angle);
    let planes = TerrainPlanes::from_heightmap(&map, 1);
    let expected_n = Vec3::new(angle.sin(), angle.cos(), 0.0);
    for (ix, iz, tri) in (0..16).flat_map(|x| (0..16).flat_map(move |z| [(x, z, 0), (x, z, 1)])) {
        let p = planes.plane(ix, iz, tri);
        assert!(p.truncate().distance(expected_n) < 1e-5, "normal {p}");
    }
    for (x, z) in [(0.1, 0.1), (3.3, 7.9), (7.99, 0.01)] {
        let analytic = (8.0 - x) * angle.tan();
        assert!((planes.height_at(x, z).unwrap() - analytic).abs() < 1e-4);
    }
    assert!(planes.plane_at(-0.01, 1.0).is_none() && planes.plane_at(1.0, 8.0).is_none());
}

#[test]
fn planes_interpolate_each_triangle_of_a_bumpy_cell() {
    let map = Heightmap::new(2, 2, 2.0, Vec2::new(10.0, 20.0), vec![0.0, 2.0, 1.0, 5.0]).unwrap();
    let planes = TerrainPlanes::from_heightmap(&map, 1);
    // Triangle 0 (tx >= tz) spans corners 00, 10, 11; triangle 1 spans 00, 11, 01.
    let h = |tx: f32, tz: f32| planes.height_at(10.0 + 2.0 * tx, 20.0 + 2.0 * tz).unwrap();
    assert!((h(0.75, 0.25) - (0.0 + 2.0 * 0.75 + 3.0 * 0.25)).abs() < 1e-5);
    assert!((h(0.25, 0.75) - (0.0 + 4.0 * 0.25 + 1.0 * 0.75)).abs() < 1e-5);
    assert!((h(0.999, 0.999) - 5.0).abs() < 0.01);
}

#[test]
fn procedural_mountain_is_seeded_and_slopes_down() {
    let m = ProceduralMountain { cells: 64, ..Default::default() };
    let a = m.build();
    assert_eq!(a, m.build(), "same seed, same terrain");
    assert_ne!(a, ProceduralMountain { seed: 8, ..m }.build());
    let row_mean = |iz: u32| (0..a.width).map(|ix| a.sample(ix, iz)).sum::<f32>() / a.width as f32;
    assert!(row_mean(6) > row_mean(32) + 20.0 && row_mean(32) > row_mean(60), "falls along +z");
}

#[test]
fn terrain_mesh_matches_the_planes() {
    use bevy::mesh::{Indices, VertexAttributeValues};
    let map = ProceduralMountain { cells: 8, ..Default::default() }.build();
    let mesh = bevy_avalanche::terrain::mesh::terrain_mesh(&map);
    let Some(Indices::U32(idx)) = mesh.indices() else { panic!("u32 indices") };
    assert_eq!(idx.len(), 6 * 64);
    let Some(VertexAttributeValues::Float32x3(pos)) = mesh.attribute(bevy::mesh::Mesh::ATTRIBUTE_POSITION) else { panic!() };
    let planes = TerrainPlanes::from_heightmap(&map, 1);
    for tri in idx.chunks(3) {
        let [a, b, c] = [0, 1, 2].map(|k| Vec3::from_array(pos[tri[k] as usize]));
        let normal = (b - a).cross(c - a);
        assert!(normal.y > 0.0, "counter-clockwise seen from above");
        let centre = (a + b + c) / 3.0;
        let plane = planes.plane_at(centre.x, centre.z).unwrap();
        assert!(plane.truncate().distance(normal.normalize()) < 1e-4, "same triangle as the planes");
    }
}

#[test]
fn heightmap_files_load_through_the_asset_server() {
    use bevy::prelude::*;
    use bevy_avalanche::terrain::AvalancheTerrain;
    use bevy_avalanche::terrain::loader::HeightmapSettings;
    let dir = std::env::temp_dir().join(format!("bevy_avalanche_assets_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("grid.asc"), GRID).unwrap();
    let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(5, 4, |x, _| image::Luma([x as u16 * 16000]));
    img.save(dir.join("ramp.png")).unwrap();

    let mut app = App::new();
    app.add_plugins((
        MinimalPlugins,
        AssetPlugin { file_path: dir.to_string_lossy().into(), ..default() },
        ImagePlugin::default(),
        bevy_avalanche::AvalanchePlugins,
    ));
    let server = app.world().resource::<AssetServer>().clone();
    let asc: Handle<Heightmap> = server.load("grid.asc");
    let png: Handle<Heightmap> = server
        .load_builder()
        .with_settings(|s: &mut HeightmapSettings| {
            s.cell_size = 2.5;
            s.max_height = 64.0;
            s.vertical_scale = 0.5;
        })
        .load("ramp.png");
    let terrain = app.world_mut().spawn(AvalancheTerrain::new(asc.clone())).id();
    for _ in 0..500 {
        app.update();
        let maps = app.world().resource::<Assets<Heightmap>>();
        if maps.get(&asc).is_some() && maps.get(&png).is_some() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    let maps = app.world().resource::<Assets<Heightmap>>();
    assert_eq!(maps.get(&asc).expect(".asc loaded").heights, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    let ramp = maps.get(&png).expect("typed PNG loaded by the heightmap loader");
    assert_eq!((ramp.width, ramp.depth, ramp.cell_size), (5, 4, 2.5));
    assert!((ramp.sample(4, 0) - 0.5 * 64.0 * 64000.0 / 65535.0).abs() < 1e-3);
    app.update();
    let planes = app.world().resource::<TerrainPlanes>();
    assert_eq!((planes.cells.x, planes.cells.y, planes.cell_size), (2, 1, 10.0), "planes follow the terrain entity's map");
    // Swapping the entity's map rebuilds the planes.
    app.world_mut().entity_mut(terrain).insert(AvalancheTerrain::new(png));
    app.update();
    assert_eq!(app.world().resource::<TerrainPlanes>().cells.x, 4);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn large_terrains_build_and_upload() {
    use bevy_avalanche::sim::gpu::GpuSim;
    let map = ProceduralMountain { cells: 1024, ..Default::default() }.build();
    let planes = TerrainPlanes::from_heightmap(&map, 1);
    let all = (0..1024).flat_map(|x| (0..1024).flat_map(move |z| [(x, z, 0), (x, z, 1)]));
    assert!(all.map(|(x, z, t)| planes.plane(x, z, t)).all(|p| p.is_finite() && p.y > 0.0 && (p.truncate().length() - 1.0).abs() < 1e-5));
    let g = crate::common::gpu();
    let mut sim = GpuSim::new(&g.device, crate::common::grid(bevy::math::UVec3::splat(16)), 16).unwrap();
    sim.upload_terrain(&g.device, &planes).expect("a 1024 × 1024 terrain fits");
    assert!(sim.has_terrain());
}

#[test]
fn terrain_lod_chunks_cover_the_map_at_every_level() {
    use bevy::mesh::{Indices, VertexAttributeValues};
    use bevy_avalanche::terrain::TerrainLod;
    use bevy_avalanche::terrain::mesh::{chunk_levels, chunk_mesh};
    let map = ProceduralMountain { cells: 200, ..Default::default() }.build();
    let lod = TerrainLod::default();
    let levels = chunk_levels(&map, &lod);
    assert_eq!(levels.len(), 4 * 4 * 3, "a 200-cell map in 64-cell chunks, three levels each");
    for level in levels.iter().filter(|l| l.cells.0 == bevy::math::UVec2::ZERO) {
        let (lo, hi) = level.cells;
        let mesh = chunk_mesh(&map, lo.x, lo.y, hi.x, hi.y, level.step, 0.0);
        let Some(Indices::U32(idx)) = mesh.indices() else { panic!() };
        let per_side = (64 / level.step) as usize;
        assert_eq!(idx.len(), 6 * per_side * per_side, "step {}", level.step);
        let Some(VertexAttributeValues::Float32x3(pos)) = mesh.attribute(bevy::mesh::Mesh::ATTRIBUTE_POSITION) else { panic!() };
        for p in pos {
            let (ix, iz) = (p[0] as u32, p[2] as u32);
            assert_eq!(p[1], map.sample(ix, iz), "vertices sit on height samples");
        }
        let (start, end) = level.range.unwrap();
        assert!(start < end);
    }
    // Bands tile the distance axis: each level starts where the finer one ends.
    let bands: Vec<(f32, f32)> = levels[..3].iter().map(|l| l.range.unwrap()).collect();
    assert_eq!(bands, vec![(0.0, 140.0), (140.0, 320.0), (320.0, f32::INFINITY)]);
    // A skirt adds a strip below the border, facing outwards.
    let skirted = chunk_mesh(&map, 0, 0, 64, 64, 2, 4.0);
    let Some(Indices::U32(idx)) = skirted.indices() else { panic!() };
    assert_eq!(idx.len(), 6 * 32 * 32 + 6 * 4 * 32);
}

/// A device with wgpu's default limits (the storage buffers per stage raised to what the step
/// kernel binds, which the adapter must allow in any case).
fn default_limits_device() -> (wgpu::Device, wgpu::Queue) {
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    let adapter = bevy::tasks::block_on(instance.request_adapter(&Default::default())).expect("an adapter");
    let limits = wgpu::Limits { max_storage_buffers_per_shader_stage: bevy_avalanche::sim::gpu::STEP_STORAGE_BUFFERS, ..wgpu::Limits::default() };
    bevy::tasks::block_on(adapter.request_device(&wgpu::DeviceDescriptor { required_limits: limits, ..Default::default() })).expect("a device")
}

#[test]
fn a_4096_square_dem_with_a_million_particles_runs_within_default_limits() {
    use bevy_avalanche::params::ActiveParams;
    use bevy_avalanche::sim::build_uniform;
    use bevy_avalanche::sim::gpu::GpuSim;
    use bevy_avalanche::sim::grid::SimGrid;
    use bevy_avalanche::sim::spawn::{ReleaseZone, release_particles};
    let map = ProceduralMountain { cells: 4095, cell_size: 5.0, height: 1500.0, seed: 3 }.build();
    assert_eq!((map.width, map.depth), (4096, 4096));
    let planes = TerrainPlanes::from_heightmap(&map, 1);
    let zone = ReleaseZone::rect(bevy::math::Vec2::new(10_000.0, 10_000.0), bevy::math::Vec2::splat(250.0), 4.0);
    let particles = release_particles(&zone, &planes, 0.5, u64::MAX).unwrap();
    let n = particles.len() as u32;
    assert!(n >= 1_000_000, "{n} particles");
    let (lo, hi) = planes.height_range;
    let extent = planes.size();
    let grid = SimGrid::for_particles(Vec3::new(extent.x, hi - lo + 16.0, extent.y), 1.0, n as u64);
    assert!(grid.num_cells() as u64 <= (4 * n as u64).next_power_of_two(), "the table follows the particles: {} cells", grid.num_cells());
    let (device, queue) = default_limits_device();
    let mut sim = GpuSim::new(&device, grid, n).expect("fits the default limits");
    sim.upload_terrain(&device, &planes).expect("the heights fit one default binding");
    sim.write_particles(&queue, 0, &particles);
    let a = ActiveParams::try_new(Default::default(), Default::default(), Default::default(), particles[0].mass()).unwrap();
    sim.write_uniform(&device, &queue, &build_uniform(&a, &grid, &planes, n), n).expect("the granular history fits one default binding");
    let mut encoder = device.create_command_encoder(&Default::default());
    sim.encode_substeps(&mut encoder, 2);
    queue.submit([encoder.finish()]);
    let out: Vec<bevy_avalanche::sim::layout::Particle> =
        bytemuck::pod_collect_to_vec(&bevy_avalanche::compute::read_buffer_blocking(&device, &queue, &sim.particles, n as u64 * 32).unwrap());
    let live = out.iter().filter(|p| p.is_alive()).count();
    assert_eq!(live, n as usize, "every particle still on the terrain");
    assert!(out.iter().all(|p| p.position().is_finite() && p.velocity().is_finite()));
    let moved = out.iter().filter(|p| p.velocity().length() > 0.0).count();
    assert!(moved > live / 2, "they move under gravity: {moved}");
}

/// Two million particles fit wgpu's default limits (128 MiB a binding, what a 4 GB GPU gives) with
/// either law: 64 MB of particles, 8 MB a sort buffer, a 32 MB cell table; the granular law's
/// history (128 B a slot) in two pages of half the slots, so 2²¹ slots fill each page's binding
/// exactly and one more is refused with an error naming the history.
#[test]
fn two_million_particles_fit_the_default_limits_with_either_law() {
    use bevy_avalanche::params::{ActiveParams, ContactModel, DemParams};
    use bevy_avalanche::sim::build_uniform;
    use bevy_avalanche::sim::gpu::{GpuSim, GpuSimError, state_bytes};
    use bevy_avalanche::sim::grid::SimGrid;
    let n = 1 << 21;
    let planes = crate::common::flat(64);
    let grid = SimGrid::for_particles(Vec3::new(2048.0, 64.0, 2048.0), 1.0, n as u64);
    let (device, queue) = default_limits_device();
    let max = device.limits().max_storage_buffer_binding_size;
    assert_eq!(max, 128 << 20);
    assert_eq!(GpuSim::max_capacity(&device.limits(), &grid, true), n, "a page binds half the slots' history");
    let mut sim = GpuSim::new(&device, grid, n).expect("fits the default limits");
    // The reported state (the benchmark's bytes per particle) is what was allocated, to the
    // 16-byte rounding of each of its eight buffers.
    let (reported, allocated) = (state_bytes(&grid, n), sim.allocated_state_bytes());
    assert!(allocated >= reported && allocated - reported < 8 * 16, "reported {reported} B, allocated {allocated} B");
    assert!(reported < 4 * max, "{reported} bytes of state");
    let params = |model| ActiveParams::try_new(DemParams { model, ..Default::default() }, Default::default(), Default::default(), 157.0).unwrap();
    let (paper, granular) = (params(ContactModel::Paper), params(ContactModel::Granular));
    sim.write_uniform(&device, &queue, &build_uniform(&paper, &grid, &planes, n), n).expect("the paper's law needs no history");
    sim.write_uniform(&device, &queue, &build_uniform(&granular, &grid, &planes, n), n).expect("the history fits");
    let mut past = GpuSim::new(&device, grid, n + 1).expect("fits the paper's law");
    let err = past.write_uniform(&device, &queue, &build_uniform(&granular, &grid, &planes, n), n).unwrap_err();
    assert_eq!(err, GpuSimError::BufferTooLarge { what: "a page of the granular history", bytes: (n as u64 / 2 + 1) * 128, max });
    assert!(err.to_string().contains("granular history"), "{err}");
}

/// A task's table of planes gives each triangle's plane as computed from the heights, bit for
/// bit, holes included, whichever triangles came before: rows of cells that fill the table and
/// wrap around it, jumps that evict an entry, and positions off the terrain.
#[test]
fn a_plane_cache_gives_the_planes_of_the_heights() {
    // 300 × 40 cells, so a row has more triangles than the table's 256 entries; one hole.
    let (w, d) = (301, 41);
    let mut heights: Vec<f32> = (0..w * d).map(|i| ((i % w) as f32 * 0.37).sin() * 3.0 + (i / w) as f32 * 0.25).collect();
    heights[(20 * w + 150) as usize] = f32::NAN;
    let planes = TerrainPlanes::from_heightmap(&Heightmap::new(w, d, 0.5, Vec2::new(-10.0, 4.0), heights).unwrap(), 1);
    let mut cache = PlaneCache::new(&planes);
    let bits = |p: Option<bevy::math::Vec4>| p.map(|p| p.to_array().map(f32::to_bits));
    let (mut lookups, mut holes) = (0, 0);
    for pass in 0..3 {
        for z in 0..90 {
            for x in 0..330 {
                // Row by row, then in a scrambled order; each past the terrain's edges.
                let (x, z) = if pass < 2 { (x, z) } else { ((x * 97 + z * 31) % 330, (z * 53 + x) % 90) };
                let (px, pz) = (-12.0 + x as f32 * 0.51, 2.0 + z as f32 * 0.26);
                let Some(t) = planes.triangle_at(px, pz) else { continue };
                let (cached, computed) = (cache.triangle_plane(&planes, t), planes.triangle_plane(t));
                assert_eq!(bits(cached), bits(computed), "triangle {t:?} in pass {pass}");
                lookups += 1;
                holes += computed.is_none() as u32;
            }
        }
    }
    assert!(lookups > 50_000 && holes > 0, "{lookups} lookups, {holes} over the hole");
}

#[test]
fn a_release_sized_by_count_lays_about_that_many() {
    use avalanche_examples::demo_release;
    use avalanche_examples::release::{config_for_release, released, zone_for_particles};
    use bevy_avalanche::sim::SimConfig;
    use bevy_avalanche::sim::spawn::{ReleaseShape, ReleaseZone, release_particles};
    let mountain = ProceduralMountain::default();
    let planes = TerrainPlanes::from_heightmap(&mountain.build(), 0);
    let slab = demo_release(&mountain, Vec2::new(30.0, 12.0), 3.0);
    let base = released(&slab, &planes);
    assert!(base > 4_000, "the avalanche scene's slab lays {base}");
    // A zone that already lays the count is left as it is.
    assert_eq!(zone_for_particles(&slab, base, 3.0, &planes), slab);
    let half = |z: &ReleaseZone| match z.shape {
        ReleaseShape::Rect { half_size, .. } => half_size,
        _ => unreachable!("a rectangle stays one"),
    };
    for (n, growth) in [(4 * base, 2.0), (131_072, 3.0), (524_288, 3.0)] {
        let zone = zone_for_particles(&slab, n, 3.0, &planes);
        // Counted by the spawner itself, at the grid's radius: what the scene releases.
        let laid = release_particles(&zone, &planes, 0.5, u64::MAX).expect("the zone releases").len() as u64;
        assert!(laid.abs_diff(n) * 50 <= n, "{laid} particles laid for {n}");
        assert_eq!(released(&zone, &planes), laid, "the count without laying them");
        assert!((half(&zone) - half(&slab) * growth).abs().max_element() < 1e-3, "{n}: grown to {}", half(&zone));
        // Room for the slab, and a grid at least as tall as it in cells of 2r.
        let config = config_for_release(SimConfig::default(), &zone, n as u32);
        assert!(u64::from(config.capacity) >= laid && config.grid_dims.y as f32 * 2.0 * zone.radius >= zone.depth, "{n}: {config:?}");
        if growth < 3.0 {
            assert!((zone.depth - slab.depth).abs() < 0.1 * slab.depth, "{n}: the wider slab keeps about its depth, {}", zone.depth);
        } else {
            assert!(zone.depth > slab.depth, "{n}: past the growth the slab deepens, {}", zone.depth);
        }
    }
    // On flat ground the count moves in whole layers: the nearest is within half a layer.
    let flat = crate::common::flat(64);
    let pad = ReleaseZone::rect(Vec2::splat(32.0), Vec2::new(10.0, 5.0), 1.0);
    let layer = released(&pad, &flat);
    let zone = zone_for_particles(&pad, 7 * layer + layer / 3, 1.0, &flat);
    assert_eq!(half(&zone), half(&pad), "a growth of 1 keeps the outline");
    assert_eq!(released(&zone, &flat), 7 * layer);
}
