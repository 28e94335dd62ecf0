//! Checkpoints: everything a run's remaining substeps and outputs depend on, written atomically
//! every so often, so that a run killed at any moment resumes from the last one and gives the
//! outputs it would have given uninterrupted (bit for bit on the CPU path).
//!
//! A checkpoint file (`checkpoints/step-NNNNNNNNNNNN.ckpt`, little-endian): the magic `AVALCKPT`
//! (8 bytes), the format version (u32), the CRC-32 of the payload (u32), the payload's length
//! (u64), then the payload: a [`postcard`] encoding of the run's [`Fingerprint`], the
//! simulation's state ([`SimState`]) and the run loop's measurements so far. A file whose magic,
//! version, length, checksum, encoding or fingerprint is wrong is refused whole, with the reason.

use std::path::{Path, PathBuf};

use bytemuck::Pod;
use serde::{Deserialize, Serialize};

use super::file::ScenarioError;
use super::load::LoadedScenario;
use super::run::{Backend, RunState};
use bevy_avalanche::sim::headless::SimState;
use bevy_avalanche::sim::layout::{Particle, ParticleHistory, SimUniform, StepCounters, ZoneRemovals};

const MAGIC: &[u8; 8] = b"AVALCKPT";
const FORMAT: u32 = 1;
const HEADER: usize = 8 + 4 + 4 + 8;
/// How many of the newest checkpoints are kept (the older of two stands in if the newer is
/// damaged after it was written).
const KEPT: usize = 2;

/// Where a run keeps its checkpoints and how often it writes them.
#[derive(Debug, Clone)]
pub struct Checkpoints {
    /// The folder of checkpoint files (made when the first is written).
    pub dir: PathBuf,
    /// Wall time between checkpoints (None: write none, only resume).
    pub every: Option<std::time::Duration>,
    /// Continue from the newest good checkpoint in `dir` (an error when there is none).
    pub resume: bool,
}

impl Checkpoints {
    /// The checkpoint folder of a run writing its outputs into `out`.
    pub fn dir_for(out: &Path) -> PathBuf {
        out.join("checkpoints")
    }
}

/// What a checkpoint must match to continue a run: CRC-32s of the scenario as resolved, its
/// terrain, its release and the coefficients of the substeps, with the runner's version and the
/// path that simulates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fingerprint {
    pub version: String,
    pub backend: Backend,
    pub scenario: u32,
    pub terrain: u32,
    pub release: u32,
    pub coefficients: u32,
}

impl Fingerprint {
    pub fn of(l: &LoadedScenario, backend: Backend, uniform: &SimUniform) -> Self {
        let crc = |bytes: &[u8]| crc32fast::hash(bytes);
        let scenario = ron::to_string(&l.scenario).unwrap_or_default();
        let mut coefficients = crc32fast::Hasher::new();
        coefficients.update(bytemuck::bytes_of(uniform));
        coefficients.update(bytemuck::cast_slice(&l.resistance));
        Self {
            version: env!("CARGO_PKG_VERSION").into(),
            backend,
            scenario: crc(scenario.as_bytes()),
            terrain: crc(bytemuck::cast_slice(&l.planes.heights[..])),
            release: crc(bytemuck::cast_slice(&l.particles)),
            coefficients: coefficients.finalize(),
        }
    }

    /// The first part in which `self` (a checkpoint's) differs from `run`'s, if any.
    fn mismatch(&self, run: &Fingerprint) -> Option<String> {
        let differs = [
            (self.version != run.version, format!("avalanche-run {} (this is {})", self.version, run.version)),
            (self.backend != run.backend, format!("the {:?} path (this run is on the {:?} path)", self.backend, run.backend)),
            (self.scenario != run.scenario, "another scenario (its fields differ)".into()),
            (self.terrain != run.terrain, "another terrain".into()),
            (self.release != run.release, "another release".into()),
            (self.coefficients != run.coefficients, "other coefficients or resistance areas".into()),
        ];
        differs.into_iter().find(|(d, _)| *d).map(|(_, what)| what)
    }
}

/// `Vec<T: Pod>` as one byte string.
mod pod_vec {
    use super::Pod;
    use serde::{Deserialize, Deserializer, Serializer, de::Error};

    pub fn serialize<S: Serializer, T: Pod>(v: &[T], s: S) -> Result<S::Ok, S::Error> {
        s.serialize_bytes(bytemuck::cast_slice(v))
    }

    pub fn deserialize<'de, D: Deserializer<'de>, T: Pod>(d: D) -> Result<Vec<T>, D::Error> {
        let bytes = serde_bytes::ByteBuf::deserialize(d)?;
        if bytes.len() % size_of::<T>() != 0 {
            return Err(D::Error::custom(format!("{} bytes are no whole number of {}-byte entries", bytes.len(), size_of::<T>())));
        }
        Ok(bytemuck::pod_collect_to_vec(&bytes))
    }
}

/// A particle array as the checkpoint stores it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SavedParticles(#[serde(with = "pod_vec")] pub Vec<Particle>);

/// [`SimState`] as the checkpoint stores it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct SavedSim {
    particles: SavedParticles,
    #[serde(with = "pod_vec")]
    history: Vec<ParticleHistory>,
    tags: Vec<u32>,
    #[serde(with = "pod_vec")]
    counters: Vec<StepCounters>,
    /// Absent from checkpoints written before zones were counted by cause.
    #[serde(default, with = "pod_vec")]
    zone_removals: Vec<ZoneRemovals>,
    next_tag: u32,
}

impl SavedSim {
    fn new(s: SimState) -> Self {
        Self {
            particles: SavedParticles(s.particles),
            history: s.history,
            tags: s.tags,
            counters: vec![s.counters],
            zone_removals: s.zone_removals,
            next_tag: s.next_tag,
        }
    }

    fn into_state(self) -> Result<SimState, String> {
        let [counters] = self.counters[..] else {
            return Err(format!("{} counter sets", self.counters.len()));
        };
        Ok(SimState {
            particles: self.particles.0,
            history: self.history,
            tags: self.tags,
            counters,
            zone_removals: self.zone_removals,
            next_tag: self.next_tag,
        })
    }
}

/// What is written (borrowing the run's measurements).
#[derive(Serialize)]
struct Written<'a> {
    fingerprint: &'a Fingerprint,
    sim: SavedSim,
    run: &'a RunState,
}

/// What is read back.
#[derive(Deserialize)]
struct Read {
    fingerprint: Fingerprint,
    sim: SavedSim,
    run: RunState,
}

/// A checkpoint read back and checked against the run it is to continue.
pub struct Resumed {
    pub file: PathBuf,
    pub sim: SimState,
    pub run: RunState,
    /// Newer checkpoints refused on the way (file: reason).
    pub refused: Vec<String>,
}

fn file_name(steps: u64) -> String {
    format!("step-{steps:012}.ckpt")
}

/// The checkpoint files in `dir`, newest (most substeps) first.
fn files(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = match std::fs::read_dir(dir) {
        Ok(entries) => entries.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|e| e == "ckpt")).collect(),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
        Err(e) => return Err(e),
    };
    files.sort();
    files.reverse();
    Ok(files)
}

/// Writes a checkpoint of `sim` and `run` (atomically: a kill leaves the old or the new) and
/// removes all but the [`KEPT`] newest.
pub fn write(dir: &Path, fingerprint: &Fingerprint, sim: SimState, run: &RunState) -> Result<PathBuf, String> {
    let payload = postcard::to_allocvec(&Written { fingerprint, sim: SavedSim::new(sim), run }).map_err(|e| format!("encoding: {e}"))?;
    let mut bytes = Vec::with_capacity(HEADER + payload.len());
    bytes.extend_from_slice(MAGIC);
    bytes.extend_from_slice(&FORMAT.to_le_bytes());
    bytes.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
    bytes.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    bytes.extend_from_slice(&payload);
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let file = dir.join(file_name(run.steps));
    crate::atomic::write(&file, bytes).map_err(|e| format!("{}: {e}", file.display()))?;
    for old in files(dir).map_err(|e| format!("{}: {e}", dir.display()))?.into_iter().skip(KEPT) {
        // A stale checkpoint left behind costs only disk space.
        let _ = std::fs::remove_file(old);
    }
    Ok(file)
}

/// Reads and checks one checkpoint file: the reason it is refused, if it is.
fn read(file: &Path, fingerprint: &Fingerprint) -> Result<Read, String> {
    let bytes = std::fs::read(file).map_err(|e| e.to_string())?;
    if bytes.len() < HEADER || &bytes[..8] != MAGIC {
        return Err("not a checkpoint (no AVALCKPT header)".into());
    }
    let word = |at: usize| u32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes"));
    let (format, crc) = (word(8), word(12));
    if format != FORMAT {
        return Err(format!("checkpoint format {format}; this runner reads format {FORMAT}"));
    }
    let len = u64::from_le_bytes(bytes[16..24].try_into().expect("8 bytes"));
    let payload = &bytes[HEADER..];
    if payload.len() as u64 != len {
        return Err(format!("truncated or extended: {} payload bytes, the header says {len}", payload.len()));
    }
    if crc32fast::hash(payload) != crc {
        return Err("checksum mismatch: the file is damaged".into());
    }
    let read: Read = postcard::from_bytes(payload).map_err(|e| format!("undecodable payload: {e}"))?;
    if let Some(what) = read.fingerprint.mismatch(fingerprint) {
        return Err(format!("written for {what}"));
    }
    Ok(read)
}

/// The newest good checkpoint in `dir` for the run of `fingerprint`. A damaged one is passed
/// over for the one before (and named in `refused`); one written for another run, or none good,
/// is an error naming the file and the reason, and nothing is loaded.
pub fn latest(dir: &Path, fingerprint: &Fingerprint, scenario: &Path) -> Result<Resumed, ScenarioError> {
    let fail = |what: String| ScenarioError::new(scenario, format!("--resume {}: {what}", dir.display()));
    let files = files(dir).map_err(|e| fail(e.to_string()))?;
    if files.is_empty() {
        let finished = dir.parent().is_some_and(|out| out.join("summary.json").is_file());
        let why = if finished {
            "no checkpoint here: the run finished (its summary.json is written)"
        } else {
            "no checkpoint here (run without --resume to start afresh)"
        };
        return Err(fail(why.into()));
    }
    let mut refused = Vec::new();
    for file in files {
        match read(&file, fingerprint) {
            Ok(r) => {
                let sim = r.sim.into_state().map_err(|e| fail(format!("{}: {e}", file.display())))?;
                return Ok(Resumed { file, sim, run: r.run, refused });
            }
            // Another run's checkpoint: the older ones are that run's too.
            Err(why) if why.starts_with("written for") => return Err(fail(format!("{}: {why}", file.display()))),
            Err(why) => refused.push(format!("{}: {why}", file.display())),
        }
    }
    Err(fail(format!("no good checkpoint: {}", refused.join("; "))))
}

/// Whether `dir` holds any checkpoint file (good or not).
pub fn any(dir: &Path) -> bool {
    files(dir).is_ok_and(|f| !f.is_empty())
}

/// After a run's outputs are written: its checkpoints are removed unless it was interrupted
/// (then they are what `--resume` continues from).
pub fn finish(c: &Checkpoints, interrupted: bool) {
    if !interrupted {
        clear(&c.dir);
    }
}

/// Removes the checkpoints in `dir` (and the folder, once empty).
pub fn clear(dir: &Path) {
    if let Ok(files) = files(dir) {
        for f in files {
            let _ = std::fs::remove_file(f);
        }
    }
    let _ = std::fs::remove_dir(dir);
}
