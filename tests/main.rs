//! The integration tests: one binary, a module per capability. GPU tests run on whatever Vulkan
//! adapter is present (Mesa's lavapipe in CI).

mod common;

mod app;
mod bad_input;
mod baking;
mod batch;
mod checkpoint;
mod coupling;
mod cpu_lists;
mod debug;
mod depth;
mod edges;
mod events;
mod faults;
mod flow_depth;
mod fuzz;
mod gis;
mod gpu_grid;
mod gpu_scan;
mod gpu_step;
mod granular;
mod grid;
#[cfg(feature = "rapier")]
mod ice;
mod mesher;
mod physics;
mod presets;
mod render;
mod scenario;
mod shaders;
mod similarity;
mod slots;
mod soak;
mod terrain;
mod triggers;
#[cfg(feature = "ui")]
mod ui;
