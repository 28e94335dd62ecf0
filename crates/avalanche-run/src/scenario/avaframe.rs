//! An AvaFrame avalanche folder as a scenario's inputs: `Inputs/` with one DEM (`.asc` or
//! `.tif`), `REL/` release shapefiles, `RES/` resistance shapefiles, `LINES/path_aimec.shp`
//! (the path AIMEC measures the runout along); `ENT/` entrainment and `SECREL/` secondary
//! releases are not modelled (a warning says so).

use std::path::{Path, PathBuf};

use super::file::{ReleaseSpec, ResistanceSpec, Scenario, ScenarioError, TerrainSpec};

/// com1DFA's snow density (kg/m³), used for releases taken from the folder.
pub const AVAFRAME_DENSITY: f32 = 200.0;

/// The files in `dir` whose extension is one of `exts` (lower case), sorted by name.
fn files(dir: &Path, exts: &[&str]) -> Vec<PathBuf> {
    let mut out: Vec<PathBuf> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_file() && p.extension().and_then(|e| e.to_str()).is_some_and(|e| exts.contains(&e.to_ascii_lowercase().as_str())))
        .collect();
    out.sort();
    out
}

/// Fills the scenario's terrain, releases and runout path from its `avaframe` folder where they
/// are left out; returns warnings for inputs the folder has that the run does not use.
pub fn resolve(s: &mut Scenario, file: &Path) -> Result<Vec<String>, ScenarioError> {
    let Some(folder) = s.avaframe.clone() else { return Ok(Vec::new()) };
    let base = file.parent().unwrap_or(Path::new("."));
    let err = |m: String| ScenarioError::new(file, format!("avaframe: {m}"));
    let inputs = folder.join("Inputs");
    if !base.join(&inputs).is_dir() {
        return Err(err(format!("{} has no Inputs/ folder", base.join(&folder).display())));
    }
    // Paths stay relative to the scenario file, as if written in it.
    let relative = |p: &Path| p.strip_prefix(base).map(Path::to_path_buf).unwrap_or_else(|_| p.to_path_buf());
    if s.terrain.is_none() {
        let dems = files(&base.join(&inputs), &["asc", "tif", "tiff"]);
        let [dem] = dems.as_slice() else {
            return Err(err(format!("{} must hold exactly one DEM (.asc or .tif); it has {}", base.join(&inputs).display(), dems.len())));
        };
        let path = relative(dem);
        let tiff = dem.extension().is_some_and(|e| e.eq_ignore_ascii_case("tif") || e.eq_ignore_ascii_case("tiff"));
        s.terrain = Some(if tiff { TerrainSpec::GeoTiff { path } } else { TerrainSpec::Asc { path } });
    }
    if s.releases.is_empty() {
        let rel = files(&base.join(&inputs).join("REL"), &["shp"]);
        if rel.is_empty() {
            return Err(err(format!("{} holds no release shapefile", base.join(&inputs).join("REL").display())));
        }
        s.releases = rel
            .iter()
            .map(|p| ReleaseSpec {
                polygon: Vec::new(),
                mask: None,
                shapefile: Some(relative(p)),
                thickness_attribute: None,
                depth: None,
                vertical: false,
                density: AVAFRAME_DENSITY,
            })
            .collect();
    }
    if s.runout.path.is_empty() && s.runout.shapefile.is_none() {
        let aimec = base.join(&inputs).join("LINES").join("path_aimec.shp");
        if aimec.is_file() {
            s.runout.shapefile = Some(relative(&aimec));
        }
    }
    if s.resistance.is_empty() {
        s.resistance = files(&base.join(&inputs).join("RES"), &["shp"]).iter().map(|p| ResistanceSpec { shapefile: relative(p), coefficient: None }).collect();
    }
    let mut warnings = Vec::new();
    for (sub, what) in [("ENT", "entrainment"), ("SECREL", "secondary release")] {
        let found = files(&base.join(&inputs).join(sub), &["shp"]);
        if !found.is_empty() {
            warnings.push(format!("{}: {what} areas are not modelled; the run ignores them", relative(&found[0]).display()));
        }
    }
    Ok(warnings)
}
