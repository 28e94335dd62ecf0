//! Headless scenarios: a terrain, release areas and coefficients from a RON file in; runout
//! figures, a summary and deposit and peak-speed maps out. Run them with the `avalanche-run`
//! program, on the GPU pipeline or (`--cpu`) the CPU oracle.

pub mod avaframe;
pub mod batch;
pub mod checkpoint;
pub mod file;
pub mod load;
pub mod maps;
pub mod outputs;
pub mod rasters;
pub mod run;
pub mod thalweg;

pub use checkpoint::Checkpoints;
pub use file::{Scenario, ScenarioError};
pub use load::LoadedScenario;
pub use outputs::write_outputs;
pub use run::{Backend, Progress, RunOptions, RunResult, Summary, run};
