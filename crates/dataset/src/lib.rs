//! The data every stage shares: image and pair ids, world and relative
//! poses, bearings, camera models, and the dataset folder format
//! (README.md, "The dataset format") through which rendered and real recordings enter the
//! pipeline alike.
//!
//! Frames follow docs/design.md §1: robot/camera x forward, y left, z up; azimuth
//! counter-clockwise seen from above; relative pose `(theta, phi)` of image j
//! in image i's frame.
//!
//! ```
//! use dataset::{CameraModel, Equirectangular, RelativePose, WorldPose};
//!
//! let camera = CameraModel::Equirectangular(
//!     Equirectangular::centred(1024, 256, 40f64.to_radians(), -40f64.to_radians()).unwrap(),
//! );
//! let bearing = camera.pixel_to_bearing(512.0, 127.5);
//! assert!(bearing.azimuth_rad().abs() < 1e-12); // the centre column looks forward
//!
//! let i = WorldPose { x_m: 0.0, y_m: 0.0, psi_rad: 0.0 };
//! let j = WorldPose { x_m: 0.0, y_m: 2.0, psi_rad: 0.5 };
//! let pose = RelativePose::from_world(&i, &j);
//! assert!((pose.phi_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
//! ```

pub mod camera;
pub mod format;
pub mod geometry;
pub mod ids;
pub mod import;

pub use camera::{
    AzimuthDirection, CalibrationError, CameraError, CameraModel, Equirectangular, MirrorAxis,
    Omnidirectional, PanoramaView, Pinhole,
};
pub use format::{
    CameraDescription, Dataset, DatasetDescription, DatasetError, EquirectangularDescription,
    IMAGE_TABLE_COLUMNS, ImageRecord, OcamcalibDescription, PanoramaDescription,
    PinholeDescription, Run, RunRole, TrainingSource, inside_folder, write_atomic,
    write_description,
};
pub use geometry::{Bearing, BearingPair, RelativePose, WorldPose, wrap_angle};
pub use ids::{ImageId, PairId};
