//! Synthetic homes for view-based mapping: seeded floor plans with open
//! doors and furniture, procedural and photographic textures, robot runs
//! along smooth collision-free tours, people, moved objects and lighting
//! changes, and a fast deterministic panoramic renderer (`docs/homes.md`).
//!
//! The chapter's real recordings (Almere, Spaan, Biron; chapter §4.4.2 and
//! its Appendix A: 5147 images in three homes, the training set Almere 1 in
//! the home of Almere 4 "following a different path and under lower dynamic
//! conditions", §4.4.3) are not public; this crate stands in for them. No
//! equation of the chapter is implemented here. It does no file I/O: the
//! caller writes the dataset folder and caches it by
//! [`HomesimConfig::stable_hash`] and [`GENERATOR_VERSION`]. `examples/preview.rs` writes sample
//! panoramas and floor plans to a folder for looking at them.
//!
//! * Input: a [`HomesimConfig`] (its `Default` is the chapter's scale: three
//!   evaluation runs "almere4", "spaan1", "biron1" with 5147 images and the
//!   training run "almere1"; presets [`HomesimConfig::quick`] and
//!   [`HomesimConfig::tiny`]).
//! * Output: a [`Scenario`]: [`Scenario::homes`] (rooms, walls, doors,
//!   windows, furniture), [`Scenario::runs`] (per image: time, true and
//!   recorded [`dataset::WorldPose`], room), [`Scenario::camera`] and
//!   [`Scenario::render`], an 8-bit grey equirectangular panorama that is a
//!   pure function of the scenario (render images in parallel in any order);
//!   [`draw_floor_plan`] draws a home with trajectories.
//!
//! Frames follow docs/design.md §1: world x, y on the floor, z up; the camera looks
//! along the robot's heading ψ at the centre column, azimuth falling with the
//! column ([`dataset::Equirectangular::centred`]), so the renderer and the
//! camera model agree by construction.
//!
//! Generation, in order: per home (seed, home index) a hallway along the long
//! side with the other rooms on both sides, doors to the hallway and some
//! between neighbours, the fittings (door frames and leaves, skirting,
//! switches, sockets: `trim.rs`), windows with sills, curtains and
//! radiators, pictures, ceiling lamps, furniture built from parts with the
//! clutter on it (`furnish.rs`); per run (seed, run index) some movable
//! furniture moved, tours (depth-first through the doors, repeated until the
//! run is long enough), people's walks, the lighting. Every random stream is
//! derived from the config seed and the item's indices, so nothing depends
//! on order of evaluation or thread count. No texture seed or photo crop
//! appears in two homes unless `shared_fraction` asks for it.
//! `docs/homes.md` describes the homes, the light and the realism checks.
//!
//! Departures from the text, all documented next to the code: the tour
//! "spline" is a constrained smoothing of the A* grid path through the
//! waypoints (it keeps the clearance), with stops and turns on the spot at
//! sharp waypoints; people are boxes and step through the robot rather than
//! enclosing the camera; everything is an axis-aligned box (pictures and
//! windows are thin boxes on walls, a chair is seven boxes).
//!
//! ```
//! use homesim::{HomesimConfig, Scenario};
//!
//! let mut config = HomesimConfig::tiny();
//! config.runs.truncate(1);
//! config.runs[0].images = Some(2);
//! let scenario = Scenario::generate(&config).unwrap();
//! let run = &scenario.runs()[0];
//! assert_eq!(run.images.len(), 2);
//! let image = scenario.render(0, 1);
//! assert_eq!(image.dimensions(), (256, 64));
//! ```

mod config;
mod floorplan;
mod furnish;
mod home;
mod path;
mod render;
mod scenario;
mod scene;
mod text;
mod texture;
mod trim;
mod unrelated;

/// Version of what the generator makes of a config (homes, runs, rendered
/// images). Bump it with every change that alters the output for an
/// unchanged config, so that caches keyed on it (the main job's rendered
/// dataset) are rebuilt; `tests/fingerprint.rs` fails until the version and
/// the stored fingerprint of a tiny fixture agree with the code.
pub const GENERATOR_VERSION: u32 = 4;

pub use config::{CameraConfig, GroundTruthNoise, HomeSpec, HomesimConfig, RenderConfig, RunSpec};
pub use floorplan::{FLOOR_PLAN_PX_PER_M, draw_floor_plan};
pub use home::{DOOR_WIDTH_M, Door, Furniture, FurnitureKind, Home, Room, RoomKind, WALL_HEIGHT_M};
pub use scenario::{Marker, Scenario, Shot, SimRun};
pub use scene::Rect;
pub use unrelated::unrelated_panorama;

/// Why a scenario could not be made.
#[derive(Debug, thiserror::Error)]
pub enum HomesimError {
    /// A config value is invalid.
    #[error("config field {field} = {value}: expected {expected}")]
    InvalidConfig {
        /// Path of the field, e.g. `runs[1].home`.
        field: String,
        /// The offending value.
        value: String,
        /// What was expected.
        expected: &'static str,
    },
    /// A config value is outside its range.
    #[error("config field {field} = {value}: expected a finite value in [{min}, {max}]")]
    OutOfRange {
        /// Path of the field, e.g. `camera.height_m`.
        field: String,
        /// The offending value.
        value: String,
        /// Smallest allowed value.
        min: f64,
        /// Largest allowed value.
        max: f64,
    },
    /// The camera parameters were refused.
    #[error("camera: {0}")]
    Camera(#[from] dataset::CameraError),
    /// A home or run could not be generated.
    #[error("home {home}: {reason}")]
    Generation {
        /// Name of the home.
        home: String,
        /// What failed.
        reason: String,
    },
    /// A texture could not be made.
    #[error("texture {what}: {message}")]
    Texture {
        /// Which texture.
        what: String,
        /// The decoder's message.
        message: String,
    },
    /// An index is out of range.
    #[error("{what} index {index} out of range (there are {len})")]
    IndexOutOfRange {
        /// What was indexed.
        what: &'static str,
        /// The index given.
        index: usize,
        /// How many there are.
        len: usize,
    },
}
