//! Batches: a scenario's variations and sweep, or a folder of scenarios, run one after another
//! into a folder each, with `summary.csv` (one row a run) and probability maps (per cell, the
//! share of runs whose peak exceeds a threshold, as AvaFrame's probability analysis). A batch
//! can be split into shards (`--shard i/n`) that any scheduler runs apart; `merge` collects
//! their folders into the same CSV and maps the whole batch gives.

use std::path::{Path, PathBuf};

use serde::Serialize;
use serde_json::Value;

use super::file::{FrictionSpec, Scenario, ScenarioError, Variation};
use crate::gis::raster::{Formats, write_raster};
use crate::gis::{Georef, read_dem};

/// One run of a batch.
#[derive(Debug, Clone)]
pub struct Job {
    /// Its place in the batch (from 0), the same however the batch is sharded.
    pub index: usize,
    /// Its folder's name.
    pub name: String,
    pub file: PathBuf,
    pub scenario: Scenario,
    pub variation: Option<Variation>,
}

/// What `summary.json` records of a job.
#[derive(Debug, Clone, Serialize)]
pub struct JobInfo {
    pub index: usize,
    pub name: String,
    pub variation: Option<Variation>,
}

impl Job {
    pub fn info(&self) -> JobInfo {
        JobInfo { index: self.index, name: self.name.clone(), variation: self.variation.clone() }
    }
}

fn set_mu(f: &mut FrictionSpec, mu: f32) -> bool {
    match f {
        FrictionSpec::Coulomb { mu: m } | FrictionSpec::Voellmy { mu: m, .. } | FrictionSpec::SamosAt { mu: m } => *m = mu,
        FrictionSpec::Viscous { .. } => return false,
    }
    true
}

/// The scenario with a variation applied; errors name the variation's field.
pub fn apply(base: &Scenario, v: &Variation, file: &Path, at: &str) -> Result<Scenario, ScenarioError> {
    let err = |field: &str, m: &str| ScenarioError::new(file, format!("{at}.{field}: {m}"));
    let mut s = base.clone();
    s.variations.clear();
    s.sweep = Default::default();
    if let Some(f) = v.friction {
        s.friction = Some(f);
    }
    if let Some(mu) = v.mu {
        let ok = s.friction.as_mut().is_some_and(|f| set_mu(f, mu));
        if !ok {
            return Err(err("mu", "the scenario's friction must be Coulomb, Voellmy or SamosAt to vary μ"));
        }
    }
    if let Some(xi) = v.xi {
        match &mut s.friction {
            Some(FrictionSpec::Voellmy { xi: x, .. }) => *x = xi,
            _ => return Err(err("xi", "the scenario's friction must be Voellmy to vary ξ")),
        }
    }
    if let Some(d) = v.depth {
        if s.releases.is_empty() && s.avaframe.is_some() {
            return Err(err("depth", "give the releases in the scenario to vary their depth"));
        }
        s.releases.iter_mut().for_each(|r| r.depth = Some(d));
    }
    if let Some(r) = v.particle_radius {
        s.particle_radius = r;
    }
    if let Some(p) = v.preset {
        s.preset = p;
    }
    Ok(s)
}

/// A folder name from a variation's values.
fn variation_name(v: &Variation) -> String {
    let mut parts = Vec::new();
    if let Some(f) = v.friction {
        parts.push(format!("{f:?}").split([' ', '{']).next().unwrap_or("friction").to_lowercase());
    }
    for (key, value) in [("mu", v.mu), ("xi", v.xi), ("depth", v.depth), ("radius", v.particle_radius)] {
        if let Some(x) = value {
            parts.push(format!("{key}{x}"));
        }
    }
    if let Some(p) = v.preset {
        parts.push(format!("{p:?}").to_lowercase());
    }
    if parts.is_empty() { "base".into() } else { parts.join("_") }
}

/// The variations a scenario lists, then its sweep's combinations.
pub fn variations(s: &Scenario) -> Vec<Variation> {
    let mut out = s.variations.clone();
    let w = &s.sweep;
    let axis = |v: &Vec<f32>| if v.is_empty() { vec![None] } else { v.iter().copied().map(Some).collect() };
    let (mus, xis, depths, radii) = (axis(&w.mu), axis(&w.xi), axis(&w.depth), axis(&w.particle_radius));
    if mus.len() * xis.len() * depths.len() * radii.len() > 1 {
        for &mu in &mus {
            for &xi in &xis {
                for &depth in &depths {
                    for &particle_radius in &radii {
                        out.push(Variation { mu, xi, depth, particle_radius, ..Default::default() });
                    }
                }
            }
        }
    }
    out
}

/// The jobs of a scenario file (its variations, or itself) or of every `.ron` in a folder (by
/// name). Folder names are the variation's (or the file's stem in a folder), made unique.
pub fn jobs(path: &Path) -> Result<Vec<Job>, ScenarioError> {
    let files: Vec<PathBuf> = if path.is_dir() {
        let mut f: Vec<PathBuf> = std::fs::read_dir(path)
            .map_err(|e| ScenarioError::new(path, e.to_string()))?
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|e| e == "ron"))
            .collect();
        f.sort();
        if f.is_empty() {
            return Err(ScenarioError::new(path, "the folder holds no scenario (.ron) files"));
        }
        f
    } else {
        vec![path.to_path_buf()]
    };
    let mut jobs = Vec::new();
    for file in &files {
        let base = Scenario::read(file)?;
        let stem = file.file_stem().and_then(|s| s.to_str()).unwrap_or("run").to_string();
        let vars = variations(&base);
        if vars.is_empty() {
            let name = if path.is_dir() { stem.clone() } else { "run".into() };
            jobs.push(Job { index: jobs.len(), name, file: file.clone(), scenario: base, variation: None });
            continue;
        }
        for (k, v) in vars.iter().enumerate() {
            let scenario = apply(&base, v, file, &format!("variations[{k}]"))?;
            let own = v.name.clone().unwrap_or_else(|| variation_name(v));
            let name = if path.is_dir() { format!("{stem}_{own}") } else { own };
            jobs.push(Job { index: jobs.len(), name, file: file.clone(), scenario, variation: Some(v.clone()) });
        }
    }
    // Unique folder names.
    let mut seen = std::collections::HashMap::<String, usize>::new();
    for j in &mut jobs {
        let n = seen.entry(j.name.clone()).or_default();
        *n += 1;
        if *n > 1 {
            j.name = format!("{}_{}", j.name, n);
        }
        if j.name.contains(['/', '\\']) || j.name.starts_with('.') {
            return Err(ScenarioError::new(&j.file, format!("variation name `{}` is not a folder name", j.name)));
        }
    }
    Ok(jobs)
}

/// Parses `i/n` (1 ≤ i ≤ n).
pub fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    let (i, n) = s.split_once('/').ok_or_else(|| format!("--shard {s}: expected i/n, as 2/8"))?;
    let (i, n): (usize, usize) = (
        i.trim().parse().map_err(|_| format!("--shard {s}: `{i}` is not a number"))?,
        n.trim().parse().map_err(|_| format!("--shard {s}: `{n}` is not a number"))?,
    );
    if !(1..=n).contains(&i) {
        return Err(format!("--shard {s}: i must be in 1..={n}"));
    }
    Ok((i, n))
}

/// The jobs shard `i` of `n` runs: every n-th, from the i-th.
pub fn shard(jobs: Vec<Job>, (i, n): (usize, usize)) -> Vec<Job> {
    jobs.into_iter().filter(|j| j.index % n == i - 1).collect()
}

/// The columns of `summary.csv` and where each comes from in `summary.json`.
const COLUMNS: [(&str, &str); 22] = [
    ("index", "/job/index"),
    ("run", "/job/name"),
    ("backend", "/backend"),
    ("friction_law", "/parameters/terrain/friction_law"),
    ("mu", "/parameters/terrain/coulomb_mu"),
    ("xi_m_s2", "/parameters/terrain/voellmy_xi"),
    ("particle_radius_m", "/parameters/particle_radius_m"),
    ("dt_s", "/parameters/dt_s"),
    ("substeps", "/parameters/substeps"),
    ("particles", "/particles_released"),
    ("mass_released_kg", "/mass_released_kg"),
    ("mass_deposited_kg", "/mass_deposited_kg"),
    ("mass_removed_kg", "/mass_removed_kg"),
    ("simulated_time_s", "/simulated_time_s"),
    ("stop_reason", "/stop_reason"),
    ("max_speed_m_s", "/max_speed_m_s"),
    ("max_flow_thickness_m", "/max_flow_thickness_m"),
    ("max_pressure_kpa", "/max_pressure_kpa"),
    ("runout_s_m", "/thalweg_runout/runout_s_m"),
    ("travel_angle_deg", "/thalweg_runout/travel_angle_deg"),
    ("alpha_beta_deg", "/thalweg_runout/alpha_beta/alpha_deg"),
    ("fall_line_travel_angle_deg", "/fall_line_runout/travel_angle_deg"),
];

fn csv_field(v: Option<&Value>) -> String {
    match v {
        None | Some(Value::Null) => String::new(),
        Some(Value::String(s)) => s.clone(),
        Some(other) => other.to_string(),
    }
}

/// `summary.csv` from the runs' summaries (sorted by their batch index). Wall times stay in
/// each `summary.json`, so the table of a repeated or re-sharded batch is the same.
pub fn summary_csv(summaries: &[Value]) -> String {
    let mut rows: Vec<&Value> = summaries.iter().collect();
    rows.sort_by_key(|s| s.pointer("/job/index").and_then(Value::as_u64).unwrap_or(u64::MAX));
    let mut w = csv::Writer::from_writer(Vec::new());
    // Writing to memory cannot fail.
    w.write_record(COLUMNS.iter().map(|c| c.0)).expect("in memory");
    for s in rows {
        w.write_record(COLUMNS.iter().map(|c| csv_field(s.pointer(c.1)))).expect("in memory");
    }
    String::from_utf8(w.into_inner().expect("in memory")).expect("UTF-8 fields")
}

/// Thresholds of the probability maps.
#[derive(Debug, Clone, Copy)]
pub struct Probability {
    pub pressure_kpa: f32,
    pub thickness_m: f32,
}

impl Default for Probability {
    fn default() -> Self {
        Self { pressure_kpa: 1.0, thickness_m: 0.1 }
    }
}

/// The run folders under `roots` (each a folder holding `summary.json`, or one whose
/// subfolders do).
pub fn run_folders(roots: &[PathBuf]) -> Result<Vec<PathBuf>, ScenarioError> {
    let mut out = Vec::new();
    for root in roots {
        if root.join("summary.json").is_file() {
            out.push(root.clone());
            continue;
        }
        let mut sub: Vec<PathBuf> = std::fs::read_dir(root)
            .map_err(|e| ScenarioError::new(root, e.to_string()))?
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.join("summary.json").is_file())
            .collect();
        sub.sort();
        out.extend(sub);
    }
    if out.is_empty() {
        return Err(ScenarioError::new(roots.first().map_or(Path::new("."), |p| p.as_path()), "no run folders (with a summary.json) found"));
    }
    Ok(out)
}

/// Reads a run's raster (`.tif`, else `.asc`).
fn read_run_raster(dir: &Path, name: &str) -> Result<(Georef, Vec<f32>), ScenarioError> {
    let tif = dir.join(format!("{name}.tif"));
    let path = if tif.is_file() { tif } else { dir.join(format!("{name}.asc")) };
    let (g, map) = read_dem(&path).map_err(|e| ScenarioError::new(&path, e.message))?;
    Ok((g, map.heights))
}

/// Merges run folders into `out`: `summary.csv` and, when every run wrote its peak pressure and
/// thickness, `probability_pressure` and `probability_thickness` (share of runs above the
/// thresholds, 0..1). Runs on different grids are refused.
pub fn merge(folders: &[PathBuf], out: &Path, p: Probability) -> Result<usize, ScenarioError> {
    let io = |what: &Path, e: &dyn std::fmt::Display| ScenarioError::new(what, e.to_string());
    std::fs::create_dir_all(out).map_err(|e| io(out, &e))?;
    let mut summaries = Vec::new();
    let mut seen = std::collections::HashMap::new();
    for f in folders {
        let path = f.join("summary.json");
        let text = std::fs::read_to_string(&path).map_err(|e| io(&path, &e))?;
        let v: Value = serde_json::from_str(&text).map_err(|e| io(&path, &e))?;
        if let Some(i) = v.pointer("/job/index").and_then(Value::as_u64)
            && let Some(other) = seen.insert(i, f.clone())
        {
            return Err(ScenarioError::new(f, format!("is run {i} of the batch, as {} is: merge each run once", other.display())));
        }
        summaries.push(v);
    }
    crate::atomic::write(&out.join("summary.csv"), summary_csv(&summaries)).map_err(|e| io(out, &e))?;
    for (name, threshold) in [("peak_pressure", p.pressure_kpa), ("peak_thickness", p.thickness_m)] {
        if !folders.iter().all(|f| f.join(format!("{name}.tif")).is_file() || f.join(format!("{name}.asc")).is_file()) {
            continue;
        }
        let mut count: Option<(Georef, Vec<u32>, Vec<bool>)> = None;
        for f in folders {
            let (g, values) = read_run_raster(f, name)?;
            let (grid, counts, _) = count.get_or_insert_with(|| (g.clone(), vec![0; values.len()], values.iter().map(|v| v.is_nan()).collect()));
            if (grid.header.ncols, grid.header.nrows, grid.header.cellsize, grid.header.lower_left_center)
                != (g.header.ncols, g.header.nrows, g.header.cellsize, g.header.lower_left_center)
            {
                return Err(ScenarioError::new(f, format!("{name} is on another grid than the first run's: merge runs on one DEM")));
            }
            counts.iter_mut().zip(&values).filter(|(_, v)| **v > threshold).for_each(|(c, _)| *c += 1);
        }
        if let Some((grid, counts, holes)) = count {
            let n = folders.len() as f32;
            // No terrain, no probability (NODATA, as in the runs' rasters).
            let share: Vec<f32> = counts.iter().zip(&holes).map(|(&c, &hole)| if hole { f32::NAN } else { c as f32 / n }).collect();
            let probability = name.replace("peak_", "probability_");
            write_raster(out, &probability, &grid, &share, Formats { asc: true, geotiff: true }).map_err(|e| io(out, &e))?;
        }
    }
    Ok(summaries.len())
}

/// The folder a resumed batch runs in: its runs' checkpoints and outputs lie together, run by
/// run, so `--out` may only name the `--resume` folder itself (or be left out).
pub fn resume_folder(resume: &Path, out: Option<&Path>) -> Result<PathBuf, String> {
    let same = |a: &Path, b: &Path| a == b || matches!((a.canonicalize(), b.canonicalize()), (Ok(x), Ok(y)) if x == y);
    match out {
        Some(o) if !same(o, resume) => {
            Err(format!("a batch resumes in its own folder: --out {} differs from --resume {}; leave --out out", o.display(), resume.display()))
        }
        _ => Ok(resume.to_path_buf()),
    }
}

/// Runs `jobs` one after another into `out/<name>/`, with one progress bar; returns their
/// folders. Each `summary.json` names its job.
pub fn run_jobs(jobs: &[Job], out: &Path, opts: &super::RunOptions) -> Result<Vec<PathBuf>, ScenarioError> {
    use std::io::IsTerminal;
    let bar = (opts.progress == super::Progress::Auto && std::io::stderr().is_terminal()).then(|| {
        let bar = indicatif::ProgressBar::new(jobs.len() as u64);
        bar.set_style(indicatif::ProgressStyle::with_template("{wide_bar} {pos}/{len} {msg}").unwrap());
        bar
    });
    let mut folders = Vec::new();
    for job in jobs {
        match &bar {
            Some(bar) => bar.set_message(job.name.clone()),
            None if opts.progress == super::Progress::Auto => eprintln!("run {} of {}: {}", job.index + 1, jobs.len(), job.name),
            None => {}
        }
        let dir = out.join(&job.name);
        // Each run keeps its checkpoints in its own folder. Resuming, a run whose outputs are
        // written and whose checkpoints are gone is done; one with checkpoints continues from
        // them; one without starts afresh.
        let resuming = opts.checkpoints.as_ref().is_some_and(|c| c.resume);
        let mine = super::checkpoint::Checkpoints::dir_for(&dir);
        let interrupted = super::checkpoint::any(&mine);
        if resuming && !interrupted && dir.join("summary.json").is_file() {
            folders.push(dir);
            if let Some(bar) = &bar {
                bar.inc(1);
            }
            continue;
        }
        let checkpoints = opts.checkpoints.as_ref().map(|c| super::checkpoint::Checkpoints { dir: mine, every: c.every, resume: resuming && interrupted });
        let quiet = super::RunOptions { backend: opts.backend, progress: super::Progress::Quiet, stop: opts.stop.clone(), checkpoints };
        let l = super::LoadedScenario::from_scenario(job.scenario.clone(), &job.file)?;
        let mut r = super::run(&l, &quiet)?;
        r.summary.job = Some(job.info());
        super::write_outputs(&dir, &l, &r)?;
        if let Some(c) = &quiet.checkpoints {
            super::checkpoint::finish(c, r.summary.stop_reason == super::run::INTERRUPTED);
        }
        folders.push(dir);
        if let Some(bar) = &bar {
            bar.inc(1);
        }
        if opts.stop.load(std::sync::atomic::Ordering::Relaxed) {
            break;
        }
    }
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    Ok(folders)
}
