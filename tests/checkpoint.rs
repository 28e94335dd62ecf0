//! Checkpoints and `--resume`: a run killed at any moment and resumed writes what the run would
//! have written uninterrupted (bit for bit, on the CPU path); a damaged or foreign checkpoint is
//! refused whole, with the file and the reason.

use std::path::{Path, PathBuf};
use std::time::Duration;

use avalanche_run::scenario::{Checkpoints, LoadedScenario, RunOptions, Scenario, run, write_outputs};

use crate::common::{cpu_run, scratch};

const SAMPLE: &str = "assets/scenarios/incline.ron";

/// The sample incline with a bigger release (768 particles), its maps and a thickness time step
/// among the outputs, so that the run lasts some seconds and writes every kind of output.
fn scenario() -> LoadedScenario {
    let mut s = Scenario::read(Path::new(SAMPLE)).unwrap();
    s.releases[0].polygon = vec![(4.0, 2.0), (24.0, 2.0), (24.0, 22.0), (4.0, 22.0)];
    s.releases[0].depth = Some(3.0);
    s.duration = 40.0;
    s.outputs.peak_thickness = true;
    s.outputs.travel_angle = true;
    s.outputs.time_steps = vec![1.0, 4.0];
    LoadedScenario::from_scenario(s, Path::new(SAMPLE)).unwrap()
}

fn with_checkpoints(dir: &Path, every: Option<Duration>, resume: bool) -> RunOptions {
    RunOptions { checkpoints: Some(Checkpoints { dir: Checkpoints::dir_for(dir), every, resume }), ..cpu_run() }
}

/// Every output file of `dir` (checkpoints aside), with the wall time taken out of the summary.
fn outputs(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .map(|p| {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            let mut bytes = std::fs::read(&p).unwrap();
            if name == "summary.json" {
                let mut v: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
                v.as_object_mut().unwrap().remove("wall_time_s");
                bytes = serde_json::to_vec(&v).unwrap();
            }
            (name, bytes)
        })
        .collect();
    files.sort();
    files
}

fn assert_same(got: &[(String, Vec<u8>)], expected: &[(String, Vec<u8>)], what: &str) {
    let names = |files: &[(String, Vec<u8>)]| files.iter().map(|f| f.0.clone()).collect::<Vec<_>>();
    assert_eq!(names(got), names(expected), "{what}: the same files");
    for ((name, a), (_, b)) in got.iter().zip(expected) {
        assert!(a == b, "{what}: {name} differs from the uninterrupted run's");
    }
}

fn checkpoint_files(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(Checkpoints::dir_for(dir)).map(|d| d.map(|e| e.unwrap().path()).collect()).unwrap_or_default();
    files.retain(|p| p.extension().is_some_and(|e| e == "ckpt"));
    files.sort();
    files
}

/// Run only by [`a_run_killed_at_any_moment_resumes_to_the_uninterrupted_outputs`] (in a child
/// process that it kills): the run into `AVALANCHE_RESUME_OUT`, a checkpoint every 0.2 s.
#[test]
#[ignore = "a helper process of the kill-and-resume test"]
fn resume_child() {
    let Some(out) = std::env::var_os("AVALANCHE_RESUME_OUT") else {
        return;
    };
    let l = scenario();
    let r = run(&l, &with_checkpoints(Path::new(&out), Some(Duration::from_millis(200)), false)).unwrap();
    write_outputs(Path::new(&out), &l, &r).unwrap();
}

#[test]
fn a_run_killed_at_any_moment_resumes_to_the_uninterrupted_outputs() {
    let l = scenario();
    let reference = scratch("resume_reference");
    let r = run(&l, &cpu_run()).unwrap();
    assert!(
        r.summary.stop_time_s.is_some() && r.summary.deposited > 1000,
        "the run comes to rest: {} {} {}",
        r.summary.stop_reason,
        r.summary.wall_time_s,
        r.summary.deposited
    );
    write_outputs(&reference, &l, &r).unwrap();
    let expected = outputs(&reference);
    for trial in 0..2u64 {
        let out = scratch(&format!("resume_{trial}"));
        let mut child =
            crate::common::helper_process("checkpoint::resume_child", "AVALANCHE_RESUME_OUT", &out).stdout(std::process::Stdio::null()).spawn().unwrap();
        let started = std::time::Instant::now();
        while checkpoint_files(&out).len() < 1 + trial as usize && started.elapsed().as_secs() < 120 {
            std::thread::sleep(Duration::from_millis(5));
        }
        // SIGKILL between checkpoints, at a different moment each trial.
        std::thread::sleep(Duration::from_millis(70 + 110 * trial));
        assert!(child.try_wait().unwrap().is_none(), "trial {trial}: the run ended before it was killed");
        child.kill().unwrap();
        child.wait().unwrap();
        let left = checkpoint_files(&out);
        assert!(!left.is_empty() && !out.join("summary.json").exists(), "trial {trial}: killed mid-run, checkpoints {left:?}");
        let resumed = run(&l, &with_checkpoints(&out, Some(Duration::from_millis(200)), true)).unwrap();
        assert!(!resumed.summary.warnings.iter().any(|w| w.contains("checkpoint")), "{:?}", resumed.summary.warnings);
        write_outputs(&out, &l, &resumed).unwrap();
        avalanche_run::scenario::checkpoint::finish(&Checkpoints { dir: Checkpoints::dir_for(&out), every: None, resume: true }, false);
        assert!(!Checkpoints::dir_for(&out).exists(), "a finished run's checkpoints are removed");
        assert_same(&outputs(&out), &expected, &format!("trial {trial}"));
    }
}

/// A short run that leaves its two newest checkpoints (one every chunk) in `dir`.
fn checkpointed(dir: &Path) -> Vec<PathBuf> {
    let mut l = scenario();
    l.scenario.duration = 1.0;
    l.scenario.outputs.time_steps = vec![0.5];
    run(&l, &with_checkpoints(dir, Some(Duration::ZERO), false)).unwrap();
    let files = checkpoint_files(dir);
    assert_eq!(files.len(), 2, "the two newest are kept: {files:?}");
    files
}

fn resume(l: &LoadedScenario, dir: &Path) -> Result<avalanche_run::scenario::Summary, String> {
    run(l, &with_checkpoints(dir, None, true)).map(|r| r.summary).map_err(|e| e.to_string())
}

#[test]
fn damaged_or_foreign_checkpoints_are_refused_whole() {
    let dir = scratch("checkpoint_refusals");
    let files = checkpointed(&dir);
    let (older, newer) = (&files[0], &files[1]);
    let mut l = scenario();
    l.scenario.duration = 1.0;
    l.scenario.outputs.time_steps = vec![0.5];
    // A flipped byte in the newer: the older stands in, and the summary says why.
    let good = std::fs::read(newer).unwrap();
    let mut flipped = good.clone();
    let at = flipped.len() / 2;
    flipped[at] ^= 0x40;
    std::fs::write(newer, &flipped).unwrap();
    let r = resume(&l, &dir).unwrap();
    let warning = r.warnings.iter().find(|w| w.contains("checkpoint refused")).expect("a warning for the refused checkpoint");
    assert!(warning.contains(&newer.display().to_string()) && warning.contains("checksum"), "{warning}");
    // Both damaged: an error naming each, nothing run.
    std::fs::write(older, &std::fs::read(older).unwrap()[..100]).unwrap();
    let err = resume(&l, &dir).unwrap_err();
    assert!(err.contains("no good checkpoint") && err.contains("checksum") && err.contains("truncated"), "{err}");
    assert!(err.contains(&older.display().to_string()) && err.contains(&newer.display().to_string()), "{err}");
    // Not a checkpoint at all.
    std::fs::write(newer, b"{\"t\": 1}").unwrap();
    std::fs::remove_file(older).unwrap();
    let err = resume(&l, &dir).unwrap_err();
    assert!(err.contains("not a checkpoint"), "{err}");
    // Another scenario's checkpoint (the friction changed): refused, not half-loaded.
    std::fs::write(newer, &good).unwrap();
    let mut other = scenario();
    other.scenario.duration = 1.0;
    other.scenario.outputs.time_steps = vec![0.5];
    other.scenario.friction = Some(avalanche_run::scenario::file::FrictionSpec::Coulomb { mu: 0.3 });
    let other = LoadedScenario::from_scenario(other.scenario, Path::new(SAMPLE)).unwrap();
    let err = resume(&other, &dir).unwrap_err();
    assert!(err.contains("written for another scenario") && err.contains(&newer.display().to_string()), "{err}");
    // The good one still resumes.
    assert!(!resume(&l, &dir).unwrap().warnings.iter().any(|w| w.contains("checkpoint")));
    // No checkpoint: a clear error.
    let err = resume(&l, &scratch("checkpoint_none")).unwrap_err();
    assert!(err.contains("no checkpoint here"), "{err}");
}

/// On the GPU path: a run stopped as Ctrl-C stops it leaves a checkpoint of the moment it
/// stopped, and the resumed run ends as the uninterrupted one.
#[test]
fn an_interrupted_gpu_run_resumes_to_the_uninterrupted_outputs() {
    use std::sync::atomic::Ordering;
    let mut l = scenario();
    l.scenario.duration = 2.0;
    l.scenario.outputs.time_steps = vec![1.5];
    let gpu = || RunOptions { backend: avalanche_run::scenario::Backend::Gpu, ..cpu_run() };
    let reference = scratch("resume_gpu_reference");
    write_outputs(&reference, &l, &run(&l, &gpu()).unwrap()).unwrap();
    let out = scratch("resume_gpu");
    let opts = RunOptions { backend: avalanche_run::scenario::Backend::Gpu, ..with_checkpoints(&out, Some(Duration::from_millis(100)), false) };
    let stop = opts.stop.clone();
    let watch = out.clone();
    let interrupter = std::thread::spawn(move || {
        while checkpoint_files(&watch).is_empty() {
            std::thread::sleep(Duration::from_millis(5));
        }
        stop.store(true, Ordering::Relaxed);
    });
    let stopped = run(&l, &opts).unwrap();
    interrupter.join().unwrap();
    assert_eq!(stopped.summary.stop_reason, avalanche_run::scenario::run::INTERRUPTED);
    assert!(stopped.summary.simulated_time_s < 1.5, "stopped at {} s", stopped.summary.simulated_time_s);
    let resumed = run(&l, &RunOptions { backend: avalanche_run::scenario::Backend::Gpu, ..with_checkpoints(&out, None, true) }).unwrap();
    write_outputs(&out, &l, &resumed).unwrap();
    assert_same(&outputs(&out), &outputs(&reference), "GPU");
}
