//! Fuzzed inputs: `.asc` grids, scenario files, presets, 16-bit PNG heightmaps and checkpoints
//! mutated by truncation, byte flips and hostile tokens (huge and non-finite numbers, giant
//! dimensions, unicode, deep nesting) give an error naming the file or a valid result, never a
//! panic, and no allocation follows a header's claims. The case counts keep the run to seconds
//! (part of `cargo test`).

use std::path::Path;

use avalanche_run::scenario::{LoadedScenario, Scenario};
use bevy_avalanche::terrain::asc::{AscHeader, parse_asc, write_asc};
use proptest::prelude::*;

/// Tokens that break parsers: huge, non-finite, negative, not numbers, not ASCII, deep nesting.
const HOSTILE: &[&str] = &[
    "1e9",
    "4294967296",
    "1000000000",
    "NaN",
    "nan",
    "inf",
    "-inf",
    "-1",
    "0",
    "1e308",
    "-1e308",
    "99999999999999999999999999999999",
    "0.0000001",
    "ü",
    "\u{0}",
    "\u{feff}",
    "((((((((((((((((((((((((((((((((",
    "[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[",
    "\"",
    ")",
    ",",
    "Some(",
    "//",
    "/*",
];

/// One edit of a file's bytes.
#[derive(Clone, Debug)]
enum Mutation {
    /// Cut the file at this fraction of its length.
    Truncate(f64),
    /// XOR the byte at this fraction of the length.
    Flip(f64, u8),
    /// Insert a hostile token here.
    Insert(f64, usize),
    /// In the space-separated token at this fraction of the tokens, replace its first number by a
    /// hostile token (punctuation kept).
    Replace(f64, usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let at = 0.0..1.0f64;
    let token = 0..HOSTILE.len();
    prop_oneof![
        at.clone().prop_map(Mutation::Truncate),
        (at.clone(), 1..=255u8).prop_map(|(a, b)| Mutation::Flip(a, b)),
        (at.clone(), token.clone()).prop_map(|(a, t)| Mutation::Insert(a, t)),
        (at, token).prop_map(|(a, t)| Mutation::Replace(a, t)),
    ]
}

fn mutate(text: &str, edits: &[Mutation]) -> String {
    String::from_utf8_lossy(&mutate_bytes(text.as_bytes(), edits)).into_owned()
}

fn mutate_bytes(original: &[u8], edits: &[Mutation]) -> Vec<u8> {
    let mut bytes = original.to_vec();
    for edit in edits {
        let at = |f: f64, len: usize| ((f * len as f64) as usize).min(len);
        match *edit {
            Mutation::Truncate(f) => bytes.truncate(at(f, bytes.len())),
            Mutation::Flip(f, x) => {
                let i = at(f, bytes.len());
                if let Some(b) = bytes.get_mut(i) {
                    *b ^= x;
                }
            }
            Mutation::Insert(f, t) => {
                let i = at(f, bytes.len());
                bytes.splice(i..i, HOSTILE[t].bytes());
            }
            Mutation::Replace(f, t) => {
                // The first number in the token, punctuation kept: `22.0,` becomes `NaN,`.
                let s = String::from_utf8_lossy(&bytes).into_owned();
                let tokens: Vec<&str> = s.split(' ').collect();
                let k = at(f, tokens.len().saturating_sub(1));
                let swap = |tok: &str| {
                    let number = |c: char| c.is_ascii_digit() || matches!(c, '.' | '-' | 'e');
                    match tok.find(|c: char| c.is_ascii_digit()) {
                        Some(a) => {
                            let b = tok[a..].find(|c: char| !number(c)).map_or(tok.len(), |b| a + b);
                            format!("{}{}{}", &tok[..a], HOSTILE[t], &tok[b..])
                        }
                        None => tok.to_string(),
                    }
                };
                bytes = tokens.iter().enumerate().map(|(i, tok)| if i == k { swap(tok) } else { tok.to_string() }).collect::<Vec<_>>().join(" ").into_bytes();
            }
        }
    }
    bytes
}

/// A small valid grid: 7 × 5 values, a NODATA cell.
fn valid_asc() -> String {
    let header = AscHeader { ncols: 7, nrows: 5, lower_left_center: bevy::math::DVec2::new(1.0e6, 5.2e6), cellsize: 5.0, nodata: Some(-9999.0) };
    let mut values: Vec<f32> = (0..35).map(|i| 2000.0 + i as f32 * 0.5).collect();
    values[12] = -9999.0;
    write_asc(&header, &values)
}

/// The sample scenario as RON without comments, one value a line, so edits of its numbers keep
/// its structure.
fn sample_text(file: &Path) -> String {
    let s = Scenario::read(file).unwrap();
    ron::ser::to_string_pretty(&s, ron::ser::PrettyConfig::default()).unwrap()
}

#[test]
fn a_header_claiming_a_billion_columns_allocates_nothing_for_them() {
    let text = "ncols 1000000000\nnrows 1000000000\nxllcorner 0\nyllcorner 0\ncellsize 1\n1 2 3 4\n";
    let e = parse_asc(text).expect_err("four values are not 10¹⁸");
    assert!(e.to_string().contains("expected ncols × nrows"), "{e}");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    #[test]
    fn mutated_asc_grids_parse_or_give_an_error(edits in proptest::collection::vec(mutation(), 1..4)) {
        let text = mutate(&valid_asc(), &edits);
        if let Ok((header, map)) = parse_asc(&text) {
            prop_assert_eq!((map.width, map.depth), (header.ncols, header.nrows));
            prop_assert_eq!(map.heights.len(), header.ncols as usize * header.nrows as usize);
            prop_assert!(header.cellsize.is_finite() && header.cellsize > 0.0);
        }
    }

    #[test]
    fn mutated_scenario_files_parse_or_name_the_file(edits in proptest::collection::vec(mutation(), 1..4)) {
        let file = Path::new("assets/scenarios/incline.ron");
        let text = mutate(&sample_text(file), &edits);
        match Scenario::parse(&text, file) {
            Err(e) => {
                prop_assert_eq!(e.file, file.display().to_string());
                prop_assert!(!e.message.is_empty());
            }
            // What parses is loaded (terrain, releases, particles) or refused, never a panic.
            Ok(s) => {
                let _ = LoadedScenario::from_scenario(s, file);
            }
        }
    }
}

#[test]
fn deeply_nested_scenario_text_is_an_error_not_a_stack_overflow() {
    let file = Path::new("deep.ron");
    let text = format!("(terrain: {}", "[".repeat(100_000));
    assert!(Scenario::parse(&text, file).is_err());
}

/// A 9 × 7 16-bit grayscale PNG heightmap.
fn valid_png() -> Vec<u8> {
    let image = image::ImageBuffer::<image::Luma<u16>, _>::from_fn(9, 7, |x, z| image::Luma([(x * 7000 + z * 300) as u16]));
    let mut png = std::io::Cursor::new(Vec::new());
    image.write_to(&mut png, image::ImageFormat::Png).unwrap();
    png.into_inner()
}

/// `png` with its IHDR claiming `width` × `height` and the chunk's CRC made good again, so the
/// claim reaches the decoder.
fn png_claiming(png: &[u8], width: u32, height: u32) -> Vec<u8> {
    let mut png = png.to_vec();
    // Signature (8), length (4), "IHDR" (4), then width and height; the CRC follows the 13 bytes.
    png[16..20].copy_from_slice(&width.to_be_bytes());
    png[20..24].copy_from_slice(&height.to_be_bytes());
    let crc = crc32fast::hash(&png[12..29]);
    png[29..33].copy_from_slice(&crc.to_be_bytes());
    png
}

#[test]
fn a_png_claiming_a_million_squared_pixels_is_refused_without_decoding() {
    use bevy_avalanche::terrain::png::parse_png;
    assert!(parse_png(&png_claiming(&valid_png(), 9, 7), 1.0, 0.0, 100.0).is_ok(), "the CRC is made good");
    let started = std::time::Instant::now();
    let e = parse_png(&png_claiming(&valid_png(), 1_000_000, 1_000_000), 1.0, 0.0, 100.0).expect_err("10¹² pixels");
    assert!(started.elapsed().as_secs_f32() < 1.0, "refused at once");
    assert!(e.to_string().to_lowercase().contains("limit"), "{e}");
}

/// The sample incline with a short release and duration, and one of its checkpoints (written
/// once for every case).
fn checkpointed() -> &'static (LoadedScenario, Vec<u8>) {
    static ONE: std::sync::OnceLock<(LoadedScenario, Vec<u8>)> = std::sync::OnceLock::new();
    ONE.get_or_init(|| {
        use avalanche_run::scenario::{Checkpoints, RunOptions, run};
        let mut s = Scenario::read(Path::new("assets/scenarios/incline.ron")).unwrap();
        s.duration = 0.5;
        s.outputs.time_steps = vec![0.2];
        let l = LoadedScenario::from_scenario(s, Path::new("assets/scenarios/incline.ron")).unwrap();
        let dir = crate::common::scratch("fuzz_checkpoint");
        let opts = RunOptions {
            checkpoints: Some(Checkpoints { dir: dir.clone(), every: Some(std::time::Duration::ZERO), resume: false }),
            ..crate::common::cpu_run()
        };
        run(&l, &opts).unwrap();
        let newest = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).max().unwrap();
        (l, std::fs::read(newest).unwrap())
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    #[test]
    fn mutated_presets_parse_valid_or_name_the_file(edits in proptest::collection::vec(mutation(), 1..4)) {
        use bevy_avalanche::params::SnowPreset;
        let file = Path::new("assets/presets/dry_icy.ron");
        match SnowPreset::from_ron(&mutate(&SnowPreset::DRY_ICY.to_ron(), &edits), file) {
            Ok(p) => prop_assert!(p.dem.validate().is_ok() && p.terrain.validate().is_ok()),
            Err(e) => prop_assert!(e.path == file.display().to_string() && !e.message.is_empty()),
        }
    }

    #[test]
    fn mutated_png_heightmaps_decode_or_give_an_error(edits in proptest::collection::vec(mutation(), 1..4), claim in proptest::option::of((1u32..1 << 20, 1u32..1 << 20))) {
        use bevy_avalanche::terrain::png::parse_png;
        let mut png = mutate_bytes(&valid_png(), &edits);
        if let Some((w, h)) = claim && png.len() >= 33 {
            png = png_claiming(&png, w, h);
        }
        if let Ok(map) = parse_png(&png, 1.0, 0.0, 100.0) {
            prop_assert_eq!(map.heights.len(), map.width as usize * map.depth as usize);
            prop_assert!(map.heights.iter().all(|h| (0.0..=100.0).contains(h)));
        }
    }
}

proptest! {
    // Each case writes a file and may run the rest of the run it resumes: fewer cases.
    #![proptest_config(ProptestConfig { cases: 100, ..ProptestConfig::default() })]

    /// A mutated checkpoint, its checksum left stale (the file is refused by it) or made good
    /// again (so the decoder and the state checks meet the mutation), resumes a run that gives
    /// its outputs or is refused with the file and the reason.
    #[test]
    fn mutated_checkpoints_resume_or_are_refused_with_the_reason(edits in proptest::collection::vec(mutation(), 1..3), fix_checksum: bool) {
        use avalanche_run::scenario::{Checkpoints, RunOptions, run};
        let (l, good) = checkpointed();
        // With the checksum made good the header stays (else the decoder is never reached).
        let mut bytes = if fix_checksum { [&good[..24], &mutate_bytes(&good[24..], &edits)].concat() } else { mutate_bytes(good, &edits) };
        if fix_checksum {
            let crc = crc32fast::hash(&bytes[24..]);
            bytes[12..16].copy_from_slice(&crc.to_le_bytes());
            let len = bytes.len() as u64 - 24;
            bytes[16..24].copy_from_slice(&len.to_le_bytes());
        }
        let dir = crate::common::scratch("fuzz_checkpoint_case");
        let file = dir.join("step-000000000001.ckpt");
        std::fs::write(&file, &bytes).unwrap();
        let opts = RunOptions { checkpoints: Some(Checkpoints { dir: dir.clone(), every: None, resume: true }), ..crate::common::cpu_run() };
        match run(l, &opts) {
            Ok(r) => prop_assert_eq!(r.summary.deposited + r.summary.moving + r.summary.removed_outside + r.summary.removed_non_finite, r.summary.particles_released),
            Err(e) => {
                let e = e.to_string();
                prop_assert!(e.contains("--resume") && e.contains(&dir.display().to_string()), "{}", e);
            }
        }
        if !fix_checksum && bytes != *good {
            prop_assert!(run(l, &opts).is_err(), "a stale checksum is refused");
        }
    }
}

/// An incline whose cell is infinite is refused, naming the file and the terrain, where it once
/// failed an assertion (found by the mutation test above).
#[test]
fn an_incline_with_an_infinite_cell_is_refused() {
    use avalanche_run::scenario::file::TerrainSpec;
    let file = Path::new("assets/scenarios/incline.ron");
    let mut s = Scenario::read(file).unwrap();
    let Some(TerrainSpec::Incline { cell_size, .. }) = s.terrain.as_mut() else { panic!("the sample is an incline") };
    *cell_size = f32::INFINITY;
    let Err(e) = LoadedScenario::from_scenario(s, file) else { panic!("an infinite cell was loaded") };
    assert_eq!(e.file, file.display().to_string());
    assert!(e.message.contains("terrain"), "{}", e.message);
}
