//! ESRI ASCII grid (`.asc`) reader, as written by GIS tools and avalanche models.
//!
//! Header keys (case-insensitive, any order): `ncols`, `nrows`, `xllcorner` or `xllcenter`,
//! `yllcorner` or `yllcenter`, `cellsize`, optional `NODATA_value`; then `nrows` rows of `ncols`
//! values, the first row northernmost. Row `r` becomes heightmap row `iz = r`, so world +z points
//! south and the map's north edge lies at z = 0.

use bevy::math::{DVec2, Vec2};

use super::heightmap::{Heightmap, HeightmapError};

/// The parsed header of an ESRI ASCII grid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AscHeader {
    /// Columns (x).
    pub ncols: u32,
    /// Rows (z).
    pub nrows: u32,
    /// Easting/northing of the centre of the south-west sample.
    pub lower_left_center: DVec2,
    /// Cell size (map units, m).
    pub cellsize: f64,
    /// The value that marks missing samples, if given.
    pub nodata: Option<f64>,
}

fn err(line: usize, message: impl Into<String>) -> HeightmapError {
    HeightmapError::Asc { line, message: message.into() }
}

/// Parses an `.asc` file. NODATA samples become holes (NaN heights, see [`Heightmap`]).
pub fn parse_asc(text: &str) -> Result<(AscHeader, Heightmap), HeightmapError> {
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()).peekable();
    let (mut ncols, mut nrows, mut cellsize, mut nodata) = (None, None, None, None);
    let (mut xll, mut yll, mut centre) = (None, None, (false, false));
    while let Some(&(no, line)) = lines.peek() {
        let mut parts = line.split_whitespace();
        let key = parts.next().unwrap_or_default().to_ascii_lowercase();
        if key.parse::<f64>().is_ok() || key.starts_with('-') {
            break;
        }
        let value = parts.next().ok_or_else(|| err(no + 1, format!("header key `{key}` has no value")))?;
        let num: f64 = value.parse().map_err(|_| err(no + 1, format!("`{key}` value `{value}` is not a number")))?;
        let count = || -> Result<u32, HeightmapError> {
            if num >= 1.0 && num.fract() == 0.0 && num < u32::MAX as f64 {
                Ok(num as u32)
            } else {
                Err(err(no + 1, format!("`{key}` must be a positive whole number, got {value}")))
            }
        };
        match key.as_str() {
            "ncols" => ncols = Some(count()?),
            "nrows" => nrows = Some(count()?),
            "xllcorner" => xll = Some(num),
            "xllcenter" => (xll, centre.0) = (Some(num), true),
            "yllcorner" => yll = Some(num),
            "yllcenter" => (yll, centre.1) = (Some(num), true),
            "cellsize" => cellsize = Some(num),
            "nodata_value" => nodata = Some(num),
            _ => return Err(err(no + 1, format!("unknown header key `{key}`"))),
        }
        lines.next();
    }
    let missing = |k: &str| err(1, format!("header lacks `{k}`"));
    let ncols = ncols.ok_or_else(|| missing("ncols"))?;
    let nrows = nrows.ok_or_else(|| missing("nrows"))?;
    let cellsize = cellsize.ok_or_else(|| missing("cellsize"))?;
    if !(cellsize.is_finite() && cellsize > 0.0) {
        return Err(err(1, format!("cellsize {cellsize} must be > 0")));
    }
    let half = 0.5 * cellsize;
    let x = xll.ok_or_else(|| missing("xllcorner or xllcenter"))? + if centre.0 { 0.0 } else { half };
    let y = yll.ok_or_else(|| missing("yllcorner or yllcenter"))? + if centre.1 { 0.0 } else { half };
    let header = AscHeader { ncols, nrows, lower_left_center: DVec2::new(x, y), cellsize, nodata };

    let expected = ncols as usize * nrows as usize;
    // A header may claim more cells than the text holds (10⁹ × 10⁹ is a valid header): reserve
    // no more than the values the text can have, one in every two bytes at most.
    let mut heights = Vec::with_capacity(expected.min(text.len() / 2 + 1));
    let mut last_line = 1;
    for (no, line) in lines {
        last_line = no + 1;
        for token in line.split_whitespace() {
            let v: f64 = token.parse().map_err(|_| err(no + 1, format!("`{token}` is not a number")))?;
            if heights.len() == expected {
                return Err(err(no + 1, format!("more than ncols × nrows = {expected} values")));
            }
            // NODATA is no terrain: a hole (NaN) that particles leave the domain through.
            heights.push(if nodata == Some(v) { f32::NAN } else { v as f32 });
        }
    }
    if heights.len() != expected {
        return Err(err(last_line, format!("{} values, expected ncols × nrows = {expected}", heights.len())));
    }
    let map = Heightmap::new(ncols, nrows, cellsize as f32, Vec2::ZERO, heights)?;
    Ok((header, map))
}

/// Writes a grid in the same layout [`parse_asc`] reads (`values[row·ncols + col]`, row 0 north).
pub fn write_asc(header: &AscHeader, values: &[f32]) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(s, "ncols {}\nnrows {}", header.ncols, header.nrows);
    let _ = writeln!(s, "xllcenter {}\nyllcenter {}", header.lower_left_center.x, header.lower_left_center.y);
    let _ = writeln!(s, "cellsize {}", header.cellsize);
    if let Some(nd) = header.nodata {
        let _ = writeln!(s, "NODATA_value {nd}");
    }
    for row in values.chunks(header.ncols as usize) {
        let line: Vec<String> = row.iter().map(|v| v.to_string()).collect();
        let _ = writeln!(s, "{}", line.join(" "));
    }
    s
}
