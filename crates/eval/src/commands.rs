//! The commands for people who want one piece of the pipeline: `pose`
//! (planar relative pose from bearing correspondences), `fabmap`
//! (openFABMAP's workflow on bag-of-words files) and `import` (other
//! datasets' layouts as a dataset folder).

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow};
use clap::{Args, ValueEnum};

/// Arguments of `eval pose`.
#[derive(Args, Debug)]
pub struct PoseArgs {
    /// Correspondences as CSV rows `pair,ai,ei,aj,ej` (radians: azimuth and
    /// elevation of the bearing in image i and in image j), with a header.
    #[arg(long)]
    pub input: PathBuf,
    /// Where to write `pair,theta,phi,inliers,n,similarity` (default or `-`: standard output).
    #[arg(long)]
    pub output: Option<PathBuf>,
    /// Also score with a LUT table file (written by the main job under
    /// `<cache>/lut/<key>/table.lut`); adds `lut_theta,lut_phi,lut_similarity,lut_logodds`.
    #[arg(long)]
    pub lut: Option<PathBuf>,
    /// RANSAC inlier threshold c on the Sampson distance, radians (default: 2 px of a 1024-wide panorama).
    #[arg(long)]
    pub threshold_rad: Option<f64>,
    /// Seed of the per-pair RANSAC RNGs.
    #[arg(long, default_value_t = 20_101)]
    pub seed: u64,
}

/// Runs `eval pose`.
pub fn pose(args: &PoseArgs) -> Result<()> {
    let file =
        fs::File::open(&args.input).with_context(|| format!("opening {}", args.input.display()))?;
    let pairs = pose::read_correspondences_csv(std::io::BufReader::new(file))
        .map_err(|e| anyhow!("{}: {e}", args.input.display()))?;
    let mut config = pose::RansacConfig::default();
    if let Some(c) = args.threshold_rad {
        config.threshold_rad = c;
    }
    config
        .validate()
        .map_err(|e| anyhow!("--threshold-rad: {e}"))?;
    let rows = pose::estimate_csv_rows(&pairs, &config, args.seed);
    let mut text = Vec::new();
    match &args.lut {
        None => pose::write_pose_csv(&mut text, &rows)?,
        Some(path) => {
            let bytes = fs::read(path).with_context(|| format!("reading {}", path.display()))?;
            let table = lut::LutTable::from_bytes(&bytes)
                .map_err(|e| anyhow!("{}: {e}", path.display()))?;
            let binning = table.binning();
            let mut csv = csv::Writer::from_writer(&mut text);
            let mut header: Vec<&str> = pose::csv_io::OUTPUT_COLUMNS.to_vec();
            header.extend(["lut_theta", "lut_phi", "lut_similarity", "lut_logodds"]);
            csv.write_record(&header)?;
            for (row, pair) in rows.iter().zip(&pairs) {
                let binned = pair
                    .correspondences
                    .iter()
                    .map(|c| binning.bin_pair(c))
                    .collect::<Result<Vec<_>, _>>()
                    .map_err(|e| anyhow!("pair {}: {e}", pair.label))?;
                let score = table
                    .score(&binned)
                    .map_err(|e| anyhow!("pair {}: {e}", pair.label))?;
                let mut record = row.fields().to_vec();
                record.extend([
                    score.pose.theta_rad.to_string(),
                    score.pose.phi_rad.to_string(),
                    score.similarity.to_string(),
                    score.log_odds.to_string(),
                ]);
                csv.write_record(&record)?;
            }
            csv.flush()?;
        }
    }
    emit(args.output.as_ref(), &text)
}

fn emit(output: Option<&PathBuf>, bytes: &[u8]) -> Result<()> {
    write_output(output.map_or(Path::new("-"), PathBuf::as_path), bytes)
}

/// Writes a command's output to `path`: `-` is standard output; a new path
/// or a regular file (also through a symbolic link, which stays a link) is
/// written atomically (temporary file, then rename); anything else that
/// exists (a FIFO, `/dev/null`, `/dev/stdout`) is opened and written, never
/// replaced.
pub fn write_output(path: &Path, bytes: &[u8]) -> Result<()> {
    if path == Path::new("-") {
        return std::io::stdout()
            .write_all(bytes)
            .context("writing to standard output");
    }
    match fs::metadata(path) {
        Ok(meta) if meta.is_file() => {
            let real =
                fs::canonicalize(path).with_context(|| format!("resolving {}", path.display()))?;
            dataset::write_atomic(&real, bytes).map_err(Into::into)
        }
        Ok(_) => fs::OpenOptions::new()
            .write(true)
            .open(path)
            .and_then(|mut file| file.write_all(bytes))
            .with_context(|| format!("writing {}", path.display())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            dataset::write_atomic(path, bytes).map_err(Into::into)
        }
        Err(e) => Err(e).with_context(|| format!("writing {}", path.display())),
    }
}

/// FAB-MAP versions on the command line.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum VersionArg {
    /// FAB-MAP 2.0 with the inverted index.
    Fabmap2,
    /// FAB-MAP 1.0 with the mean-field new place.
    Fabmap1,
}

/// Observation models on the command line.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum ModelArg {
    /// The Chow-Liu tree.
    ChowLiu,
    /// Independent words.
    Naive,
}

/// Arguments of `eval fabmap`.
#[derive(Args, Debug)]
pub struct FabmapArgs {
    /// Training bag-of-words file (`# V=<V> images=<n>`, then one line of ascending word indices per image).
    #[arg(long)]
    pub train_bow: PathBuf,
    /// Test bag-of-words file, the sequence to localise.
    #[arg(long)]
    pub test_bow: PathBuf,
    /// Where to write the probability matrix (openFABMAP's layout, 17 significant digits); `-` for standard output.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write the Chow-Liu tree (4 lines of V values).
    #[arg(long)]
    pub tree_out: Option<PathBuf>,
    /// FAB-MAP version.
    #[arg(long, value_enum, default_value = "fabmap2")]
    pub version: VersionArg,
    /// Observation model.
    #[arg(long, value_enum, default_value = "chow-liu")]
    pub model: ModelArg,
}

/// Runs `eval fabmap`.
pub fn fabmap(args: &FabmapArgs) -> Result<()> {
    let read =
        |p: &PathBuf| fs::read_to_string(p).with_context(|| format!("reading {}", p.display()));
    let (train, test) = (read(&args.train_bow)?, read(&args.test_bow)?);
    let config = fabmap::FabmapConfig {
        version: match args.version {
            VersionArg::Fabmap2 => fabmap::FabmapVersion::Fabmap2,
            VersionArg::Fabmap1 => fabmap::FabmapVersion::Fabmap1,
        },
        model: match args.model {
            ModelArg::ChowLiu => fabmap::BayesModel::ChowLiu,
            ModelArg::Naive => fabmap::BayesModel::Naive,
        },
        ..fabmap::FabmapConfig::default()
    };
    let outputs = fabmap::run_on_bow_text(&train, &test, &config).map_err(|e| {
        anyhow!(
            "{} / {}: {e}",
            args.train_bow.display(),
            args.test_bow.display()
        )
    })?;
    write_output(&args.out, outputs.matrix_text.as_bytes())?;
    if let Some(tree) = &args.tree_out {
        write_output(tree, outputs.tree_csv_text.as_bytes())?;
    }
    Ok(())
}

/// Arguments of `eval import`.
#[derive(clap::Subcommand, Debug)]
pub enum ImportCommand {
    /// Tours of the Zillow Indoor Dataset (folders holding zind_data.json and panos/).
    Zind(ZindArgs),
    /// A table of poses (image,x,y,psi and optional run,home,room,t) with a camera description.
    Poses(PosesArgs),
}

/// Which ZInD rooms the `room` column names.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum RoomLevel {
    /// Complete rooms (ZInD merges open-plan spaces into one).
    Complete,
    /// Partial rooms (one per annotated panorama group: kitchen and dining area apart).
    Partial,
}

/// The panorama band the measures read, for `eval import`.
#[derive(Args, Debug)]
pub struct BandArgs {
    /// Width of the panorama the measures read, pixels.
    #[arg(long, default_value_t = 1024)]
    pub band_width: u32,
    /// Height of that panorama, pixels.
    #[arg(long, default_value_t = 256)]
    pub band_height: u32,
    /// Its elevation range, ± degrees about the horizon.
    #[arg(long, default_value_t = 40.0)]
    pub band_elevation_deg: f64,
}

/// Arguments of `eval import zind`.
#[derive(Args, Debug)]
pub struct ZindArgs {
    /// A tour folder (repeat for several tours; each becomes a home per floor).
    #[arg(long, required = true)]
    pub input: Vec<PathBuf>,
    /// The dataset folder to write (images are hard-linked, or copied).
    #[arg(long)]
    pub out: PathBuf,
    /// The room granularity of the `room` column.
    #[arg(long, value_enum, default_value_t = RoomLevel::Complete)]
    pub rooms: RoomLevel,
    /// A tour (folder name) whose runs are training runs (repeat). Without
    /// one, every home's images also form its training run (and the run says so).
    #[arg(long)]
    pub training: Vec<String>,
    /// The panorama band the measures read.
    #[command(flatten)]
    pub band: BandArgs,
    /// Replace a dataset description already in --out.
    #[arg(long)]
    pub force: bool,
}

/// Arguments of `eval import poses`.
#[derive(Args, Debug)]
pub struct PosesArgs {
    /// The pose table (CSV; image paths relative to its folder).
    #[arg(long)]
    pub table: PathBuf,
    /// A TOML file with the `[camera]` table (as in dataset.toml).
    #[arg(long)]
    pub camera: PathBuf,
    /// The dataset folder to write (default: the table's folder, so the images stay where they are).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The dataset's name (default: the output folder's name).
    #[arg(long)]
    pub name: Option<String>,
    /// The run of rows without a run column.
    #[arg(long, default_value = "run1")]
    pub run: String,
    /// The home of rows without a home column.
    #[arg(long, default_value = "home1")]
    pub home: String,
    /// psi is in degrees (default: radians).
    #[arg(long)]
    pub degrees: bool,
    /// A run whose images are training images (repeat). Without one, every
    /// run's images also form a training run (and the run says so).
    #[arg(long)]
    pub training: Vec<String>,
    /// Replace a dataset description already in --out.
    #[arg(long)]
    pub force: bool,
}

/// Runs `eval import`.
pub fn import(command: &ImportCommand) -> Result<()> {
    use dataset::import;
    let (imported, out, force) = match command {
        ImportCommand::Zind(args) => {
            let options = import::ZindOptions {
                panorama: dataset::PanoramaDescription {
                    width: args.band.band_width,
                    height: args.band.band_height,
                    elevation_top_deg: args.band.band_elevation_deg,
                    elevation_bottom_deg: -args.band.band_elevation_deg,
                },
                rooms: match args.rooms {
                    RoomLevel::Complete => import::ZindRooms::Complete,
                    RoomLevel::Partial => import::ZindRooms::Partial,
                },
                training_tours: args.training.clone(),
            };
            (
                import::zind(&args.input, &options)?,
                args.out.clone(),
                args.force,
            )
        }
        ImportCommand::Poses(args) => {
            let out = match &args.out {
                Some(out) => out.clone(),
                None => args
                    .table
                    .parent()
                    .map(|p| {
                        if p.as_os_str().is_empty() {
                            PathBuf::from(".")
                        } else {
                            p.to_path_buf()
                        }
                    })
                    .unwrap_or_else(|| PathBuf::from(".")),
            };
            let name = args.name.clone().unwrap_or_else(|| {
                out.canonicalize()
                    .ok()
                    .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
                    .unwrap_or_else(|| "dataset".into())
            });
            let options = import::PoseTableOptions {
                name,
                camera: import::camera_from_toml(&args.camera)?,
                run: args.run.clone(),
                home: args.home.clone(),
                degrees: args.degrees,
                training_runs: args.training.clone(),
            };
            (import::pose_table(&args.table, &options)?, out, args.force)
        }
    };
    if import::holds_dataset(&out) && !force {
        anyhow::bail!(
            "{} already holds a dataset.toml; give --force to replace it",
            out.display()
        );
    }
    for note in &imported.notes {
        eprintln!("note: {note}");
    }
    let written = imported.write(&out)?;
    let homes: std::collections::BTreeSet<&str> =
        written.runs.iter().map(|r| r.home.as_str()).collect();
    let rooms: std::collections::BTreeSet<(&str, &str)> = written
        .images
        .iter()
        .filter_map(|image| {
            image
                .room
                .as_deref()
                .map(|room| (written.runs[image.run].home.as_str(), room))
        })
        .collect();
    eprintln!(
        "wrote {}: {} images in {} runs, {} homes, {} rooms",
        out.display(),
        written.images.len(),
        written.runs.len(),
        homes.len(),
        rooms.len()
    );
    eprintln!(
        "run the experiment on it with a configuration holding\n\n[dataset]\nsource = \"folder\"\npath = \"{}\"   # or relative to the configuration's folder\n",
        out.canonicalize().unwrap_or_else(|_| out.clone()).display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outputs_write_through_links_and_into_special_files_without_replacing_them() {
        let dir = tempfile::tempdir().expect("tempdir");
        // A new path and a regular file: written.
        let plain = dir.path().join("out.csv");
        write_output(&plain, b"one").expect("new");
        write_output(&plain, b"two").expect("again");
        assert_eq!(fs::read(&plain).expect("read"), b"two");
        // A symbolic link to a file stays a link; the file gets the bytes.
        let link = dir.path().join("link.csv");
        std::os::unix::fs::symlink(&plain, &link).expect("symlink");
        write_output(&link, b"three").expect("through the link");
        assert!(
            fs::symlink_metadata(&link)
                .expect("link")
                .file_type()
                .is_symlink()
        );
        assert_eq!(fs::read(&plain).expect("read"), b"three");
        // A FIFO (as `/dev/stdout` or a shell's process substitution is) is
        // written into, not replaced by a regular file.
        let fifo = dir.path().join("fifo");
        let made = std::process::Command::new("mkfifo").arg(&fifo).status();
        assert!(made.is_ok_and(|s| s.success()), "mkfifo");
        let reader = {
            let fifo = fifo.clone();
            std::thread::spawn(move || fs::read(&fifo).expect("read the fifo"))
        };
        write_output(&fifo, b"streamed").expect("into the fifo");
        assert_eq!(reader.join().expect("reader"), b"streamed");
        let kind = fs::symlink_metadata(&fifo).expect("fifo").file_type();
        assert!(!kind.is_file(), "still a FIFO");
    }
}
