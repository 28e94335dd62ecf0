//! Batches of runs: variations and sweeps into folders and `summary.csv`, repeatability, and
//! sharding and merging.

use std::path::{Path, PathBuf};

use avalanche_run::scenario::Scenario;
use avalanche_run::scenario::batch::{Probability, jobs, merge, parse_shard, run_folders, run_jobs, shard};
use avalanche_run::scenario::file::Sweep;

use crate::common::{cpu_run, scratch};

/// The sample incline with a 2 × 2 sweep of μ and release depth, written beside its copy.
fn sweep_file(dir: &Path) -> PathBuf {
    let mut s = Scenario::read(Path::new("assets/scenarios/incline.ron")).unwrap();
    s.duration = 8.0;
    s.sweep = Sweep { mu: vec![0.3, 0.35], depth: vec![1.0, 2.0], ..Default::default() };
    let file = dir.join("sweep.ron");
    std::fs::write(&file, ron::ser::to_string_pretty(&s, Default::default()).unwrap()).unwrap();
    file
}

/// Every file under `dir` (relative path → bytes), `summary.json` without its wall time.
fn files(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
                continue;
            }
            let mut bytes = std::fs::read(&p).unwrap();
            if p.file_name().unwrap() == "summary.json" {
                let mut v: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
                v.as_object_mut().unwrap().remove("wall_time_s");
                bytes = v.to_string().into_bytes();
            }
            out.push((p.strip_prefix(dir).unwrap().to_path_buf(), bytes));
        }
    }
    out.sort();
    out
}

#[test]
fn a_sweep_runs_into_folders_and_a_table_repeatably_and_sharded_alike() {
    let dir = scratch("batch_sweep");
    let file = sweep_file(&dir);
    let all = jobs(&file).unwrap();
    let names: Vec<&str> = all.iter().map(|j| j.name.as_str()).collect();
    assert_eq!(names, ["mu0.3_depth1", "mu0.3_depth2", "mu0.35_depth1", "mu0.35_depth2"]);

    // The whole batch.
    let whole = dir.join("whole");
    let folders = run_jobs(&all, &whole, &cpu_run()).unwrap();
    assert_eq!(merge(&folders, &whole, Probability::default()).unwrap(), 4);
    let csv = std::fs::read_to_string(whole.join("summary.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows.len(), 5, "{csv}");
    assert!(rows[0].starts_with("index,run,backend,friction_law,mu,"));
    for (k, name) in names.iter().enumerate() {
        assert!(rows[k + 1].starts_with(&format!("{k},{name},Cpu,Coulomb,")), "{}", rows[k + 1]);
        assert!(whole.join(name).join("peak_pressure.tif").is_file());
    }
    // The values are the variations': μ in its column, twice the mass for twice the depth.
    let col = |row: &str, name: &str| -> f64 {
        let i = rows[0].split(',').position(|c| c == name).unwrap();
        row.split(',').nth(i).unwrap().parse().unwrap()
    };
    assert!((col(rows[3], "mu") - 0.35).abs() < 1e-6);
    assert!((col(rows[2], "mass_released_kg") / col(rows[1], "mass_released_kg") - 2.0).abs() < 0.05);
    // A probability map: every run's peak pressure exceeds 1 kPa somewhere; shares are k/4.
    let (_, p) = avalanche_run::gis::read_dem(&whole.join("probability_pressure.tif")).unwrap();
    assert!(p.heights.contains(&1.0) && p.heights.iter().all(|&v| v.is_nan() || [0.0, 0.25, 0.5, 0.75, 1.0].contains(&v)));

    // Repeated: the same files (the summaries' wall time aside).
    let again = dir.join("again");
    let folders = run_jobs(&all, &again, &cpu_run()).unwrap();
    merge(&folders, &again, Probability::default()).unwrap();
    assert!(files(&whole) == files(&again), "a repeated batch writes the same files");

    // As two shards into one folder, then merged.
    let sharded = dir.join("sharded");
    for i in 1..=2 {
        let part = shard(jobs(&file).unwrap(), parse_shard(&format!("{i}/2")).unwrap());
        assert_eq!(part.len(), 2);
        run_jobs(&part, &sharded, &cpu_run()).unwrap();
    }
    let merged = dir.join("merged");
    merge(&run_folders(std::slice::from_ref(&sharded)).unwrap(), &merged, Probability::default()).unwrap();
    for name in ["summary.csv", "probability_pressure.tif", "probability_thickness.asc"] {
        assert_eq!(std::fs::read(merged.join(name)).unwrap(), std::fs::read(whole.join(name)).unwrap(), "{name}");
    }
    // Merging a run twice is refused.
    let twice = [sharded.join(names[0]), sharded.join(names[0])];
    assert!(merge(&twice, &dir.join("twice"), Probability::default()).unwrap_err().to_string().contains("merge each run once"));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn bad_batches_are_refused() {
    for bad in ["0/2", "3/2", "1-2", "x/2"] {
        assert!(parse_shard(bad).is_err(), "{bad}");
    }
    let dir = scratch("batch_bad");
    let mut s = Scenario::read(Path::new("assets/scenarios/incline.ron")).unwrap();
    s.sweep = Sweep { xi: vec![1000.0, 2000.0], ..Default::default() };
    let file = dir.join("xi.ron");
    std::fs::write(&file, ron::ser::to_string_pretty(&s, Default::default()).unwrap()).unwrap();
    let e = jobs(&file).unwrap_err().to_string();
    assert!(e.contains("xi.ron") && e.contains("variations[0].xi") && e.contains("Voellmy"), "{e}");
    assert!(jobs(&scratch("batch_empty")).unwrap_err().to_string().contains("no scenario"));
    let _ = std::fs::remove_dir_all(dir);
}

/// `--resume` on a batch: a run whose outputs are written is not run again, the run that was
/// interrupted continues from its checkpoint, one never started starts; the batch then holds
/// what it would have held uninterrupted.
#[test]
fn a_resumed_batch_skips_finished_runs_and_continues_the_interrupted_one() {
    use avalanche_run::scenario::{Checkpoints, RunOptions};
    use std::sync::atomic::Ordering;
    let dir = scratch("batch_resume");
    let mut s = Scenario::read(Path::new("assets/scenarios/incline.ron")).unwrap();
    s.duration = 8.0;
    s.sweep = Sweep { mu: vec![0.3, 0.35, 0.4], ..Default::default() };
    let file = dir.join("sweep.ron");
    std::fs::write(&file, ron::ser::to_string_pretty(&s, Default::default()).unwrap()).unwrap();
    let all = jobs(&file).unwrap();
    let whole = dir.join("whole");
    run_jobs(&all, &whole, &cpu_run()).unwrap();

    let out = dir.join("resumed");
    let checkpoints = |resume| Some(Checkpoints { dir: out.clone(), every: Some(std::time::Duration::ZERO), resume });
    let opts = RunOptions { checkpoints: checkpoints(false), ..cpu_run() };
    // Ctrl-C once the second run has written a checkpoint.
    let (stop, watch) = (opts.stop.clone(), Checkpoints::dir_for(&out.join(&all[1].name)));
    let interrupter = std::thread::spawn(move || {
        while !std::fs::read_dir(&watch).is_ok_and(|mut d| d.next().is_some()) {
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        stop.store(true, Ordering::Relaxed);
    });
    let folders = run_jobs(&all, &out, &opts).unwrap();
    interrupter.join().unwrap();
    assert_eq!(folders.len(), 2, "the batch stops after the interrupted run");
    let first = std::fs::read(out.join(&all[0].name).join("summary.json")).unwrap();
    let interrupted: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join(&all[1].name).join("summary.json")).unwrap()).unwrap();
    assert_eq!(interrupted["stop_reason"], "interrupted");

    let folders = run_jobs(&all, &out, &RunOptions { checkpoints: checkpoints(true), ..cpu_run() }).unwrap();
    assert_eq!(folders.len(), 3);
    // The finished run was not run again: its summary, wall time included, is as it was.
    assert_eq!(std::fs::read(out.join(&all[0].name).join("summary.json")).unwrap(), first);
    assert_eq!(files(&out), files(&whole), "the resumed batch's folders are the uninterrupted batch's");
}

/// A resumed batch runs in the folder it resumes: `--out` may name that folder (by another
/// spelling too) or be left out; another folder is refused, naming both.
#[test]
fn a_resumed_batch_runs_in_its_own_folder() {
    use avalanche_run::scenario::batch::resume_folder;
    let dir = scratch("batch_resume_folder");
    let resume = dir.join("runs");
    std::fs::create_dir_all(&resume).unwrap();
    assert_eq!(resume_folder(&resume, None).unwrap(), resume);
    assert_eq!(resume_folder(&resume, Some(&dir.join("runs/../runs"))).unwrap(), resume);
    let err = resume_folder(&resume, Some(&dir.join("elsewhere"))).unwrap_err();
    assert!(err.contains("elsewhere") && err.contains("runs"), "{err}");
}
