//! `avalanche-run`'s library: headless scenarios (a terrain, release areas and coefficients from a
//! RON file in; runout figures, a summary and maps out) and the simulation benchmark. The
//! program in `main.rs` is its command line.

pub mod atomic;
pub mod bench;
pub mod gis;
pub mod scenario;
