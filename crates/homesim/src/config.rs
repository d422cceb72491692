//! The generator's configuration: homes, runs, camera, rendering and dynamics.

use dataset::RunRole;
use serde::{Deserialize, Serialize};

use crate::HomesimError;

/// Everything that determines a synthetic dataset. Same config, same bytes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HomesimConfig {
    /// Master seed of every random choice. Default 20_090_415.
    pub seed: u64,
    /// The panoramic camera.
    pub camera: CameraConfig,
    /// Anti-aliasing, exposure, gamma and sensor noise.
    pub render: RenderConfig,
    /// The homes, in order. Default: "almere", "spaan", "biron".
    pub homes: Vec<HomeSpec>,
    /// The runs, in order. Default: "almere4", "spaan1", "biron1" (evaluation,
    /// 1911 + 1660 + 1576 = 5147 images) and "almere1" (training, 1000 images).
    pub runs: Vec<RunSpec>,
    /// Probability in [0, 1] that a texture slot, a photo crop or a piece of
    /// furniture of a home is taken from the pool shared by all homes (the
    /// same poster or sofa bought in the same shop): an aliasing experiment.
    /// Default 0: then no texture seed, photo cell or object instance
    /// appears in two homes (the generator guarantees it; a test checks it).
    pub shared_fraction: f64,
    /// People walking through a home during a run of dynamics 1 (scaled by the
    /// run's dynamics, rounded). Default 2.
    pub people: u32,
    /// Strength in [0, 1] of the global lighting change between runs (gain and
    /// light direction) at dynamics 1. Default 0.3.
    pub lighting_change: f64,
    /// Relative amplitude in [0, 1] of the slow lighting drift within a run at
    /// dynamics 1. Default 0.08.
    pub lighting_drift: f64,
    /// Fraction in [0, 1] of the movable furniture moved before a run of
    /// dynamics 1. Default 0.5.
    pub moved_fraction: f64,
    /// Noise added to the recorded ground truth (rendering uses the true pose).
    pub ground_truth_noise: GroundTruthNoise,
    /// Radius of the robot, metres: the path keeps at least this clearance
    /// from walls and furniture (plus a 5 cm margin when planning). Default 0.25.
    pub robot_radius_m: f64,
    /// Cruise speed of the robot, m/s. Default 0.3.
    pub speed_m_per_s: f64,
    /// Side of the procedural textures, pixels (power of two, 32–1024). Default 256.
    pub texture_px: u32,
}

/// The panoramic camera (`docs/homes.md` §4).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// Panorama width, pixels (full 360°). Default 1024.
    pub width_px: u32,
    /// Panorama height, pixels. Default 256.
    pub height_px: u32,
    /// Elevation of the top edge of the first row, degrees. Default 40.
    pub elevation_top_deg: f64,
    /// Elevation of the bottom edge of the last row, degrees. Default −40.
    pub elevation_bottom_deg: f64,
    /// Height of the camera centre above the floor, metres. Default 1.0.
    pub height_m: f64,
}

/// How pixels are formed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RenderConfig {
    /// Supersampling factor per axis (1–4): each pixel averages factor²
    /// rays. Default 2.
    pub supersampling: u32,
    /// Exposure: linear radiance multiplier before the gamma curve. Default 1.0.
    pub exposure: f64,
    /// Display gamma (1–3): 8-bit value = 255 · radiance^(1/gamma). Default 2.2.
    pub gamma: f64,
    /// Standard deviation of the additive sensor noise, 8-bit grey levels
    /// (0–50). Default 1.5.
    pub noise_sigma: f64,
    /// Standard deviation of the optics' blur, pixels (0–2; 0 turns it
    /// off). Default 0.5.
    pub blur_sigma_px: f64,
    /// Power of each room's ceiling lamp (0–10): a surface at distance d,
    /// facing the lamp at angle θ, receives power · cos θ / d² on top of the
    /// daylight. Default 1.0.
    pub lamp_power: f64,
}

/// One home's generator settings (`docs/homes.md` §1–§3).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HomeSpec {
    /// Unique name. Default "home".
    pub name: String,
    /// Fewest rooms, hallway included (3–10). Default 5.
    pub rooms_min: u32,
    /// Most rooms, hallway included (rooms_min–10). Default 7.
    pub rooms_max: u32,
    /// Amount of furniture and decoration in [0, 1]. Default 0.7.
    pub clutter: f64,
    /// Plain paint, plain furniture and almost no posters everywhere
    /// (the chapter's Biron). Default false.
    pub feature_poor: bool,
    /// The hallway is bare plain paint (the chapter's Almere 4). Default false.
    pub feature_poor_hallway: bool,
}

/// One drive of the robot (`docs/homes.md` §7). Give exactly one of `images` and
/// `duration_s`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunSpec {
    /// Unique name. Default "run".
    pub name: String,
    /// Name of the home driven through. Default "home".
    pub home: String,
    /// Evaluation or training. Default evaluation.
    pub role: RunRole,
    /// Number of images. Default none (give this or `duration_s`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub images: Option<u32>,
    /// Duration, seconds (images = floor(duration / time_step) + 1). Default none
    /// (give this or `images`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub duration_s: Option<f64>,
    /// Time between images, seconds. Default 0.5.
    pub time_step_s: f64,
    /// Level of dynamic change in [0, 1]: scales people, moved objects and
    /// lighting change. Default 1.0 (training runs: 0.3).
    pub dynamics: f64,
}

/// Noise on the recorded ground truth (`docs/homes.md` §7).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GroundTruthNoise {
    /// Standard deviation per axis of the position noise, metres (0–1). Default 0.02.
    pub position_m: f64,
    /// Standard deviation of the heading noise, degrees (0–10). Default 0.5.
    pub heading_deg: f64,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            width_px: 1024,
            height_px: 256,
            elevation_top_deg: 40.0,
            elevation_bottom_deg: -40.0,
            height_m: 1.0,
        }
    }
}

impl Default for RenderConfig {
    fn default() -> Self {
        Self {
            supersampling: 2,
            exposure: 1.0,
            gamma: 2.2,
            noise_sigma: 1.5,
            blur_sigma_px: 0.5,
            lamp_power: 1.0,
        }
    }
}

impl Default for HomeSpec {
    fn default() -> Self {
        Self {
            name: "home".into(),
            rooms_min: 5,
            rooms_max: 7,
            clutter: 0.7,
            feature_poor: false,
            feature_poor_hallway: false,
        }
    }
}

impl Default for RunSpec {
    fn default() -> Self {
        Self {
            name: "run".into(),
            home: "home".into(),
            role: RunRole::Evaluation,
            images: None,
            duration_s: None,
            time_step_s: 0.5,
            dynamics: 1.0,
        }
    }
}

impl Default for GroundTruthNoise {
    fn default() -> Self {
        Self {
            position_m: 0.02,
            heading_deg: 0.5,
        }
    }
}

fn home(name: &str, rooms: (u32, u32), clutter: f64, poor: bool, poor_hallway: bool) -> HomeSpec {
    HomeSpec {
        name: name.into(),
        rooms_min: rooms.0,
        rooms_max: rooms.1,
        clutter,
        feature_poor: poor,
        feature_poor_hallway: poor_hallway,
    }
}

fn run(name: &str, home: &str, role: RunRole, images: u32, dynamics: f64) -> RunSpec {
    RunSpec {
        name: name.into(),
        home: home.into(),
        role,
        images: Some(images),
        duration_s: None,
        time_step_s: 0.5,
        dynamics,
    }
}

fn chapter_homes() -> Vec<HomeSpec> {
    vec![
        home("almere", (6, 8), 0.9, false, true),
        home("spaan", (5, 7), 0.9, false, false),
        home("biron", (4, 6), 0.5, true, false),
    ]
}

fn chapter_runs(scale: [u32; 4]) -> Vec<RunSpec> {
    use RunRole::{Evaluation, Training};
    vec![
        run("almere4", "almere", Evaluation, scale[0], 1.0),
        run("spaan1", "spaan", Evaluation, scale[1], 1.0),
        run("biron1", "biron", Evaluation, scale[2], 1.0),
        run("almere1", "almere", Training, scale[3], 0.3),
    ]
}

impl Default for HomesimConfig {
    /// The chapter's scale: three evaluation runs with 5147 images in all and
    /// a training run of 1000 images in the first evaluation run's home.
    fn default() -> Self {
        Self {
            seed: 20_090_415,
            camera: CameraConfig::default(),
            render: RenderConfig::default(),
            homes: chapter_homes(),
            runs: chapter_runs([1911, 1660, 1576, 1000]),
            shared_fraction: 0.0,
            people: 2,
            lighting_change: 0.3,
            lighting_drift: 0.08,
            moved_fraction: 0.5,
            ground_truth_noise: GroundTruthNoise::default(),
            robot_radius_m: 0.25,
            speed_m_per_s: 0.3,
            texture_px: 256,
        }
    }
}

impl HomesimConfig {
    /// The chapter's homes with a few hundred images in all (120 + 100 + 100
    /// evaluation, 80 training) at full resolution and a 1 s time step.
    pub fn quick() -> Self {
        let mut config = Self {
            runs: chapter_runs([120, 100, 100, 80]),
            ..Self::default()
        };
        for run in &mut config.runs {
            run.time_step_s = 1.0;
        }
        config
    }

    /// For tests: the chapter's three homes, small (4–5 rooms), 64 images of
    /// 256 × 64 pixels and 64-pixel textures; renders in about a second. The
    /// training run (24 images) is long enough to hold pairs more than 4 m
    /// apart, which the same-place measures need.
    pub fn tiny() -> Self {
        let mut config = Self {
            camera: CameraConfig {
                width_px: 256,
                height_px: 64,
                ..CameraConfig::default()
            },
            runs: chapter_runs([16, 12, 12, 24]),
            texture_px: 64,
            ..Self::default()
        };
        for home in &mut config.homes {
            home.rooms_min = 4;
            home.rooms_max = 5;
        }
        for run in &mut config.runs {
            run.time_step_s = 2.0;
        }
        config
    }

    /// A stable hash of the whole config (blake3 of its canonical JSON with
    /// sorted keys, hex): independent of field order, build and platform.
    pub fn stable_hash(&self) -> String {
        let value = serde_json::to_value(self).expect("a config always serialises to JSON");
        // serde_json's Map is a BTreeMap (no preserve_order feature), so keys are sorted.
        blake3::hash(value.to_string().as_bytes())
            .to_hex()
            .to_string()
    }

    /// Checks every range; the error names the offending field.
    pub fn validate(&self) -> Result<(), HomesimError> {
        let c = &self.camera;
        check_u32("camera.width_px", c.width_px, 16, 16384)?;
        check_u32("camera.height_px", c.height_px, 8, 8192)?;
        check_f64("camera.elevation_top_deg", c.elevation_top_deg, 1.0, 89.0)?;
        check_f64(
            "camera.elevation_bottom_deg",
            c.elevation_bottom_deg,
            -89.0,
            -1.0,
        )?;
        check_f64("camera.height_m", c.height_m, 0.2, 2.0)?;
        let r = &self.render;
        check_u32("render.supersampling", r.supersampling, 1, 4)?;
        check_f64("render.exposure", r.exposure, 0.01, 100.0)?;
        check_f64("render.gamma", r.gamma, 1.0, 3.0)?;
        check_f64("render.noise_sigma", r.noise_sigma, 0.0, 50.0)?;
        check_f64("render.blur_sigma_px", r.blur_sigma_px, 0.0, 2.0)?;
        check_f64("render.lamp_power", r.lamp_power, 0.0, 10.0)?;
        check_f64("shared_fraction", self.shared_fraction, 0.0, 1.0)?;
        check_u32("people", self.people, 0, 20)?;
        check_f64("lighting_change", self.lighting_change, 0.0, 1.0)?;
        check_f64("lighting_drift", self.lighting_drift, 0.0, 1.0)?;
        check_f64("moved_fraction", self.moved_fraction, 0.0, 1.0)?;
        check_f64(
            "ground_truth_noise.position_m",
            self.ground_truth_noise.position_m,
            0.0,
            1.0,
        )?;
        check_f64(
            "ground_truth_noise.heading_deg",
            self.ground_truth_noise.heading_deg,
            0.0,
            10.0,
        )?;
        check_f64("robot_radius_m", self.robot_radius_m, 0.05, 0.35)?;
        check_f64("speed_m_per_s", self.speed_m_per_s, 0.05, 2.0)?;
        if !self.texture_px.is_power_of_two() || !(32..=1024).contains(&self.texture_px) {
            return Err(invalid(
                "texture_px",
                self.texture_px,
                "a power of two in 32..=1024",
            ));
        }
        if self.homes.is_empty() {
            return Err(invalid("homes", "[]", "at least one home"));
        }
        for (i, h) in self.homes.iter().enumerate() {
            let field = |name: &str| format!("homes[{i}].{name}");
            if h.name.is_empty() || self.homes[..i].iter().any(|o| o.name == h.name) {
                return Err(invalid(&field("name"), &h.name, "a unique non-empty name"));
            }
            check_u32(&field("rooms_min"), h.rooms_min, 3, 10)?;
            check_u32(&field("rooms_max"), h.rooms_max, h.rooms_min, 10)?;
            check_f64(&field("clutter"), h.clutter, 0.0, 1.0)?;
        }
        if self.runs.is_empty() {
            return Err(invalid("runs", "[]", "at least one run"));
        }
        for (i, r) in self.runs.iter().enumerate() {
            let field = |name: &str| format!("runs[{i}].{name}");
            if r.name.is_empty() || self.runs[..i].iter().any(|o| o.name == r.name) {
                return Err(invalid(&field("name"), &r.name, "a unique non-empty name"));
            }
            if !self.homes.iter().any(|h| h.name == r.home) {
                return Err(invalid(
                    &field("home"),
                    &r.home,
                    "the name of a listed home",
                ));
            }
            check_f64(&field("time_step_s"), r.time_step_s, 0.01, 60.0)?;
            check_f64(&field("dynamics"), r.dynamics, 0.0, 1.0)?;
            match (r.images, r.duration_s) {
                (Some(n), None) => check_u32(&field("images"), n, 1, 1_000_000)?,
                (None, Some(d)) => check_f64(&field("duration_s"), d, 0.0, 1.0e6)?,
                _ => {
                    return Err(invalid(
                        &field("images"),
                        format!("{:?} with duration_s {:?}", r.images, r.duration_s),
                        "exactly one of images and duration_s",
                    ));
                }
            }
        }
        Ok(())
    }
}

impl RunSpec {
    /// The number of images this run records.
    pub fn image_count(&self) -> usize {
        match (self.images, self.duration_s) {
            (Some(n), _) => n as usize,
            (None, Some(d)) => (d / self.time_step_s).floor() as usize + 1,
            (None, None) => 0,
        }
    }
}

fn invalid(field: &str, value: impl std::fmt::Display, expected: &'static str) -> HomesimError {
    HomesimError::InvalidConfig {
        field: field.to_string(),
        value: value.to_string(),
        expected,
    }
}

fn check_u32(field: &str, value: u32, min: u32, max: u32) -> Result<(), HomesimError> {
    if (min..=max).contains(&value) {
        Ok(())
    } else {
        Err(out_of_range(field, value, min as f64, max as f64))
    }
}

fn check_f64(field: &str, value: f64, min: f64, max: f64) -> Result<(), HomesimError> {
    if value.is_finite() && value >= min && value <= max {
        Ok(())
    } else {
        Err(out_of_range(field, value, min, max))
    }
}

fn out_of_range(field: &str, value: impl std::fmt::Display, min: f64, max: f64) -> HomesimError {
    HomesimError::OutOfRange {
        field: field.to_string(),
        value: value.to_string(),
        min,
        max,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_the_chapter_scale() {
        let config = HomesimConfig::default();
        config.validate().expect("default is valid");
        let evaluation: usize = config
            .runs
            .iter()
            .filter(|r| r.role == RunRole::Evaluation)
            .map(RunSpec::image_count)
            .sum();
        assert_eq!(evaluation, 5147);
        let names: Vec<&str> = config.runs.iter().map(|r| r.name.as_str()).collect();
        assert_eq!(names, ["almere4", "spaan1", "biron1", "almere1"]);
        assert!(config.homes[2].feature_poor && config.homes[0].feature_poor_hallway);
        HomesimConfig::quick().validate().expect("quick is valid");
        HomesimConfig::tiny().validate().expect("tiny is valid");
        let tiny: usize = HomesimConfig::tiny()
            .runs
            .iter()
            .map(RunSpec::image_count)
            .sum();
        assert!((30..=80).contains(&tiny), "{tiny}");
    }

    #[test]
    fn validate_names_the_field() {
        let mut config = HomesimConfig::tiny();
        config.runs[1].dynamics = 1.5;
        match config.validate() {
            Err(HomesimError::OutOfRange { field, .. }) => assert_eq!(field, "runs[1].dynamics"),
            other => panic!("unexpected {other:?}"),
        }
        let mut config = HomesimConfig::tiny();
        config.runs[0].home = "nowhere".into();
        match config.validate() {
            Err(HomesimError::InvalidConfig { field, value, .. }) => {
                assert_eq!(
                    (field.as_str(), value.as_str()),
                    ("runs[0].home", "nowhere")
                )
            }
            other => panic!("unexpected {other:?}"),
        }
        let mut config = HomesimConfig::tiny();
        config.runs[2].duration_s = Some(10.0);
        assert!(
            matches!(config.validate(), Err(HomesimError::InvalidConfig { field, .. }) if field == "runs[2].images")
        );
        let mut config = HomesimConfig::tiny();
        config.texture_px = 100;
        assert!(
            matches!(config.validate(), Err(HomesimError::InvalidConfig { field, .. }) if field == "texture_px")
        );
        let mut config = HomesimConfig::tiny();
        config.camera.height_m = f64::NAN;
        assert!(
            matches!(config.validate(), Err(HomesimError::OutOfRange { field, .. }) if field == "camera.height_m")
        );
    }

    #[test]
    fn presets_round_trip_through_toml() {
        for config in [
            HomesimConfig::default(),
            HomesimConfig::quick(),
            HomesimConfig::tiny(),
        ] {
            let text = toml::to_string(&config).expect("serialises");
            let back: HomesimConfig = toml::from_str(&text).expect("parses");
            assert_eq!(back, config);
        }
        let training: RunSpec =
            toml::from_str("role = \"training\"\nimages = 5\n").expect("parses");
        assert_eq!(
            (training.role, training.images),
            (RunRole::Training, Some(5))
        );
    }

    #[test]
    fn duration_gives_the_image_count() {
        let spec = RunSpec {
            images: None,
            duration_s: Some(10.0),
            time_step_s: 0.5,
            ..RunSpec::default()
        };
        // Images at t = 0, 0.5, ..., 10: 21 of them.
        assert_eq!(spec.image_count(), 21);
    }

    #[test]
    fn stable_hash_ignores_field_order_and_sees_values() {
        let a: HomesimConfig = toml::from_str(
            "seed = 7\nshared_fraction = 0.3\n[camera]\nwidth_px = 512\nheight_px = 128\n",
        )
        .expect("parses");
        let b: HomesimConfig = toml::from_str(
            "shared_fraction = 0.3\n[camera]\nheight_px = 128\nwidth_px = 512\n[render]\n\n[ground_truth_noise]\n",
        )
        .expect("parses");
        let b = HomesimConfig { seed: 7, ..b };
        assert_eq!(a.stable_hash(), b.stable_hash());
        assert_eq!(a.stable_hash().len(), 64);
        let c = HomesimConfig {
            seed: 8,
            ..a.clone()
        };
        assert_ne!(a.stable_hash(), c.stable_hash());
        let unknown = toml::from_str::<HomesimConfig>("sede = 7\n");
        assert!(unknown.is_err());
    }
}
