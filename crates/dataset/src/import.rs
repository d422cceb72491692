//! Importers: other datasets' layouts written as a dataset folder.
//!
//! * [`zind`]: tours of the Zillow Indoor Dataset (`zind_data.json` beside
//!   `panos/`): full-sphere panoramas with planar poses on a floor plan and
//!   room labels.
//! * [`pose_table`]: a CSV of `image,x,y,psi` with optional `run`, `home`,
//!   `room` and `t` columns and a camera description: a user's own
//!   recording.
//!
//! An importer builds an [`Import`] (the description, the table and where
//! each image comes from); [`Import::write`] links or copies the images into
//! the output folder, writes `dataset.toml` and `images.csv`, and loads the
//! result to check it.

use std::collections::{BTreeMap, HashMap};
use std::fs;
use std::path::{Path, PathBuf};

use serde_json::Value;

use crate::camera::AzimuthDirection;
use crate::format::{
    CameraDescription, DATASET_TOML, DEFAULT_IMAGE_TABLE, Dataset, DatasetDescription,
    EquirectangularDescription, ImageRecord, PanoramaDescription, Run, RunRole, inside_folder,
    write_description,
};
use crate::geometry::WorldPose;

/// Why an import failed; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    /// A file could not be read or written.
    #[error("{path}: {message}")]
    File {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A field of the input is missing or invalid.
    #[error("{path}: field {field}: {message}")]
    Field {
        /// The file.
        path: PathBuf,
        /// Where in the file (a JSON path, or `line N, column C`).
        field: String,
        /// What is wrong.
        message: String,
    },
    /// The options do not fit the input.
    #[error("{0}")]
    Options(String),
    /// The written folder does not load as a dataset.
    #[error("the imported dataset does not load: {0}")]
    Dataset(#[from] crate::format::DatasetError),
}

/// A dataset ready to be written: the description, the image table and
/// the file each row's image comes from.
#[derive(Clone, Debug, PartialEq)]
pub struct Import {
    /// `dataset.toml`.
    pub description: DatasetDescription,
    /// The rows of `images.csv`, with `path` the image's place in the output folder.
    pub images: Vec<ImageRecord>,
    /// The source file of each row.
    pub sources: Vec<PathBuf>,
    /// What the user should know about the import (one sentence each).
    pub notes: Vec<String>,
}

impl Import {
    /// Writes the dataset into `out` (created if needed): each image is
    /// hard-linked, or copied where linking fails, unless it is already in
    /// place; then the description and the table; then the folder is
    /// loaded to check it.
    pub fn write(&self, out: &Path) -> Result<Dataset, ImportError> {
        let io = |path: &Path, e: std::io::Error| ImportError::File {
            path: path.to_path_buf(),
            message: e.to_string(),
        };
        fs::create_dir_all(out).map_err(|e| io(out, e))?;
        let mut placed: HashMap<&str, &Path> = HashMap::new();
        for (record, source) in self.images.iter().zip(&self.sources) {
            if let Some(previous) = placed.insert(&record.path, source) {
                if previous != source.as_path() {
                    return Err(ImportError::Options(format!(
                        "{} and {} would both be written as {}",
                        previous.display(),
                        source.display(),
                        record.path
                    )));
                }
                continue;
            }
            let target = out.join(&record.path);
            let same = matches!(
                (target.canonicalize(), source.canonicalize()),
                (Ok(a), Ok(b)) if a == b
            );
            if same {
                continue;
            }
            if let Some(parent) = target.parent() {
                fs::create_dir_all(parent).map_err(|e| io(parent, e))?;
            }
            if target.exists() {
                fs::remove_file(&target).map_err(|e| io(&target, e))?;
            }
            if fs::hard_link(source, &target).is_err() {
                fs::copy(source, &target).map_err(|e| io(source, e))?;
            }
        }
        write_description(out, &self.description, &self.images)?;
        Ok(Dataset::load(out)?)
    }
}

/// The note of an import without training runs, whose evaluation runs
/// also train (`what`: what `--training` names).
fn shared_training_note(what: &str) -> String {
    format!(
        "no --training {what}: every run's images also form a training run, so the LUT, the RANSAC \
         threshold and the FAB-MAP vocabulary learn from the images they are evaluated on"
    )
}

/// Which ZInD room a panorama belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ZindRooms {
    /// The complete room (open-plan spaces that ZInD merged are one room).
    Complete,
    /// The partial room an annotator drew from one panorama (a kitchen and
    /// its dining area are two rooms).
    Partial,
}

/// How to import ZInD tours.
#[derive(Clone, Debug, PartialEq)]
pub struct ZindOptions {
    /// The panorama band the measures read (default 1024 × 256, ±40°).
    pub panorama: PanoramaDescription,
    /// The room granularity.
    pub rooms: ZindRooms,
    /// Tours (folder names) whose runs are training runs. When empty, every
    /// home also gets a training run of its own evaluation images, and a
    /// note says so.
    pub training_tours: Vec<String>,
}

impl Default for ZindOptions {
    fn default() -> Self {
        Self {
            panorama: PanoramaDescription {
                width: 1024,
                height: 256,
                elevation_top_deg: 40.0,
                elevation_bottom_deg: -40.0,
            },
            rooms: ZindRooms::Complete,
            training_tours: Vec::new(),
        }
    }
}

/// The file name of a ZInD tour's annotations.
pub const ZIND_JSON: &str = "zind_data.json";

/// One panorama of a ZInD tour.
struct ZindPano {
    floor: String,
    room: String,
    number: u64,
    image: PathBuf,
    pose: WorldPose,
}

fn field_error(path: &Path, field: &str, message: impl Into<String>) -> ImportError {
    ImportError::Field {
        path: path.to_path_buf(),
        field: field.to_string(),
        message: message.into(),
    }
}

fn number_at(value: &Value, path: &Path, field: &str) -> Result<f64, ImportError> {
    value.as_f64().filter(|v| v.is_finite()).ok_or_else(|| {
        field_error(
            path,
            field,
            format!("expected a finite number, got {value}"),
        )
    })
}

fn object_at<'a>(
    value: &'a Value,
    path: &Path,
    field: &str,
) -> Result<&'a serde_json::Map<String, Value>, ImportError> {
    value
        .as_object()
        .ok_or_else(|| field_error(path, field, "expected an object"))
}

/// The trailing number of a ZInD key such as `pano_15`.
fn key_number(key: &str) -> Option<u64> {
    key.rsplit('_').next()?.parse().ok()
}

/// Reads one tour's panoramas.
///
/// ZInD's frames: a panorama's local frame has the camera at the origin
/// and sees the local point `(x, y)` at the azimuth `atan2(−x, y)`, which
/// grows with the image column; the centre column looks along local `+y`.
/// `floor_plan_transformation` maps local to floor-plan coordinates by
/// `p ↦ scale · R(rotation) p + translation` (rotation in degrees,
/// counter-clockwise), and `scale_meters_per_coordinate` turns floor-plan
/// units into metres. Our robot frame looks along local `+y` with local
/// `−x` on its left, so the camera sits at `translation · metres` with the
/// heading `rotation + 90°`, and the image's azimuth grows with the column.
fn read_tour(tour: &Path, rooms: ZindRooms) -> Result<Vec<ZindPano>, ImportError> {
    let json_path = tour.join(ZIND_JSON);
    let text = fs::read_to_string(&json_path).map_err(|e| ImportError::File {
        path: json_path.clone(),
        message: e.to_string(),
    })?;
    let root: Value = serde_json::from_str(&text).map_err(|e| {
        field_error(
            &json_path,
            &format!("line {}, column {}", e.line(), e.column()),
            e.to_string(),
        )
    })?;
    let scales = object_at(
        root.get("scale_meters_per_coordinate")
            .unwrap_or(&Value::Null),
        &json_path,
        "scale_meters_per_coordinate",
    )?;
    let merger = object_at(
        root.get("merger").unwrap_or(&Value::Null),
        &json_path,
        "merger",
    )?;
    let mut panos = Vec::new();
    for (floor, complete_rooms) in merger {
        let scale_field = format!("scale_meters_per_coordinate.{floor}");
        let metres = match scales.get(floor) {
            Some(Value::Null) | None => {
                return Err(field_error(
                    &json_path,
                    &scale_field,
                    "no metric scale for this floor (ZInD leaves it out where calibration failed); its poses cannot be given in metres",
                ));
            }
            Some(value) => number_at(value, &json_path, &scale_field)?,
        };
        if metres <= 0.0 {
            return Err(field_error(
                &json_path,
                &scale_field,
                format!("must be positive, got {metres}"),
            ));
        }
        let floor_field = format!("merger.{floor}");
        for (complete, partial_rooms) in object_at(complete_rooms, &json_path, &floor_field)? {
            let complete_field = format!("{floor_field}.{complete}");
            for (partial, pano_entries) in object_at(partial_rooms, &json_path, &complete_field)? {
                let partial_field = format!("{complete_field}.{partial}");
                for (pano, entry) in object_at(pano_entries, &json_path, &partial_field)? {
                    let field = format!("{partial_field}.{pano}");
                    let number = key_number(pano).ok_or_else(|| {
                        field_error(
                            &json_path,
                            &field,
                            "a panorama key must end in its number (pano_N)",
                        )
                    })?;
                    let image =
                        entry
                            .get("image_path")
                            .and_then(Value::as_str)
                            .ok_or_else(|| {
                                field_error(&json_path, &format!("{field}.image_path"), "missing")
                            })?;
                    let image = inside_folder(tour, image).map_err(|message| {
                        field_error(&json_path, &format!("{field}.image_path"), message)
                    })?;
                    let transform_field = format!("{field}.floor_plan_transformation");
                    let transform = entry
                        .get("floor_plan_transformation")
                        .ok_or_else(|| field_error(&json_path, &transform_field, "missing"))?;
                    let translation = transform
                        .get("translation")
                        .and_then(Value::as_array)
                        .filter(|t| t.len() == 2)
                        .ok_or_else(|| {
                            field_error(
                                &json_path,
                                &format!("{transform_field}.translation"),
                                "expected [x, y]",
                            )
                        })?;
                    let x = number_at(
                        &translation[0],
                        &json_path,
                        &format!("{transform_field}.translation[0]"),
                    )?;
                    let y = number_at(
                        &translation[1],
                        &json_path,
                        &format!("{transform_field}.translation[1]"),
                    )?;
                    let rotation_deg = number_at(
                        transform.get("rotation").unwrap_or(&Value::Null),
                        &json_path,
                        &format!("{transform_field}.rotation"),
                    )?;
                    let room = match rooms {
                        ZindRooms::Complete => complete.clone(),
                        ZindRooms::Partial => partial.clone(),
                    };
                    panos.push(ZindPano {
                        floor: floor.clone(),
                        room,
                        number,
                        image,
                        pose: WorldPose {
                            x_m: x * metres,
                            y_m: y * metres,
                            psi_rad: crate::geometry::wrap_angle(
                                (rotation_deg + 90.0).to_radians(),
                            ),
                        },
                    });
                }
            }
        }
    }
    if panos.is_empty() {
        return Err(field_error(
            &json_path,
            "merger",
            "the tour has no panoramas",
        ));
    }
    panos.sort_by(|a, b| (a.floor.as_str(), a.number).cmp(&(b.floor.as_str(), b.number)));
    Ok(panos)
}

/// Reads an image file's size from its header, naming the file on failure.
fn image_size(path: &Path) -> Result<(u32, u32), ImportError> {
    image::image_dimensions(path).map_err(|e| ImportError::File {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

/// Imports ZInD tours (each a folder holding `zind_data.json` and its
/// panoramas): one home per tour and floor, one run per home, ordered by
/// panorama number (ZInD has no capture times: `t` is the rank), rooms by
/// [`ZindOptions::rooms`]. Images land in `panos/<tour>/` of the output.
pub fn zind(tours: &[PathBuf], options: &ZindOptions) -> Result<Import, ImportError> {
    if tours.is_empty() {
        return Err(ImportError::Options("give at least one tour folder".into()));
    }
    let tour_name = |tour: &Path| {
        tour.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "tour".into())
    };
    let names: Vec<String> = tours.iter().map(|t| tour_name(t)).collect();
    for wanted in &options.training_tours {
        if !names.contains(wanted) {
            return Err(ImportError::Options(format!(
                "training tour {wanted:?} is not among the imported tours {names:?}"
            )));
        }
    }
    let mut runs = Vec::new();
    let mut images = Vec::new();
    let mut sources = Vec::new();
    let mut notes = Vec::new();
    let mut size: Option<(u32, u32, PathBuf)> = None;
    for (tour, name) in tours.iter().zip(&names) {
        let panos = read_tour(tour, options.rooms)?;
        let floors: Vec<&str> = {
            let mut floors: Vec<&str> = panos.iter().map(|p| p.floor.as_str()).collect();
            floors.dedup();
            floors
        };
        for floor in &floors {
            let home = if floors.len() == 1 {
                name.clone()
            } else {
                format!("{name}-{floor}")
            };
            let role = if options.training_tours.contains(name) {
                RunRole::Training
            } else {
                RunRole::Evaluation
            };
            let mut roles = vec![role];
            if options.training_tours.is_empty() {
                roles.push(RunRole::Training);
            }
            for role in roles {
                let run_name = match role {
                    RunRole::Evaluation => home.clone(),
                    RunRole::Training if options.training_tours.is_empty() => {
                        format!("{home}-training")
                    }
                    RunRole::Training => home.clone(),
                };
                runs.push(Run {
                    name: run_name,
                    home: home.clone(),
                    role,
                });
                let run = runs.len() - 1;
                for (rank, pano) in panos.iter().filter(|p| p.floor == *floor).enumerate() {
                    let (width, height) = image_size(&pano.image)?;
                    match &size {
                        None => size = Some((width, height, pano.image.clone())),
                        Some((w, h, first)) if (*w, *h) != (width, height) => {
                            return Err(ImportError::Options(format!(
                                "{} is {width}x{height}, {} is {w}x{h}: one dataset has one camera",
                                pano.image.display(),
                                first.display()
                            )));
                        }
                        Some(_) => {}
                    }
                    let file_name = pano
                        .image
                        .file_name()
                        .map(|n| n.to_string_lossy().into_owned())
                        .unwrap_or_default();
                    images.push(ImageRecord {
                        path: format!("panos/{name}/{file_name}"),
                        run,
                        room: Some(pano.room.clone()),
                        t_s: rank as f64,
                        pose: pano.pose,
                    });
                    sources.push(pano.image.clone());
                }
            }
        }
    }
    if options.training_tours.is_empty() {
        notes.push(shared_training_note("tour"));
    }
    let (width, height, first) = size.ok_or_else(|| ImportError::Options("no panoramas".into()))?;
    if width != 2 * height {
        return Err(ImportError::Options(format!(
            "{} is {width}x{height}: a full-sphere panorama is twice as wide as it is high",
            first.display()
        )));
    }
    let camera = CameraDescription::Equirectangular(EquirectangularDescription {
        width,
        height,
        elevation_top_deg: 90.0,
        elevation_bottom_deg: -90.0,
        azimuth_first_column_deg: None,
        // ZInD puts azimuth 0 at column (width − 1) / 2, half a column
        // left of the centre column width / 2. (It spreads the circle over
        // width − 1 columns where the model spreads it over width: the two
        // part by at most half a column, at the seam.)
        azimuth_centre_column_deg: Some(180.0 / f64::from(width)),
        azimuth_direction: AzimuthDirection::Increasing,
        offset_m: [0.0, 0.0],
        panorama: Some(options.panorama.clone()),
    });
    Ok(Import {
        description: DatasetDescription {
            name: format!("zind-{}", names.join("-")),
            image_table: DEFAULT_IMAGE_TABLE.into(),
            camera,
            runs,
        },
        images,
        sources,
        notes,
    })
}

/// How to import a pose table.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseTableOptions {
    /// The dataset's name.
    pub name: String,
    /// The camera (a `[camera]` table as in `dataset.toml`).
    pub camera: CameraDescription,
    /// The run of rows without a `run` column.
    pub run: String,
    /// The home of rows without a `home` column (and of runs without one).
    pub home: String,
    /// Whether `psi` is in degrees (else radians).
    pub degrees: bool,
    /// Runs that are training runs. When empty, every run also gets a
    /// training run of its own images, and a note says so.
    pub training_runs: Vec<String>,
}

/// The `[camera]` table of a TOML file (a `dataset.toml` or a file holding
/// only the camera).
pub fn camera_from_toml(path: &Path) -> Result<CameraDescription, ImportError> {
    #[derive(serde::Deserialize)]
    struct CameraOnly {
        camera: CameraDescription,
    }
    let text = fs::read_to_string(path).map_err(|e| ImportError::File {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let value: toml::Table = toml::from_str(&text).map_err(|e| ImportError::File {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let camera = value
        .get("camera")
        .cloned()
        .ok_or_else(|| field_error(path, "camera", "missing [camera] table"))?;
    let mut only = toml::Table::new();
    only.insert("camera".into(), camera);
    let parsed: CameraOnly = only
        .try_into()
        .map_err(|e: toml::de::Error| field_error(path, "camera", e.to_string()))?;
    Ok(parsed.camera)
}

/// The columns a pose table may have.
const POSE_COLUMNS: [&str; 8] = ["image", "x", "y", "psi", "run", "home", "room", "t"];

/// Imports a pose table: one row per image with `image` (relative to the
/// table's folder, or absolute), `x`, `y` (metres), `psi` (radians, or
/// degrees with [`PoseTableOptions::degrees`]) and optionally `run`,
/// `home`, `room` and `t` (seconds; without it, the row's rank in its
/// run). Runs keep the order of their first row; within a run rows are
/// sorted by `t`. An image inside the table's folder keeps its relative
/// path in the output; one outside it goes to `images/`.
pub fn pose_table(table: &Path, options: &PoseTableOptions) -> Result<Import, ImportError> {
    let text = fs::read_to_string(table).map_err(|e| ImportError::File {
        path: table.to_path_buf(),
        message: e.to_string(),
    })?;
    let folder = table.parent().unwrap_or(Path::new("."));
    let line_error = |line: u64, field: &str, message: String| ImportError::Field {
        path: table.to_path_buf(),
        field: format!("line {line}, column {field}"),
        message,
    };
    let mut reader = csv::ReaderBuilder::new().from_reader(text.as_bytes());
    let headers = reader
        .headers()
        .map_err(|e| line_error(1, "header", e.to_string()))?
        .clone();
    let mut column = HashMap::new();
    for (k, name) in headers.iter().enumerate() {
        let name = name.trim();
        if !POSE_COLUMNS.contains(&name) {
            return Err(line_error(
                1,
                name,
                format!("unknown column; expected {POSE_COLUMNS:?}"),
            ));
        }
        column.insert(name.to_string(), k);
    }
    for required in ["image", "x", "y", "psi"] {
        if !column.contains_key(required) {
            return Err(line_error(1, required, "required column is missing".into()));
        }
    }
    struct Row {
        line: u64,
        source: PathBuf,
        path: String,
        run: String,
        home: String,
        room: Option<String>,
        t: Option<f64>,
        pose: WorldPose,
    }
    let mut rows = Vec::new();
    for record in reader.records() {
        let record = record.map_err(|e| {
            let line = e.position().map_or(0, |p| p.line());
            line_error(line, "row", e.to_string())
        })?;
        let line = record.position().map_or(0, |p| p.line());
        let get = |name: &str| column.get(name).and_then(|&k| record.get(k)).map(str::trim);
        let number = |name: &str| -> Result<f64, ImportError> {
            let text = get(name).unwrap_or("");
            text.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    line_error(
                        line,
                        name,
                        format!("expected a finite number, got {text:?}"),
                    )
                })
        };
        let named = get("image").unwrap_or("");
        if named.is_empty() {
            return Err(line_error(line, "image", "empty image path".into()));
        }
        let (source, path) = match inside_folder(folder, named) {
            Ok(inside) => {
                let relative = inside
                    .strip_prefix(folder)
                    .map(|p| p.to_string_lossy().into_owned())
                    .unwrap_or_else(|_| named.to_string());
                (inside, relative)
            }
            Err(_) => {
                let source = folder.join(named);
                let file_name = source
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .ok_or_else(|| line_error(line, "image", format!("{named:?} names no file")))?;
                (source, format!("images/{file_name}"))
            }
        };
        if !source.is_file() {
            return Err(line_error(
                line,
                "image",
                format!("file {} does not exist", source.display()),
            ));
        }
        let psi = number("psi")?;
        let text_or = |name: &str, default: &str| {
            get(name)
                .filter(|v| !v.is_empty())
                .unwrap_or(default)
                .to_string()
        };
        rows.push(Row {
            line,
            source,
            path,
            run: text_or("run", &options.run),
            home: text_or("home", &options.home),
            room: get("room").filter(|r| !r.is_empty()).map(str::to_string),
            t: if column.contains_key("t") {
                Some(number("t")?)
            } else {
                None
            },
            pose: WorldPose {
                x_m: number("x")?,
                y_m: number("y")?,
                psi_rad: if options.degrees {
                    psi.to_radians()
                } else {
                    psi
                },
            },
        });
    }
    if rows.is_empty() {
        return Err(line_error(2, "row", "the table has no rows".into()));
    }
    // Runs in the order of their first row, each with one home.
    let mut run_order: Vec<String> = Vec::new();
    let mut run_home: BTreeMap<String, (String, u64)> = BTreeMap::new();
    for row in &rows {
        match run_home.get(&row.run) {
            None => {
                run_order.push(row.run.clone());
                run_home.insert(row.run.clone(), (row.home.clone(), row.line));
            }
            Some((home, first)) if *home != row.home => {
                return Err(line_error(
                    row.line,
                    "home",
                    format!(
                        "run {:?} is in home {home:?} on line {first}, here in {:?}",
                        row.run, row.home
                    ),
                ));
            }
            Some(_) => {}
        }
    }
    for wanted in &options.training_runs {
        if !run_home.contains_key(wanted) {
            return Err(ImportError::Options(format!(
                "training run {wanted:?} is not in the table (runs: {run_order:?})"
            )));
        }
    }
    let mut runs = Vec::new();
    let mut images = Vec::new();
    let mut sources = Vec::new();
    for name in &run_order {
        let home = &run_home[name].0;
        let mut members: Vec<&Row> = rows.iter().filter(|r| &r.run == name).collect();
        members.sort_by(|a, b| a.t.unwrap_or(0.0).total_cmp(&b.t.unwrap_or(0.0)));
        let role = if options.training_runs.contains(name) {
            RunRole::Training
        } else {
            RunRole::Evaluation
        };
        let mut roles = vec![(name.clone(), role)];
        if options.training_runs.is_empty() {
            roles.push((format!("{name}-training"), RunRole::Training));
        }
        for (run_name, role) in roles {
            runs.push(Run {
                name: run_name,
                home: home.clone(),
                role,
            });
            let run = runs.len() - 1;
            for (rank, row) in members.iter().enumerate() {
                images.push(ImageRecord {
                    path: row.path.clone(),
                    run,
                    room: row.room.clone(),
                    t_s: row.t.unwrap_or(rank as f64),
                    pose: row.pose,
                });
                sources.push(row.source.clone());
            }
        }
    }
    let mut notes = Vec::new();
    if options.training_runs.is_empty() {
        notes.push(shared_training_note("run"));
    }
    Ok(Import {
        description: DatasetDescription {
            name: options.name.clone(),
            image_table: DEFAULT_IMAGE_TABLE.into(),
            camera: options.camera.clone(),
            runs,
        },
        images,
        sources,
        notes,
    })
}

/// Whether `out` already holds a dataset description (an importer does
/// not overwrite one unless asked).
pub fn holds_dataset(out: &Path) -> bool {
    out.join(DATASET_TOML).exists()
}
