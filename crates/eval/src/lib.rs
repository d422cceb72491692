//! The main job of the project: the chapter's whole experiment from one
//! configuration file — dataset, features, matching, LUT training, the four
//! similarity measures and their evaluation — plus small commands for
//! people who want one piece (`pose`, `fabmap`).
//!
//! This crate is the edge of the pipeline: it owns configuration files,
//! caches, progress bars and reports; the stage crates do the work.

pub mod cache;
pub mod checks;
pub mod commands;
pub mod config;
pub mod measures;
pub mod pipeline;
pub mod progress;
pub mod report;
pub mod stages;
pub mod sweep;
