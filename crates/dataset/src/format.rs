//! The dataset folder format (README.md, "The dataset format"), shared by rendered and real
//! recordings.
//!
//! A dataset is a folder holding
//!
//! * `dataset.toml`: the name, the camera model and its parameters, and the
//!   list of runs;
//! * an image table (CSV, `images.csv` unless `image_table` says otherwise)
//!   with the columns `image` (path relative to the folder), `run`, `home`,
//!   `room` (optional column, may be empty), `t` (seconds), `x`, `y`
//!   (metres) and `psi` (radians), in any column order;
//! * the image files (PNG or JPEG).
//!
//! ```toml
//! name = "my-robot"
//!
//! [camera]
//! model = "equirectangular"
//! width = 1024
//! height = 256
//! elevation_top_deg = 40.0       # top edge of the first row
//! elevation_bottom_deg = -40.0   # bottom edge of the last row
//! azimuth_centre_column_deg = 0.0  # or azimuth_first_column_deg
//! azimuth_direction = "decreasing" # azimuth falls as the column grows
//! offset_m = [0.0, 0.0]            # optional: camera (forward, left) of the rotation axis
//!
//! [[runs]]
//! name = "kitchen-1"
//! home = "flat-a"
//! role = "evaluation"   # or "training"
//! ```
//!
//! Other cameras (`model = "pinhole"`, `model = "ocamcalib"`) and reading a
//! full-sphere panorama as a band (`[camera.panorama]`) are described in
//! README.md, "Camera models".
//!
//! Image ids are the rows of the table, from 0, in the table's order; within
//! a run the timestamps must not decrease (the FAB-MAP protocol is
//! sequential), and a file appears at most once per run (it may appear in
//! two runs). Paths stay inside the folder. Columns the format does not
//! know are listed in [`Dataset::ignored_columns`]. Loading validates
//! everything and names the file, the line and the field of the first
//! problem it finds.

use std::collections::HashMap;
use std::fs;
use std::io::Write;
use std::path::Component;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::camera::{
    AzimuthDirection, CameraError, CameraModel, Equirectangular, MirrorAxis, Omnidirectional,
    PanoramaView, Pinhole,
};
use crate::geometry::WorldPose;
use crate::ids::ImageId;

/// The file name of a dataset's description.
pub const DATASET_TOML: &str = "dataset.toml";
/// The default file name of a dataset's image table.
pub const DEFAULT_IMAGE_TABLE: &str = "images.csv";

/// What a run is used for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RunRole {
    /// A run whose pairs are evaluated.
    Evaluation,
    /// A run used only to learn (the LUT, the FAB-MAP vocabulary and tree, `c`).
    Training,
}

/// One drive of the robot through one home.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Run {
    /// Unique name of the run.
    pub name: String,
    /// Name of the home the run drives through.
    pub home: String,
    /// Evaluation or training.
    pub role: RunRole,
}

/// One row of the image table.
#[derive(Clone, Debug, PartialEq)]
pub struct ImageRecord {
    /// Path of the image file, relative to the dataset folder.
    pub path: String,
    /// Index into [`Dataset::runs`].
    pub run: usize,
    /// Room name, if the table gives one.
    pub room: Option<String>,
    /// Timestamp, seconds.
    pub t_s: f64,
    /// Ground-truth pose of the robot's rotation axis in its home's world frame.
    pub pose: WorldPose,
}

/// A loaded and validated dataset.
#[derive(Clone, Debug, PartialEq)]
pub struct Dataset {
    /// The folder the dataset was loaded from.
    pub root: PathBuf,
    /// The image table's path (errors about an image name its line there).
    pub image_table: PathBuf,
    /// The dataset's name.
    pub name: String,
    /// The camera model of the images as the measures see them: the image
    /// files' camera, or the panorama they are read as
    /// (`[camera.panorama]`).
    pub camera: CameraModel,
    /// The camera model of the image files.
    pub file_camera: CameraModel,
    /// The resampling from the files to the panorama, when there is one.
    pub view: Option<Arc<PanoramaView>>,
    /// What identifies the camera: the description in `dataset.toml` and
    /// the content of the files it names (calibration, mask). Caches of
    /// anything computed from the images include it.
    pub camera_identity: Vec<u8>,
    /// Columns of the image table that the format does not know (ignored).
    pub ignored_columns: Vec<String>,
    /// Datasets whose training runs were added ([`Dataset::with_training_from`]):
    /// where their images are and how they are read.
    pub training_sources: Vec<TrainingSource>,
    /// Offset of the camera from the robot's rotation axis, metres (forward, left).
    pub camera_offset_m: [f64; 2],
    /// The runs, in the order of `dataset.toml`.
    pub runs: Vec<Run>,
    /// The images, in the order of the table; `ImageId(k)` is `images[k]`.
    pub images: Vec<ImageRecord>,
}

/// The images a dataset took from another dataset's training runs
/// ([`Dataset::with_training_from`]): ids `first_image..` up to the next
/// source's first (or the end).
#[derive(Clone, Debug, PartialEq)]
pub struct TrainingSource {
    /// The first image id of this source.
    pub first_image: usize,
    /// The other dataset's folder.
    pub root: PathBuf,
    /// Its image table (errors about its images name their line there).
    pub image_table: PathBuf,
    /// The line of each of its images in that table.
    pub lines: Vec<u64>,
    /// Its files' camera.
    pub file_camera: CameraModel,
    /// Its resampling to the panorama, if any.
    pub view: Option<Arc<PanoramaView>>,
    /// What identifies its camera for caches.
    pub camera_identity: Vec<u8>,
    /// Its camera's offset from the rotation axis, metres (forward, left).
    pub camera_offset_m: [f64; 2],
}

/// The description of a dataset as `dataset.toml` holds it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetDescription {
    /// The dataset's name.
    pub name: String,
    /// The image table's file name, relative to the folder.
    #[serde(default = "default_image_table")]
    pub image_table: String,
    /// The camera model.
    pub camera: CameraDescription,
    /// The runs.
    pub runs: Vec<Run>,
}

fn default_image_table() -> String {
    DEFAULT_IMAGE_TABLE.to_string()
}

/// The `[camera]` table of `dataset.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "lowercase")]
pub enum CameraDescription {
    /// An equirectangular panorama.
    Equirectangular(EquirectangularDescription),
    /// A pinhole camera with radial distortion.
    Pinhole(PinholeDescription),
    /// An omnidirectional camera calibrated with OCamCalib.
    Ocamcalib(OcamcalibDescription),
}

/// The `[camera.panorama]` table: the panorama the measures read the
/// images as. It is centred (its centre column looks along the robot's x
/// axis) and azimuth falls with the column, like the synthetic homes'.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PanoramaDescription {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Elevation of the top edge of the first row, degrees.
    pub elevation_top_deg: f64,
    /// Elevation of the bottom edge of the last row, degrees.
    pub elevation_bottom_deg: f64,
}

impl PanoramaDescription {
    fn to_model(&self) -> Result<Equirectangular, DescriptionError> {
        Equirectangular::centred(
            self.width,
            self.height,
            self.elevation_top_deg.to_radians(),
            self.elevation_bottom_deg.to_radians(),
        )
        .map_err(DescriptionError::Panorama)
    }
}

/// Parameters of an equirectangular camera in `dataset.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EquirectangularDescription {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Elevation of the top edge of the first row, degrees.
    pub elevation_top_deg: f64,
    /// Elevation of the bottom edge of the last row, degrees.
    pub elevation_bottom_deg: f64,
    /// Azimuth of the centre of column 0, degrees (give this or the next).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub azimuth_first_column_deg: Option<f64>,
    /// Azimuth of the centre column (`u = width / 2`), degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub azimuth_centre_column_deg: Option<f64>,
    /// Whether azimuth grows or falls with the column.
    pub azimuth_direction: AzimuthDirection,
    /// Camera position relative to the rotation axis, metres (forward, left).
    #[serde(default)]
    pub offset_m: [f64; 2],
    /// The band the measures read (e.g. ±40° of a full-sphere panorama).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub panorama: Option<PanoramaDescription>,
}

/// Parameters of a pinhole camera in `dataset.toml` (OpenCV's intrinsics;
/// the optical axis horizontal).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PinholeDescription {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Focal length along the columns, pixels.
    pub fx: f64,
    /// Focal length along the rows, pixels.
    pub fy: f64,
    /// Principal point's column, pixels.
    pub cx: f64,
    /// Principal point's row, pixels.
    pub cy: f64,
    /// Radial distortion, second order (OpenCV's k1; default 0).
    #[serde(default)]
    pub k1: f64,
    /// Radial distortion, fourth order (OpenCV's k2; default 0).
    #[serde(default)]
    pub k2: f64,
    /// Azimuth of the optical axis in the robot frame, degrees (0: forward).
    #[serde(default)]
    pub yaw_deg: f64,
    /// Elevation of the optical axis, degrees (0: horizontal; negative:
    /// looking down).
    #[serde(default)]
    pub pitch_deg: f64,
    /// Camera position relative to the rotation axis, metres (forward, left).
    #[serde(default)]
    pub offset_m: [f64; 2],
}

/// Parameters of an OCamCalib camera in `dataset.toml`. Its images are
/// always unwarped to a panorama.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OcamcalibDescription {
    /// OCamCalib's `calib_results.txt`, relative to the dataset folder.
    pub calibration: String,
    /// Which way the calibration's z axis points on the robot (default up:
    /// a camera looking up into its mirror).
    #[serde(default)]
    pub axis: MirrorAxis,
    /// Azimuth, in the robot frame, of the calibration's x axis (the
    /// image's row direction), degrees.
    #[serde(default)]
    pub yaw_deg: f64,
    /// An image of the mirror's mask (non-zero where the mirror shows the
    /// scene), relative to the dataset folder.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mask: Option<String>,
    /// Camera position relative to the rotation axis, metres (forward, left).
    #[serde(default)]
    pub offset_m: [f64; 2],
    /// The panorama the images are unwarped to.
    pub panorama: PanoramaDescription,
}

impl EquirectangularDescription {
    /// The description of a camera model (with the azimuth of column 0).
    pub fn from_model(camera: &Equirectangular, offset_m: [f64; 2]) -> Self {
        Self {
            width: camera.width(),
            height: camera.height(),
            elevation_top_deg: camera.elevation_top_rad().to_degrees(),
            elevation_bottom_deg: camera.elevation_bottom_rad().to_degrees(),
            azimuth_first_column_deg: Some(camera.azimuth_column0_rad().to_degrees()),
            azimuth_centre_column_deg: None,
            azimuth_direction: camera.direction(),
            offset_m,
            panorama: None,
        }
    }

    fn to_model(&self) -> Result<Equirectangular, DescriptionError> {
        let sign = match self.azimuth_direction {
            AzimuthDirection::Increasing => 1.0,
            AzimuthDirection::Decreasing => -1.0,
        };
        let column0_deg = match (
            self.azimuth_first_column_deg,
            self.azimuth_centre_column_deg,
        ) {
            (Some(first), None) => first,
            (None, Some(centre)) => centre - sign * 180.0,
            _ => return Err(DescriptionError::AzimuthReference),
        };
        Equirectangular::new(
            self.width,
            self.height,
            self.elevation_top_deg.to_radians(),
            self.elevation_bottom_deg.to_radians(),
            column0_deg.to_radians(),
            self.azimuth_direction,
        )
        .map_err(DescriptionError::Camera)
    }
}

/// A problem in the camera description.
#[derive(Debug, thiserror::Error)]
pub enum DescriptionError {
    /// Neither or both azimuth references were given.
    #[error("give exactly one of azimuth_first_column_deg and azimuth_centre_column_deg")]
    AzimuthReference,
    /// The parameters do not describe a camera.
    #[error(transparent)]
    Camera(CameraError),
    /// The `[camera.panorama]` table does not describe a panorama.
    #[error("panorama: {0}")]
    Panorama(CameraError),
    /// A file the camera names cannot be used.
    #[error("{field}: {path}: {message}")]
    File {
        /// The key naming the file (`calibration`, `mask`).
        field: &'static str,
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The panorama cannot be made from the images.
    #[error("panorama: {0}")]
    View(String),
}

/// Why a dataset could not be loaded or written. Every variant names the file
/// and, where there is one, the line and the field.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// `dataset.toml` is not valid TOML or does not match the schema
    /// (unknown keys and unknown camera models end up here; the message
    /// holds the line and column).
    #[error("{path}: {message}")]
    Toml {
        /// The file.
        path: PathBuf,
        /// What the TOML parser said, with line and column.
        message: String,
    },
    /// The camera parameters are invalid.
    #[error("{path}: field camera: {source}")]
    Camera {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        source: DescriptionError,
    },
    /// A value in `dataset.toml` is invalid.
    #[error("{path}: field {field}: {message}")]
    Description {
        /// The file.
        path: PathBuf,
        /// The field, e.g. `runs[2].name`.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A run of `dataset.toml` has no images in the table.
    #[error("{path}: run {run:?} is listed but the image table has no image of it")]
    EmptyRun {
        /// The file (`dataset.toml`).
        path: PathBuf,
        /// The run's name.
        run: String,
    },
    /// A value in the image table is invalid.
    #[error("{path}:{line}: field {field}: {message}")]
    Table {
        /// The table file.
        path: PathBuf,
        /// The 1-based line in the file (line 1 is the header).
        line: u64,
        /// The column.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// An image file cannot be used.
    #[error("{path}:{line}: field image: {message}")]
    Image {
        /// The table file.
        path: PathBuf,
        /// The 1-based line in the table.
        line: u64,
        /// What is wrong with the image.
        message: String,
    },
}

impl Dataset {
    /// Loads and validates the dataset in `root`.
    ///
    /// Checks the description, every table row (finite values, known runs,
    /// matching homes, a file at most once per run, paths inside the
    /// folder, non-decreasing time within a run), that every listed run has
    /// images, and that every image file exists. Image sizes are checked when an image is read
    /// ([`Dataset::read_image`]).
    pub fn load(root: &Path) -> Result<Self, DatasetError> {
        let toml_path = root.join(DATASET_TOML);
        let text = fs::read_to_string(&toml_path).map_err(|source| DatasetError::Io {
            path: toml_path.clone(),
            source,
        })?;
        let description: DatasetDescription =
            toml::from_str(&text).map_err(|e| DatasetError::Toml {
                path: toml_path.clone(),
                message: e.to_string(),
            })?;
        let camera = CameraSetup::new(root, &description.camera, &text).map_err(|source| {
            DatasetError::Camera {
                path: toml_path.clone(),
                source,
            }
        })?;
        let mut run_index = HashMap::new();
        for (k, run) in description.runs.iter().enumerate() {
            if run.name.is_empty() || run.home.is_empty() {
                return Err(DatasetError::Description {
                    path: toml_path,
                    field: format!("runs[{k}]"),
                    message: "name and home must not be empty".into(),
                });
            }
            if run_index.insert(run.name.clone(), k).is_some() {
                return Err(DatasetError::Description {
                    path: toml_path,
                    field: format!("runs[{k}].name"),
                    message: format!("duplicate run name {:?}", run.name),
                });
            }
        }
        if description.runs.is_empty() {
            return Err(DatasetError::Description {
                path: toml_path,
                field: "runs".into(),
                message: "at least one run is required".into(),
            });
        }
        let table_path = inside_folder(root, &description.image_table).map_err(|message| {
            DatasetError::Description {
                path: toml_path.clone(),
                field: "image_table".into(),
                message,
            }
        })?;
        let (images, ignored_columns) =
            read_table(&table_path, root, &description.runs, &run_index)?;
        for (k, run) in description.runs.iter().enumerate() {
            if !images.iter().any(|image| image.run == k) {
                return Err(DatasetError::EmptyRun {
                    path: toml_path,
                    run: run.name.clone(),
                });
            }
        }
        Ok(Self {
            root: root.to_path_buf(),
            image_table: table_path,
            name: description.name,
            camera: camera.measured,
            file_camera: camera.file,
            view: camera.view.map(Arc::new),
            camera_identity: camera.identity,
            ignored_columns,
            training_sources: Vec::new(),
            camera_offset_m: camera.offset_m,
            runs: description.runs,
            images,
        })
    }

    /// The image ids of one run, in temporal order.
    pub fn run_images(&self, run: usize) -> Vec<ImageId> {
        (0..self.images.len())
            .filter(|&k| self.images[k].run == run)
            .map(|k| ImageId(k as u32))
            .collect()
    }

    /// The image files that belong to a training run and to an evaluation
    /// run (the same file listed twice): what the learned parts of the
    /// measures have seen with its ground truth.
    pub fn files_in_both_roles(&self) -> Vec<PathBuf> {
        let in_role = |role: RunRole| -> std::collections::BTreeSet<PathBuf> {
            (0..self.images.len())
                .filter(|&k| self.runs[self.images[k].run].role == role)
                .map(|k| self.image_file(ImageId(k as u32)))
                .collect()
        };
        in_role(RunRole::Training)
            .intersection(&in_role(RunRole::Evaluation))
            .cloned()
            .collect()
    }

    /// The home of an image.
    pub fn home_of(&self, image: ImageId) -> &str {
        &self.runs[self.images[image.index()].run].home
    }

    /// The world pose of the camera (not the rotation axis) of an image:
    /// the robot pose moved by the camera offset.
    pub fn camera_pose(&self, image: ImageId) -> WorldPose {
        let pose = self.images[image.index()].pose;
        let [forward, left] = self.source_of(image).camera_offset_m;
        let (sin, cos) = pose.psi_rad.sin_cos();
        WorldPose {
            x_m: pose.x_m + cos * forward - sin * left,
            y_m: pose.y_m + sin * forward + cos * left,
            psi_rad: pose.psi_rad,
        }
    }

    /// Reads one image as 8-bit grey (colour images are converted to luma;
    /// 16-bit and float images are refused), checking its size against the
    /// camera model, and resampled to the panorama when the camera has one:
    /// the image the measures see, of size `camera.size()`.
    pub fn read_image(&self, image: ImageId) -> Result<image::GrayImage, DatasetError> {
        let source = self.source_of(image);
        let path = self.image_file(image);
        let bad = |message: String| DatasetError::Image {
            path: source.image_table.to_path_buf(),
            line: source.line,
            message,
        };
        let file_camera = source.file_camera;
        // The header's size first: a wrong (or huge) image is refused
        // before it is decoded.
        let (width, height) = file_camera.size();
        let reader = image::ImageReader::open(&path)
            .and_then(|r| r.with_guessed_format())
            .map_err(|e| bad(format!("{}: {e}", path.display())))?;
        let (found_width, found_height) = reader
            .into_dimensions()
            .map_err(|e| bad(format!("{}: {e}", path.display())))?;
        if (found_width, found_height) != (width, height) {
            return Err(bad(format!(
                "{}: image is {found_width}x{found_height}, the camera model says {width}x{height}",
                path.display()
            )));
        }
        let decoded = image::open(&path).map_err(|e| bad(format!("{}: {e}", path.display())))?;
        let grey = match decoded {
            image::DynamicImage::ImageLuma8(g) => g,
            image::DynamicImage::ImageLumaA8(_)
            | image::DynamicImage::ImageRgb8(_)
            | image::DynamicImage::ImageRgba8(_) => decoded.to_luma8(),
            other => {
                return Err(bad(format!(
                    "{}: unsupported pixel format {:?}; use 8-bit grey or colour",
                    path.display(),
                    other.color()
                )));
            }
        };
        if grey.dimensions() != (width, height) {
            return Err(bad(format!(
                "{}: image is {}x{} once decoded, its header said {width}x{height}",
                path.display(),
                grey.width(),
                grey.height()
            )));
        }
        Ok(match source.view {
            Some(view) => view.apply(&grey),
            None => grey,
        })
    }

    /// The file of an image.
    pub fn image_file(&self, image: ImageId) -> PathBuf {
        self.source_of(image)
            .root
            .join(&self.images[image.index()].path)
    }

    /// What identifies the camera an image was taken with, for caches.
    pub fn camera_identity_of(&self, image: ImageId) -> &[u8] {
        self.source_of(image).camera_identity
    }

    /// Where an image comes from: this dataset's folder, or the dataset
    /// whose training runs were added.
    fn source_of(&self, image: ImageId) -> ImageSourceRef<'_> {
        let k = image.index();
        match self
            .training_sources
            .iter()
            .rev()
            .find(|s| k >= s.first_image)
        {
            Some(source) => ImageSourceRef {
                root: &source.root,
                image_table: &source.image_table,
                line: source.lines[k - source.first_image],
                file_camera: &source.file_camera,
                view: source.view.as_deref(),
                camera_identity: &source.camera_identity,
                camera_offset_m: source.camera_offset_m,
            },
            None => ImageSourceRef {
                root: &self.root,
                image_table: &self.image_table,
                line: k as u64 + 2,
                file_camera: &self.file_camera,
                view: self.view.as_deref(),
                camera_identity: &self.camera_identity,
                camera_offset_m: self.camera_offset_m,
            },
        }
    }

    /// This dataset's evaluation runs with `training`'s training runs in
    /// place of its own: the learned parts of the measures (the LUT, the
    /// same-place model, the RANSAC threshold, the FAB-MAP vocabulary) then
    /// learn from other images than they are evaluated on. The two must
    /// read their images as the same camera. The added runs and homes are
    /// named `<training name>/<run or home>`.
    pub fn with_training_from(self, training: &Dataset) -> Result<Self, DatasetError> {
        if training.camera != self.camera {
            return Err(DatasetError::Description {
                path: training.root.join(DATASET_TOML),
                field: "camera".into(),
                message: format!(
                    "the training dataset's images are read as {}x{} {:?}, the evaluated ones as {}x{} {:?}: the measures need one camera (use [camera.panorama] to read both as the same band)",
                    training.camera.size().0,
                    training.camera.size().1,
                    training.camera,
                    self.camera.size().0,
                    self.camera.size().1,
                    self.camera
                ),
            });
        }
        if !training.training_sources.is_empty() {
            return Err(DatasetError::Description {
                path: training.root.join(DATASET_TOML),
                field: "runs".into(),
                message: "a training dataset cannot itself borrow training runs".into(),
            });
        }
        let mut merged = self;
        // Keep the evaluation runs and their images, in order.
        let kept_runs: Vec<usize> = (0..merged.runs.len())
            .filter(|&r| merged.runs[r].role == RunRole::Evaluation)
            .collect();
        let run_index = |old: usize| kept_runs.iter().position(|&r| r == old);
        merged.images = merged
            .images
            .into_iter()
            .filter_map(|mut image| {
                image.run = run_index(image.run)?;
                Some(image)
            })
            .collect();
        merged.runs = kept_runs.iter().map(|&r| merged.runs[r].clone()).collect();
        if merged.runs.is_empty() {
            return Err(DatasetError::Description {
                path: merged.root.join(DATASET_TOML),
                field: "runs".into(),
                message: "no evaluation run to evaluate".into(),
            });
        }
        let first_image = merged.images.len();
        let mut lines = Vec::new();
        for (r, run) in training.runs.iter().enumerate() {
            if run.role != RunRole::Training {
                continue;
            }
            merged.runs.push(Run {
                name: format!("{}/{}", training.name, run.name),
                home: format!("{}/{}", training.name, run.home),
                role: RunRole::Training,
            });
            let new_run = merged.runs.len() - 1;
            for id in training.run_images(r) {
                let mut image = training.images[id.index()].clone();
                image.run = new_run;
                merged.images.push(image);
                lines.push(id.0 as u64 + 2);
            }
        }
        if lines.is_empty() {
            return Err(DatasetError::Description {
                path: training.root.join(DATASET_TOML),
                field: "runs".into(),
                message: "the training dataset has no training run".into(),
            });
        }
        merged.training_sources.push(TrainingSource {
            first_image,
            root: training.root.clone(),
            image_table: training.image_table.clone(),
            lines,
            file_camera: training.file_camera.clone(),
            view: training.view.clone(),
            camera_identity: training.camera_identity.clone(),
            camera_offset_m: training.camera_offset_m,
        });
        Ok(merged)
    }
}

/// Where one image's file is and how it is read.
struct ImageSourceRef<'a> {
    root: &'a Path,
    image_table: &'a Path,
    line: u64,
    file_camera: &'a CameraModel,
    view: Option<&'a PanoramaView>,
    camera_identity: &'a [u8],
    camera_offset_m: [f64; 2],
}

/// A camera description turned into models: the files' camera, the
/// panorama view if any, and what identifies them for caches.
struct CameraSetup {
    file: CameraModel,
    measured: CameraModel,
    view: Option<PanoramaView>,
    offset_m: [f64; 2],
    identity: Vec<u8>,
}

impl CameraSetup {
    fn new(
        root: &Path,
        description: &CameraDescription,
        toml_text: &str,
    ) -> Result<Self, DescriptionError> {
        let mut identity = toml::to_string(description)
            .unwrap_or_else(|_| toml_text.to_string())
            .into_bytes();
        let (file, panorama, mask, offset_m) = match description {
            CameraDescription::Equirectangular(eq) => (
                CameraModel::Equirectangular(eq.to_model()?),
                eq.panorama.as_ref(),
                None,
                eq.offset_m,
            ),
            CameraDescription::Pinhole(pinhole) => (
                CameraModel::Pinhole(
                    Pinhole::new(
                        pinhole.width,
                        pinhole.height,
                        pinhole.fx,
                        pinhole.fy,
                        pinhole.cx,
                        pinhole.cy,
                        pinhole.k1,
                        pinhole.k2,
                        pinhole.yaw_deg.to_radians(),
                    )
                    .and_then(|camera| camera.with_pitch(pinhole.pitch_deg.to_radians()))
                    .map_err(DescriptionError::Camera)?,
                ),
                None,
                None,
                pinhole.offset_m,
            ),
            CameraDescription::Ocamcalib(ocam) => {
                let path = inside_folder(root, &ocam.calibration).map_err(|message| {
                    DescriptionError::File {
                        field: "calibration",
                        path: root.join(&ocam.calibration),
                        message,
                    }
                })?;
                let file_error = |message: String| DescriptionError::File {
                    field: "calibration",
                    path: path.clone(),
                    message,
                };
                let text = fs::read_to_string(&path).map_err(|e| file_error(e.to_string()))?;
                let model = Omnidirectional::from_calibration_text(
                    &text,
                    ocam.axis,
                    ocam.yaw_deg.to_radians(),
                )
                .map_err(|e| file_error(e.to_string()))?;
                identity.extend_from_slice(text.as_bytes());
                let mask = match &ocam.mask {
                    Some(name) => {
                        let mask_path = inside_folder(root, name).map_err(|message| {
                            DescriptionError::File {
                                field: "mask",
                                path: root.join(name),
                                message,
                            }
                        })?;
                        let mask_error = |message: String| DescriptionError::File {
                            field: "mask",
                            path: mask_path.clone(),
                            message,
                        };
                        let bytes = fs::read(&mask_path).map_err(|e| mask_error(e.to_string()))?;
                        let mask = image::load_from_memory(&bytes)
                            .map_err(|e| mask_error(e.to_string()))?
                            .to_luma8();
                        identity.extend_from_slice(&bytes);
                        Some(mask)
                    }
                    None => None,
                };
                (
                    CameraModel::Omnidirectional(model),
                    Some(&ocam.panorama),
                    mask,
                    ocam.offset_m,
                )
            }
        };
        if !offset_m.iter().all(|v| v.is_finite()) {
            return Err(DescriptionError::Camera(CameraError::NotFinite {
                field: "offset_m",
                value: offset_m
                    .into_iter()
                    .find(|v| !v.is_finite())
                    .unwrap_or(f64::NAN),
            }));
        }
        let view = match panorama {
            Some(panorama) => Some(
                PanoramaView::new(&file, panorama.to_model()?, mask.as_ref())
                    .map_err(DescriptionError::View)?,
            ),
            None => None,
        };
        let measured = match &view {
            Some(view) => CameraModel::Equirectangular(*view.target()),
            None => file.clone(),
        };
        Ok(Self {
            file,
            measured,
            view,
            offset_m,
            identity,
        })
    }
}

/// The path of `relative` inside the dataset folder `root`, refusing
/// absolute paths and paths that leave the folder (through `..` or a
/// symbolic link). `./a` and `a` name the same file.
pub fn inside_folder(root: &Path, relative: &str) -> Result<PathBuf, String> {
    let path = Path::new(relative);
    let mut clean = PathBuf::new();
    for component in path.components() {
        match component {
            Component::Normal(part) => clean.push(part),
            Component::CurDir => {}
            Component::ParentDir | Component::RootDir | Component::Prefix(_) => {
                return Err(format!(
                    "{relative:?} must be a path inside the dataset folder (no absolute path, no ..)"
                ));
            }
        }
    }
    if clean.as_os_str().is_empty() {
        return Err("empty path".into());
    }
    let joined = root.join(&clean);
    if let (Ok(real), Ok(real_root)) = (joined.canonicalize(), root.canonicalize())
        && !real.starts_with(&real_root)
    {
        return Err(format!(
            "{relative:?} leads outside the dataset folder (through a symbolic link)"
        ));
    }
    Ok(joined)
}

/// The columns of the image table, in the order we write them.
pub const IMAGE_TABLE_COLUMNS: [&str; 8] = ["image", "run", "home", "room", "t", "x", "y", "psi"];

fn read_table(
    table_path: &Path,
    root: &Path,
    runs: &[Run],
    run_index: &HashMap<String, usize>,
) -> Result<(Vec<ImageRecord>, Vec<String>), DatasetError> {
    let text = fs::read_to_string(table_path).map_err(|source| DatasetError::Io {
        path: table_path.to_path_buf(),
        source,
    })?;
    let table_error = |line: u64, field: &str, message: String| DatasetError::Table {
        path: table_path.to_path_buf(),
        line,
        field: field.to_string(),
        message,
    };
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(true)
        .from_reader(text.as_bytes());
    let headers = reader
        .headers()
        .map_err(|e| table_error(1, "header", e.to_string()))?
        .clone();
    let mut column = HashMap::new();
    let mut ignored = Vec::new();
    for (k, name) in headers.iter().enumerate() {
        let name = name.trim();
        if !IMAGE_TABLE_COLUMNS.contains(&name) {
            ignored.push(name.to_string());
            continue;
        }
        if column.insert(name.to_string(), k).is_some() {
            return Err(table_error(1, name, "duplicate column".into()));
        }
    }
    for required in IMAGE_TABLE_COLUMNS.iter().filter(|c| **c != "room") {
        if !column.contains_key(*required) {
            return Err(table_error(
                1,
                required,
                "required column is missing".into(),
            ));
        }
    }
    let mut images: Vec<ImageRecord> = Vec::new();
    let mut seen: HashMap<(String, usize), u64> = HashMap::new();
    for record in reader.records() {
        let record = record.map_err(|e| {
            let line = e.position().map_or(0, |p| p.line());
            table_error(line, "row", e.to_string())
        })?;
        let line = record.position().map_or(0, |p| p.line());
        let get = |name: &str| -> &str {
            column
                .get(name)
                .and_then(|&k| record.get(k))
                .map_or("", str::trim)
        };
        let number = |name: &str| -> Result<f64, DatasetError> {
            let value: f64 = get(name)
                .parse()
                .map_err(|_| table_error(line, name, format!("not a number: {:?}", get(name))))?;
            if !value.is_finite() {
                return Err(table_error(
                    line,
                    name,
                    format!("must be finite, got {value}"),
                ));
            }
            Ok(value)
        };
        let run_name = get("run");
        let &run = run_index.get(run_name).ok_or_else(|| {
            table_error(
                line,
                "run",
                format!("run {run_name:?} is not listed in {DATASET_TOML}"),
            )
        })?;
        let home = get("home");
        if home != runs[run].home {
            return Err(table_error(
                line,
                "home",
                format!(
                    "home {home:?} differs from run {run_name:?}'s home {:?}",
                    runs[run].home
                ),
            ));
        }
        let named = get("image");
        if named.is_empty() {
            return Err(table_error(line, "image", "empty image path".into()));
        }
        let file =
            inside_folder(root, named).map_err(|message| table_error(line, "image", message))?;
        // The path as the table will be written back: inside the folder, without `./`.
        let path = file
            .strip_prefix(root)
            .map(|p| p.to_string_lossy().into_owned())
            .unwrap_or_else(|_| named.to_string());
        if let Some(first) = seen.insert((path.clone(), run), line) {
            return Err(table_error(
                line,
                "image",
                format!("duplicate image {path:?} in run {run_name:?} (first on line {first})"),
            ));
        }
        let t_s = number("t")?;
        let pose = WorldPose {
            x_m: number("x")?,
            y_m: number("y")?,
            psi_rad: number("psi")?,
        };
        if let Some(previous) = images.iter().rev().find(|image| image.run == run)
            && t_s < previous.t_s
        {
            return Err(table_error(
                line,
                "t",
                format!(
                    "time {t_s} is earlier than the run's previous image ({}); sort each run by time",
                    previous.t_s
                ),
            ));
        }
        if !file.is_file() {
            return Err(table_error(
                line,
                "image",
                format!("file {} does not exist", file.display()),
            ));
        }
        let room = Some(get("room").to_string()).filter(|r| !r.is_empty());
        images.push(ImageRecord {
            path,
            run,
            room,
            t_s,
            pose,
        });
    }
    Ok((images, ignored))
}

/// Writes `bytes` to `path` atomically: into a temporary file in the same
/// folder, flushed to disk, then renamed into place, so a reader never sees
/// a half-written file and a killed writer leaves at most a stray `*.tmp`.
/// Every call writes its own temporary file (process id and a counter), so
/// two threads writing the same path (two images with the same content)
/// cannot interleave; a failed write removes its temporary file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), DatasetError> {
    static WRITES: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let io = |source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file_name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let serial = WRITES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let temporary =
        path.with_file_name(format!(".{file_name}.{}-{serial}.tmp", std::process::id()));
    let written = (|| {
        let mut file = fs::File::create(&temporary)?;
        file.write_all(bytes)?;
        file.sync_all()?;
        drop(file);
        fs::rename(&temporary, path)
    })();
    if written.is_err() {
        let _ = fs::remove_file(&temporary);
    }
    written.map_err(io)
}

/// Writes `dataset.toml` and the image table of a dataset into `root` (the
/// image files are the caller's). Both writes are atomic.
pub fn write_description(
    root: &Path,
    description: &DatasetDescription,
    images: &[ImageRecord],
) -> Result<(), DatasetError> {
    let toml_path = root.join(DATASET_TOML);
    let text = toml::to_string(description).map_err(|e| DatasetError::Toml {
        path: toml_path.clone(),
        message: e.to_string(),
    })?;
    let mut table = String::from("image,run,home,room,t,x,y,psi\n");
    for image in images {
        let run = &description.runs[image.run];
        // `{}` on f64 prints the shortest representation that reads back exactly.
        table.push_str(&format!(
            "{},{},{},{},{},{},{},{}\n",
            csv_field(&image.path),
            csv_field(&run.name),
            csv_field(&run.home),
            csv_field(image.room.as_deref().unwrap_or("")),
            image.t_s,
            image.pose.x_m,
            image.pose.y_m,
            image.pose.psi_rad
        ));
    }
    write_atomic(&root.join(&description.image_table), table.as_bytes())?;
    write_atomic(&toml_path, text.as_bytes())
}

fn csv_field(value: &str) -> String {
    if value.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", value.replace('"', "\"\""))
    } else {
        value.to_string()
    }
}
