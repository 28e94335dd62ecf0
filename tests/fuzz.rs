//! Fuzzed inputs: `.asc` grids and scenario files mutated by truncation, byte flips and hostile
//! tokens (huge and non-finite numbers, giant dimensions, unicode, deep nesting) give an error
//! naming the file or a valid result, never a panic, and no allocation follows a header's
//! claims. The case counts keep the run to seconds (part of `cargo test`).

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
    let mut bytes = text.as_bytes().to_vec();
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
    String::from_utf8_lossy(&bytes).into_owned()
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
