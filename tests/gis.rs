//! The runner's GIS inputs and outputs: GeoTIFF and shapefile round trips, the georeference
//! carried to every output, rasters right at any cell size, the thalweg runout, the AvaFrame
//! folder, and bad input.

use std::path::Path;

use avalanche_run::gis::crs::{GeoKeys, key};
use avalanche_run::gis::raster::{Formats, write_raster};
use avalanche_run::gis::{Crs, Georef, read_dem};
use avalanche_run::scenario::file::{ReleaseSpec, RunoutMeasure, TerrainSpec};
use avalanche_run::scenario::rasters::RasterGrid;
use avalanche_run::scenario::thalweg::{Thalweg, alpha_beta, measure};
use avalanche_run::scenario::{LoadedScenario, Scenario, run, write_outputs};

use crate::common::{cpu_run, scratch};
use bevy::math::{DVec2, Vec2, Vec3};
use bevy_avalanche::sim::layout::Particle;
use bevy_avalanche::terrain::asc::{AscHeader, write_asc};
use shapefile::dbase::{FieldValue, Record, TableWriterBuilder};
use shapefile::{Point, Polygon, PolygonRing, Polyline};

/// AvaFrame's test CRS, as its `.prj` files give it.
const WKT: &str = r#"PROJCS["MGI_Austria_Lambert",GEOGCS["GCS_MGI",DATUM["D_MGI",SPHEROID["Bessel_1841",6377397.155,299.1528128]],PRIMEM["Greenwich",0],UNIT["Degree",0.017453292519943295]],PROJECTION["Lambert_Conformal_Conic"],PARAMETER["standard_parallel_1",49],PARAMETER["standard_parallel_2",46],PARAMETER["latitude_of_origin",47.5],PARAMETER["central_meridian",13.33333333333333],PARAMETER["false_easting",400000],PARAMETER["false_northing",400000],UNIT["Meter",1]]"#;
const UTM32: &str = r#"PROJCS["WGS_1984_UTM_Zone_32N",GEOGCS["GCS_WGS_1984",DATUM["D_WGS_1984",SPHEROID["WGS_1984",6378137.0,298.257223563]],PRIMEM["Greenwich",0.0],UNIT["Degree",0.0174532925199433]],PROJECTION["Transverse_Mercator"],PARAMETER["False_Easting",500000.0],PARAMETER["False_Northing",0.0],PARAMETER["Central_Meridian",9.0],PARAMETER["Scale_Factor",0.9996],PARAMETER["Latitude_Of_Origin",0.0],UNIT["Meter",1.0]]"#;

/// A 25° incline falling to the east for 60 m then flat for 40 m, 30 m wide, 1 m cells, its
/// south-west sample at (`E0`, `N0`).
const E0: f64 = 400_000.0;
const N0: f64 = 300_000.0;
fn incline_dem(dir: &Path, prj: Option<&str>) -> (AscHeader, Vec<f32>) {
    let (w, d) = (101u32, 31u32);
    let header = AscHeader { ncols: w, nrows: d, lower_left_center: DVec2::new(E0, N0), cellsize: 1.0, nodata: Some(-9999.0) };
    let heights: Vec<f32> = (0..w * d).map(|i| 1200.0 + (60.0 - (i % w) as f32).max(0.0) * 25f32.to_radians().tan()).collect();
    std::fs::write(dir.join("dem.asc"), write_asc(&header, &heights)).unwrap();
    if let Some(wkt) = prj {
        std::fs::write(dir.join("dem.prj"), wkt).unwrap();
    }
    (header, heights)
}

/// A rectangle in map coordinates (min, max) and its `thickness` attribute (or none).
type Rect = ((f64, f64), (f64, f64), Option<f64>);

/// A polygon shapefile of rectangles, and a `.prj` when given.
fn release_shapefile(path: &Path, rects: &[Rect], prj: Option<&str>) {
    let table = TableWriterBuilder::new().add_numeric_field("thickness".try_into().unwrap(), 10, 3).add_character_field("name".try_into().unwrap(), 10);
    let mut w = shapefile::Writer::from_path(path, table).unwrap();
    for (k, &((x0, y0), (x1, y1), th)) in rects.iter().enumerate() {
        let ring = PolygonRing::Outer(vec![Point::new(x0, y0), Point::new(x0, y1), Point::new(x1, y1), Point::new(x1, y0), Point::new(x0, y0)]);
        let mut record = Record::default();
        record.insert("thickness".into(), FieldValue::Numeric(th));
        record.insert("name".into(), FieldValue::Character(Some(format!("rel{k}"))));
        w.write_shape_and_record(&Polygon::new(ring), &record).unwrap();
    }
    drop(w);
    if let Some(wkt) = prj {
        std::fs::write(path.with_extension("prj"), wkt).unwrap();
    }
}

fn line_shapefile(path: &Path, points: &[(f64, f64)]) {
    let table = TableWriterBuilder::new().add_character_field("name".try_into().unwrap(), 10);
    let mut w = shapefile::Writer::from_path(path, table).unwrap();
    let mut record = Record::default();
    record.insert("name".into(), FieldValue::Character(Some("path".into())));
    w.write_shape_and_record(&Polyline::new(points.iter().map(|&(x, y)| Point::new(x, y)).collect()), &record).unwrap();
    drop(w);
}

/// The incline with releases from `rel.shp`, Coulomb μ 0.4, a short run.
fn shapefile_scenario(dir: &Path) -> Scenario {
    let text = format!(
        r#"(
            terrain: Asc(path: "dem.asc"),
            releases: [(shapefile: "rel.shp")],
            particle_radius: 0.5,
            friction: Coulomb(mu: 0.4),
            cohesion: false,
            duration: 12.0,
            runout: (path: [({}, {}), ({}, {})]),
        )"#,
        E0 + 2.0,
        N0 + 15.0,
        E0 + 99.0,
        N0 + 15.0
    );
    Scenario::parse(&text, &dir.join("scenario.ron")).unwrap()
}

#[test]
fn geotiff_round_trips_values_and_georeference() {
    let dir = scratch("gis_tiff");
    let header = AscHeader { ncols: 7, nrows: 5, lower_left_center: DVec2::new(E0 + 0.5, N0 - 2.5), cellsize: 2.5, nodata: Some(-9999.0) };
    let values: Vec<f32> = (0..35).map(|i| if i == 17 { f32::NAN } else { 1000.0 + i as f32 * 0.25 }).collect();
    // A registered CRS as GeoKeys (EPSG:31287), and one known only by its WKT.
    let epsg =
        GeoKeys { directory: vec![1, 1, 0, 3, key::MODEL_TYPE, 0, 1, 1, key::RASTER_TYPE, 0, 1, 1, key::PROJECTED_TYPE, 0, 1, 31287], ..Default::default() };
    for crs in [Crs { wkt: None, geokeys: Some(epsg.clone()) }, Crs::from_wkt(WKT)] {
        let georef = Georef { header, crs: crs.clone() };
        let files = write_raster(&dir, "grid", &georef, &values, Formats { asc: true, geotiff: true }).unwrap();
        let (back, map) = read_dem(&dir.join("grid.tif")).unwrap();
        assert_eq!(back.header, header, "the GeoTIFF's grid is the one written");
        assert_eq!(map.heights.len(), 35);
        for (a, b) in map.heights.iter().zip(&values) {
            assert!(a == b || (a.is_nan() && b.is_nan()), "{a} vs {b}: values and NODATA survive");
        }
        match &crs.geokeys {
            Some(keys) => assert_eq!((back.crs.geokeys.as_ref(), back.crs.epsg()), (Some(keys), Some(31287)), "GeoKeys copied verbatim"),
            None => assert_eq!(back.crs.wkt.as_deref(), Some(WKT), "the WKT travels as an ESRI PE citation"),
        }
        // The .asc beside it: the same grid, and a .prj only when the WKT is known.
        let (asc, _) = read_dem(&dir.join("grid.asc")).unwrap();
        assert_eq!(asc.header, header);
        assert_eq!(files.iter().any(|f| f.extension().unwrap() == "prj"), crs.wkt.is_some());
        let _ = std::fs::remove_file(dir.join("grid.prj"));
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_geotiff_dem_runs_like_the_same_asc() {
    let dir = scratch("gis_tiffdem");
    let (header, heights) = incline_dem(&dir, Some(WKT));
    let georef = Georef { header, crs: Crs::from_wkt(WKT) };
    write_raster(&dir, "dem_tif", &georef, &heights, Formats { asc: false, geotiff: true }).unwrap();
    release_shapefile(&dir.join("rel.shp"), &[((E0 + 5.0, N0 + 10.0), (E0 + 11.0, N0 + 20.0), Some(1.0))], Some(WKT));
    let asc = LoadedScenario::from_scenario(shapefile_scenario(&dir), &dir.join("scenario.ron")).unwrap();
    let mut s = shapefile_scenario(&dir);
    s.terrain = Some(TerrainSpec::GeoTiff { path: "dem_tif.tif".into() });
    let tif = LoadedScenario::from_scenario(s, &dir.join("scenario.ron")).unwrap();
    assert_eq!((tif.georef.header, &tif.georef.crs.wkt), (asc.georef.header, &asc.georef.crs.wkt), "grid and CRS");
    assert_eq!(tif.map.heights, asc.map.heights);
    assert_eq!(tif.particles, asc.particles);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn shapefile_features_release_their_own_thickness() {
    let dir = scratch("gis_shp");
    incline_dem(&dir, Some(WKT));
    // Two rectangles on the 25° slope, 1 m and 2 m thick (slope-normal).
    let rects = [((E0 + 5.0, N0 + 4.0), (E0 + 11.0, N0 + 12.0), Some(1.0)), ((E0 + 20.0, N0 + 16.0), (E0 + 28.0, N0 + 26.0), Some(2.0))];
    release_shapefile(&dir.join("rel.shp"), &rects, Some(WKT));
    let l = LoadedScenario::from_scenario(shapefile_scenario(&dir), &dir.join("scenario.ron")).unwrap();
    let density = l.scenario.releases[0].density as f64;
    let cos = 25f64.to_radians().cos();
    // ρ · thickness · (horizontal area / cos θ), the inclined area.
    let expected: f64 = rects.iter().map(|&((x0, y0), (x1, y1), th)| density * th.unwrap() * (x1 - x0) * (y1 - y0) / cos).sum();
    let mass: f64 = l.particles.iter().map(|p| p.mass() as f64).sum();
    assert!((mass / expected - 1.0).abs() < 1e-4, "released {mass} kg, ρ·V = {expected} kg");
    // The second rectangle, world x 20..28 (easting − west), holds twice the first's depth.
    let in_second = l.particles.iter().filter(|p| p.position().x > 15.0).map(|p| p.mass() as f64).sum::<f64>();
    assert!((in_second / (mass - in_second) - 2.0 * 80.0 / 48.0).abs() < 1e-3);

    // Vertical thickness: ρ · h · horizontal area.
    let mut s = shapefile_scenario(&dir);
    s.releases[0].vertical = true;
    let v = LoadedScenario::from_scenario(s, &dir.join("scenario.ron")).unwrap();
    let vertical: f64 = v.particles.iter().map(|p| p.mass() as f64).sum();
    assert!((vertical / (expected * cos) - 1.0).abs() < 1e-4, "vertical: {vertical} kg");
    // `depth` replaces the attribute.
    let mut s = shapefile_scenario(&dir);
    s.releases[0].depth = Some(1.0);
    let d = LoadedScenario::from_scenario(s, &dir.join("scenario.ron")).unwrap();
    let one: f64 = d.particles.iter().map(|p| p.mass() as f64).sum();
    assert!((one / (density * (48.0 + 80.0) / cos) - 1.0).abs() < 1e-4);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn bad_gis_inputs_are_refused_naming_file_and_field() {
    let dir = scratch("gis_bad");
    incline_dem(&dir, Some(WKT));
    let load = |s: Scenario| LoadedScenario::from_scenario(s, &dir.join("scenario.ron")).map(|_| ()).unwrap_err().to_string();
    // A feature without its thickness.
    release_shapefile(&dir.join("rel.shp"), &[((E0 + 5.0, N0 + 4.0), (E0 + 11.0, N0 + 12.0), None)], Some(WKT));
    let e = load(shapefile_scenario(&dir));
    assert!(e.contains("scenario.ron") && e.contains("releases[0].shapefile feature 0") && e.contains("`thickness` is empty"), "{e}");
    let mut s = shapefile_scenario(&dir);
    s.releases[0].thickness_attribute = Some("relTh".into());
    let e = load(s);
    assert!(e.contains("no `relTh` attribute") && e.contains("(it has: name, thickness)"), "{e}");
    // A shapefile of lines where polygons are needed.
    line_shapefile(&dir.join("line.shp"), &[(E0 + 2.0, N0 + 2.0), (E0 + 9.0, N0 + 9.0)]);
    let mut s = shapefile_scenario(&dir);
    s.releases[0].shapefile = Some("line.shp".into());
    let e = load(s);
    assert!(e.contains("line.shp") && e.contains("polygons are needed"), "{e}");
    // A polygon shapefile with no features.
    release_shapefile(&dir.join("empty.shp"), &[], Some(WKT));
    let mut s = shapefile_scenario(&dir);
    s.releases[0].shapefile = Some("empty.shp".into());
    let e = load(s);
    assert!(e.contains("empty.shp") && e.contains("no polygon features"), "{e}");
    // A shapefile in another CRS is refused, not reprojected.
    release_shapefile(&dir.join("rel.shp"), &[((E0 + 5.0, N0 + 4.0), (E0 + 11.0, N0 + 12.0), Some(1.0))], Some(UTM32));
    let e = load(shapefile_scenario(&dir));
    assert!(e.contains("releases[0].shapefile") && e.contains("WGS_1984_UTM_Zone_32N") && e.contains("MGI_Austria_Lambert"), "{e}");
    // A release feature off the DEM; a path that leaves it.
    release_shapefile(&dir.join("rel.shp"), &[((E0 - 50.0, N0 + 4.0), (E0 + 11.0, N0 + 12.0), Some(1.0))], Some(WKT));
    let e = load(shapefile_scenario(&dir));
    assert!(e.contains("feature 0") && e.contains("outside the terrain"), "{e}");
    release_shapefile(&dir.join("rel.shp"), &[((E0 + 5.0, N0 + 4.0), (E0 + 11.0, N0 + 12.0), Some(1.0))], Some(WKT));
    let mut s = shapefile_scenario(&dir);
    s.runout.path.push((E0 + 300.0, N0 + 15.0));
    let e = load(s);
    assert!(e.contains("runout.path") && e.contains("outside the terrain"), "{e}");
    // Resistance needs a depth-averaged law.
    let mut s = shapefile_scenario(&dir);
    s.resistance = vec![avalanche_run::scenario::file::ResistanceSpec { shapefile: "rel.shp".into(), coefficient: None }];
    let e = load(s);
    assert!(e.contains("resistance") && e.contains("Voellmy or SamosAt"), "{e}");
    // A missing file; a DEM that is not one.
    let mut s = shapefile_scenario(&dir);
    s.releases[0].shapefile = Some("nothing.shp".into());
    assert!(load(s).contains("releases[0].shapefile"));
    std::fs::write(dir.join("junk.tif"), b"not a tiff").unwrap();
    let mut s = shapefile_scenario(&dir);
    s.terrain = Some(TerrainSpec::GeoTiff { path: "junk.tif".into() });
    let e = load(s);
    assert!(e.contains("junk.tif") && e.contains("terrain"), "{e}");
    let _ = std::fs::remove_dir_all(dir);
}

/// A slab of slope-normal depth D laid on a 25° incline maps back to D in the thickness raster
/// for cells half, one and four particle diameters wide.
#[test]
fn a_slab_maps_back_to_its_thickness_at_any_cell_size() {
    use bevy_avalanche::sim::spawn::{ReleaseZone, release_particles};
    use bevy_avalanche::terrain::TerrainPlanes;
    let (radius, depth) = (0.5f32, 2.0f32);
    for cell in [0.5f32, 1.0, 4.0] {
        let map = avalanche_run::scenario::load::incline_heightmap(25.0, 80.0, 25.0, 0.0, 40.0, cell).unwrap();
        let planes = TerrainPlanes::from_heightmap(&map, 1);
        let zone = ReleaseZone { radius, ..ReleaseZone::rect(Vec2::new(40.0, 20.0), Vec2::new(24.0, 12.0), depth) };
        let particles = release_particles(&zone, &planes, radius, u64::MAX).unwrap();
        let grid = RasterGrid::new(&map, &planes);
        let thickness = grid.thickness(particles.iter(), zone.density);
        // Cells well inside the slab (a footprint and a cell from its edges).
        let inner: Vec<f32> = (0..grid.len())
            .filter(|&i| {
                let p = Vec2::new((i as u32 % grid.width) as f32, (i as u32 / grid.width) as f32) * cell;
                (p - Vec2::new(40.0, 20.0)).abs().cmplt(Vec2::new(24.0, 12.0) - cell - 1.0).all()
            })
            .map(|i| thickness[i])
            .collect();
        assert!(inner.len() >= 4, "{cell} m: {} inner cells", inner.len());
        let (lo, hi) = inner.iter().fold((f32::MAX, f32::MIN), |(lo, hi), &t| (lo.min(t), hi.max(t)));
        assert!((lo / depth - 1.0).abs() < 0.02 && (hi / depth - 1.0).abs() < 0.02, "cells of {cell} m: thickness {lo}..{hi} m for a {depth} m slab");
        // And the raster's volume is the slab's.
        let volume: f32 = thickness.iter().zip(&grid.cos_slope).map(|(t, c)| t / c * cell * cell).sum();
        let released: f32 = particles.iter().map(|p| p.mass() / zone.density).sum();
        assert!((volume / released - 1.0).abs() < 1e-3, "{cell} m: raster volume {volume} m³ of {released} m³");
    }
}

#[test]
fn peak_pressure_is_rho_v_squared_of_the_flow() {
    let map = avalanche_run::scenario::load::incline_heightmap(0.0, 20.0, 0.0, 0.0, 20.0, 1.0).unwrap();
    let planes = bevy_avalanche::terrain::TerrainPlanes::from_heightmap(&map, 1);
    let grid = RasterGrid::new(&map, &planes);
    // One particle at 12 m/s over (10, 10), alone in its cells.
    let p = Particle::new(Vec3::new(10.0, 0.5, 10.0), Vec3::new(12.0, 0.0, 5.0), 0.5, 60.0);
    let speed = grid.speed(std::iter::once(&p));
    let i = (10 * grid.width + 10) as usize;
    assert!((speed[i] - 13.0).abs() < 1e-4, "{}", speed[i]);
    let kpa = avalanche_run::scenario::rasters::pressure_kpa(200.0, speed[i]);
    assert!((kpa - 200.0 * 169.0 / 1000.0).abs() < 1e-3, "{kpa} kPa");
    // Two particles in one cell moving opposite ways: the depth-averaged flow there is still.
    let q = Particle::new(Vec3::new(10.0, 1.5, 10.0), Vec3::new(-12.0, 0.0, -5.0), 0.5, 60.0);
    assert!(grid.speed([p, q].iter())[i] < 1e-4);
}

/// A synthetic pressure field on an incline (25° for 60 m, then flat): the runout is where the
/// threshold says, α the angle between the first and last cross-sections above it, and the α–β
/// model's β the slope down to its end.
#[test]
fn the_thalweg_runout_lies_where_the_threshold_says() {
    let map = avalanche_run::scenario::load::incline_heightmap(25.0, 60.0, 0.0, 60.0, 30.0, 1.0).unwrap();
    let planes = bevy_avalanche::terrain::TerrainPlanes::from_heightmap(&map, 1);
    let grid = RasterGrid::new(&map, &planes);
    let path = Thalweg::new(vec![Vec2::new(0.0, 15.0), Vec2::new(50.0, 15.0), Vec2::new(119.0, 15.0)]);
    // 5 kPa from x = 10 to x = 90 within 6 m of the path, 0.5 kPa on to x = 100.
    let values: Vec<f32> = (0..grid.len())
        .map(|i| {
            let (x, z) = ((i as u32 % grid.width) as f32, (i as u32 / grid.width) as f32);
            if (z - 15.0).abs() > 6.0 {
                0.0
            } else if (10.0..=90.0).contains(&x) {
                5.0
            } else if x > 90.0 && x <= 100.0 {
                0.5
            } else {
                0.0
            }
        })
        .collect();
    let r = measure(&path, &grid, &values, &planes, RunoutMeasure::Pressure, 1.0, None).unwrap();
    assert!((r.release_s_m - 10.0).abs() <= 1.0 && (r.runout_s_m - 90.0).abs() <= 1.0, "release {} m, runout {} m", r.release_s_m, r.runout_s_m);
    let drop = (60.0 - r.release_s_m) * 25f32.to_radians().tan();
    assert!((r.drop_m - drop).abs() < 0.05, "drop {} m, expected {drop}", r.drop_m);
    let alpha = drop.atan2(r.runout_s_m - r.release_s_m).to_degrees();
    assert!((r.travel_angle_deg - alpha).abs() < 0.05 && !r.reaches_path_end);
    // At 0.3 kPa the runout moves to the weaker tongue's end; cells off the band do not count.
    let low = measure(&path, &grid, &values, &planes, RunoutMeasure::Pressure, 0.3, None).unwrap();
    assert!((low.runout_s_m - 100.0).abs() <= 1.0, "{}", low.runout_s_m);
    assert!(measure(&path, &grid, &values, &planes, RunoutMeasure::Pressure, 6.0, None).is_none());
    // α–β: β from the top to where the slope falls below 10° (the foot at 60 m, within the
    // 20 m the slope is taken over), α = 0.96β − 1.4°.
    let ab = r.alpha_beta.unwrap();
    assert!((ab.beta_point_s_m - 60.0).abs() <= 10.0, "β point at {} m", ab.beta_point_s_m);
    let beta = (60.0 * 25f32.to_radians().tan()).atan2(ab.beta_point_s_m).to_degrees();
    assert!((ab.beta_deg - beta).abs() < 0.05 && (ab.alpha_deg - (0.96 * beta - 1.4)).abs() < 1e-3);
    // Its energy line from the top meets the flat where 60 tan 25° = s tan α.
    let s = 60.0 * 25f32.to_radians().tan() / ab.alpha_deg.to_radians().tan();
    assert!((ab.runout_s_m.unwrap() - s).abs() <= 1.0, "{:?} vs {s}", ab.runout_s_m);
    // A profile that never steepens has no β point.
    assert!(alpha_beta(&[(0.0, 1.0), (10.0, 0.9), (20.0, 0.8)], 10.0).is_none());
}

/// The bundled AvaFrame-style folder runs as it stands: the DEM from `Inputs/`, the release
/// from `REL/` (its `thickness`), the runout along `LINES/path_aimec.shp`; the outputs carry the
/// DEM's georeference and a report.
#[test]
fn an_avaframe_folder_runs_as_it_stands() {
    let file = Path::new("assets/scenarios/avaframe_sample.ron");
    let mut s = Scenario::read(file).unwrap();
    s.outputs.time_steps = vec![0.0, 10.0];
    let l = LoadedScenario::from_scenario(s, file).unwrap();
    assert_eq!(l.georef.crs.name(), "MGI_Austria_Lambert");
    assert!(l.path.is_some(), "the AIMEC path is found");
    let density = avalanche_run::scenario::avaframe::AVAFRAME_DENSITY as f64;
    let mass: f64 = l.particles.iter().map(|p| p.mass() as f64).sum();
    let expected = density * 1.0 * 60.0 * 60.0 / 30f64.to_radians().cos();
    assert!((mass / expected - 1.0).abs() < 1e-3, "{mass} kg of {expected} kg");
    // The forest in RES/: 8 × 12 terrain cells of 10 m at AvaFrame's cResH.
    assert_eq!(l.resistance.iter().filter(|&&c| c == 0.01).count(), 96);
    assert_eq!(l.resistance.iter().filter(|&&c| c != 0.0).count(), 96);
    let r = run(&l, &cpu_run()).unwrap();
    let mut bare = l.clone();
    bare.resistance.clear();
    let without = run(&bare, &cpu_run()).unwrap();
    let forest: Vec<usize> =
        (0..l.map.heights.len()).filter(|&i| (27..=33).contains(&(i as u32 % l.map.width)) && (5..=15).contains(&(i as u32 / l.map.width))).collect();
    let mean = |v: &[f32]| forest.iter().map(|&i| v[i]).sum::<f32>() / forest.len() as f32;
    assert!(mean(&r.peak_speed) < 0.9 * mean(&without.peak_speed), "the forest slows the flow: {} vs {} m/s", mean(&r.peak_speed), mean(&without.peak_speed));
    let runout = |r: &avalanche_run::scenario::run::RunResult| r.summary.thalweg_runout.as_ref().map_or(f32::NAN, |t| t.runout_s_m);
    assert!(runout(&r) <= runout(&without), "the forest does not lengthen the runout: {} vs {} m", runout(&r), runout(&without));
    let out = scratch("gis_avaframe_out");
    write_outputs(&out, &l, &r).unwrap();
    let t = r.summary.thalweg_runout.as_ref().expect("a thalweg runout");
    assert!(t.runout_s_m > 290.0 && t.travel_angle_deg > 10.0 && t.travel_angle_deg < 30.0, "{t:?}");
    for name in ["deposit", "peak_speed", "peak_thickness", "peak_pressure"] {
        for ext in ["asc", "prj", "tif", "tif.aux.xml", "png"] {
            assert!(out.join(format!("{name}.{ext}")).is_file(), "{name}.{ext}");
        }
        let (g, _) = read_dem(&out.join(format!("{name}.tif"))).unwrap();
        assert_eq!(g.header.lower_left_center, l.georef.header.lower_left_center);
        assert_eq!((g.header.ncols, g.header.nrows, g.header.cellsize), (l.georef.header.ncols, l.georef.header.nrows, l.georef.header.cellsize));
        assert_eq!(g.crs.wkt, l.georef.crs.wkt, "{name}.tif names the DEM's CRS");
        assert_eq!(std::fs::read_to_string(out.join(format!("{name}.prj"))).unwrap().trim(), l.georef.crs.wkt.as_deref().unwrap());
    }
    // The time steps: at 0 s the release itself, 1 m thick (slope-normal) in cells 2.5
    // particle diameters wide; at 10 s it has moved on.
    assert_eq!(r.time_steps.iter().map(|t| t.0).collect::<Vec<_>>(), [0.0, r.time_steps[1].0]);
    let at_rest = r.time_steps[0].1.iter().copied().fold(0.0, f32::max);
    assert!((at_rest - 1.0).abs() < 0.03, "{at_rest} m");
    assert!((10.0..10.1).contains(&r.time_steps[1].0) && r.time_steps[1].2.iter().any(|&v| v > 5.0));
    assert!(out.join("thickness_t0.00.tif").is_file() && out.join(format!("speed_t{:.2}.asc", r.time_steps[1].0)).is_file());
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("travel angle α") && report.contains("α–β model"), "{report}");
    // The profile's picture: the runout marker (red) lies at the runout's s along the axis.
    let png = image::open(out.join("profile.png")).unwrap().to_rgb8();
    let x = 48.0 + t.runout_s_m / t.path_length_m * (png.width() - 96) as f32;
    let red = (0..png.height()).filter(|&y| png.get_pixel(x as u32, y).0 == [200, 30, 30]).count();
    assert!(red >= 7, "the runout marker at s = {} m ({red} red pixels in its column)", t.runout_s_m);
    let profile = std::fs::read_to_string(out.join("profile.csv")).unwrap();
    assert!(profile.lines().count() > 50);
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn scenario_options_may_be_written_bare() {
    let s = Scenario::parse(
        r#"(terrain: Incline(angle_deg: 20.0, length: 10.0, runout_angle_deg: 0.0, runout: 5.0, width: 5.0, cell_size: 1.0),
            releases: [(polygon: [(1.0, 1.0), (3.0, 1.0), (3.0, 3.0)], depth: 1.0)],
            particle_radius: 0.5, duration: 1.0, dt: 0.002, friction: Coulomb(mu: 0.4))"#,
        Path::new("bare.ron"),
    )
    .unwrap();
    assert_eq!((s.dt, s.releases[0].depth), (Some(0.002), Some(1.0)));
    let _: ReleaseSpec = s.releases[0].clone();
}
