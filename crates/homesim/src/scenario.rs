//! A scenario: the generated homes and runs with everything needed to
//! render any image of any run (`docs/homes.md` §1–§3, §7).

use dataset::{Equirectangular, RunRole, WorldPose, wrap_angle};
use image::GrayImage;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};
use rand_pcg::Pcg64Mcg;

use crate::config::HomesimConfig;
use crate::home::{self, Furniture, Home, unreachable_room};
use crate::path::{self, Grid, Motion, Path, State};
use crate::scene::{Block, Library, Mapping, MatId, Material, Rect, mix};
use crate::texture::{Texture, TextureSpec};
use crate::{HomesimError, render};

/// Salts that keep the seed streams of different purposes apart.
const RUN_SALT: u64 = 0x52_55_4e;
const PERSON_SALT: u64 = 0x50_45_52;
const TRUTH_SALT: u64 = 0x47_54;
/// Extra margin the planner keeps on top of the robot radius, metres.
const PLAN_MARGIN_M: f64 = 0.05;

/// One recorded image of a run: when and where it was taken.
#[derive(Clone, Debug, PartialEq)]
pub struct Shot {
    /// Time since the start of the run, seconds.
    pub t_s: f64,
    /// The pose the image is rendered from.
    pub true_pose: WorldPose,
    /// The pose written as ground truth (true pose plus the configured noise).
    pub recorded_pose: WorldPose,
    /// Name of the room the robot is in.
    pub room: Option<String>,
}

/// One drive of the robot through a home.
#[derive(Clone, Debug)]
pub struct SimRun {
    /// Unique name ("almere4").
    pub name: String,
    /// Name of the home.
    pub home: String,
    /// Index of the home in [`Scenario::homes`].
    pub home_index: usize,
    /// Evaluation or training.
    pub role: RunRole,
    /// The run's level of dynamic change in [0, 1].
    pub dynamics: f64,
    /// The furniture as this run finds it (some pieces moved).
    pub furniture: Vec<Furniture>,
    /// The images, one per time step.
    pub images: Vec<Shot>,
}

/// A test hook: a small bright cube floating at a known point of a home,
/// drawn in every image of every run of that home.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Marker {
    /// Centre of the cube in the home's world frame, metres (z above the floor).
    pub position_m: [f64; 3],
    /// Edge length, metres.
    pub size_m: f64,
}

/// A person walking through a home during a run: an upright textured box.
pub(crate) struct Walker {
    path: Path,
    states: Vec<State>,
    pub(crate) half_m: f64,
    pub(crate) height_m: f64,
    pub(crate) clothes: MatId,
    pub(crate) hair: MatId,
}

impl Walker {
    /// Where the person stands at time `t`.
    pub(crate) fn rect_at(&self, t_s: f64) -> Rect {
        let st = path::state_at(&self.states, t_s);
        let (x, y) = self.path.at(st.s_m);
        Rect::new(
            x - self.half_m,
            y - self.half_m,
            x + self.half_m,
            y + self.half_m,
        )
    }
}

/// The lighting of one run: a gain and light direction that change between
/// runs, and a slow sinusoidal drift of the gain within a run.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Lighting {
    pub(crate) gain: f64,
    pub(crate) azimuth_rad: f64,
    drift_amplitude: f64,
    drift_period_s: f64,
    drift_phase_rad: f64,
}

impl Lighting {
    pub(crate) fn gain_at(&self, t_s: f64) -> f64 {
        self.gain
            * (1.0
                + self.drift_amplitude
                    * (std::f64::consts::TAU * t_s / self.drift_period_s + self.drift_phase_rad)
                        .sin())
    }
}

/// What the renderer needs of one run besides the home.
pub(crate) struct RunScene {
    /// Walls, lintels, windows, posters and this run's furniture.
    pub(crate) blocks: Vec<Block>,
    pub(crate) people: Vec<Walker>,
    pub(crate) lighting: Lighting,
}

/// The generated homes and runs. Cheap to query; [`Scenario::render`] draws
/// any image as a pure function of the scenario.
pub struct Scenario {
    pub(crate) config: HomesimConfig,
    pub(crate) camera: Equirectangular,
    pub(crate) homes: Vec<Home>,
    pub(crate) runs: Vec<SimRun>,
    pub(crate) scenes: Vec<RunScene>,
    pub(crate) materials: Vec<Material>,
    pub(crate) textures: Vec<Texture>,
    /// What each texture was built from (same order as `textures`).
    #[cfg(test)]
    pub(crate) specs: Vec<TextureSpec>,
    pub(crate) markers: Vec<Vec<Block>>,
    marker_material: MatId,
}

impl Scenario {
    /// Generates homes, runs, paths and textures (no images). Validates the
    /// config first.
    pub fn generate(config: &HomesimConfig) -> Result<Self, HomesimError> {
        config.validate()?;
        let camera = Equirectangular::centred(
            config.camera.width_px,
            config.camera.height_px,
            config.camera.elevation_top_deg.to_radians(),
            config.camera.elevation_bottom_deg.to_radians(),
        )?;
        let mut lib = Library::default();
        let marker_material =
            lib.material(TextureSpec::Uniform { albedo: 1.0 }, Mapping::Fit, true);
        let homes = (0..config.homes.len())
            .map(|h| home::generate(config, h, &mut lib))
            .collect::<Result<Vec<_>, _>>()?;
        let mut runs = Vec::new();
        let mut scenes = Vec::new();
        for index in 0..config.runs.len() {
            let (run, scene) = make_run(config, index, &homes, &mut lib)?;
            runs.push(run);
            scenes.push(scene);
        }
        let textures = lib.build_textures(config.texture_px)?;
        Ok(Self {
            config: config.clone(),
            camera,
            markers: vec![Vec::new(); homes.len()],
            homes,
            runs,
            scenes,
            materials: lib.materials,
            textures,
            #[cfg(test)]
            specs: lib.specs,
            marker_material,
        })
    }

    /// The config this scenario was generated from.
    pub fn config(&self) -> &HomesimConfig {
        &self.config
    }

    /// The camera every image is rendered with.
    pub fn camera(&self) -> &Equirectangular {
        &self.camera
    }

    /// The homes, in config order.
    pub fn homes(&self) -> &[Home] {
        &self.homes
    }

    /// The runs, in config order.
    pub fn runs(&self) -> &[SimRun] {
        &self.runs
    }

    /// Test hook: adds a marker to home `home` (drawn from now on).
    pub fn add_marker(&mut self, home: usize, marker: Marker) -> Result<(), HomesimError> {
        let count = self.homes.len();
        let list = self
            .markers
            .get_mut(home)
            .ok_or(HomesimError::IndexOutOfRange {
                what: "home",
                index: home,
                len: count,
            })?;
        let h = marker.size_m / 2.0;
        let [x, y, z] = marker.position_m;
        list.push(Block::uniform(
            Rect::new(x - h, y - h, x + h, y + h),
            z - h,
            z + h,
            self.marker_material,
        ));
        Ok(())
    }

    /// Renders image `image` of run `run`: an 8-bit grey equirectangular
    /// panorama. A pure function of the scenario: the same bytes on any
    /// thread, in any order.
    ///
    /// # Panics
    /// If an index is out of range (see [`Scenario::try_render`]).
    pub fn render(&self, run: usize, image: usize) -> GrayImage {
        match self.try_render(run, image) {
            Ok(img) => img,
            Err(e) => panic!("Scenario::render: {e}"),
        }
    }

    /// [`Scenario::render`] with an error for out-of-range indices.
    pub fn try_render(&self, run: usize, image: usize) -> Result<GrayImage, HomesimError> {
        let r = self.runs.get(run).ok_or(HomesimError::IndexOutOfRange {
            what: "run",
            index: run,
            len: self.runs.len(),
        })?;
        if image >= r.images.len() {
            return Err(HomesimError::IndexOutOfRange {
                what: "image",
                index: image,
                len: r.images.len(),
            });
        }
        Ok(render::render(self, run, image))
    }
}

/// Moves some movable furniture, plans the robot's tours and the people's
/// walks, and samples the images.
fn make_run(
    config: &HomesimConfig,
    index: usize,
    homes: &[Home],
    lib: &mut Library,
) -> Result<(SimRun, RunScene), HomesimError> {
    let spec = &config.runs[index];
    let home_index = config
        .homes
        .iter()
        .position(|h| h.name == spec.home)
        .expect("validate() checked that every run names a home");
    let home = &homes[home_index];
    let mut rng = Pcg64Mcg::seed_from_u64(mix(&[config.seed, RUN_SALT, index as u64]));
    let dynamics = spec.dynamics;
    let clear = config.robot_radius_m + PLAN_MARGIN_M;

    let mut furniture = home.furniture.clone();
    for i in 0..furniture.len() {
        if !furniture[i].movable || !rng.random_bool(config.moved_fraction * dynamics) {
            continue;
        }
        for _ in 0..20 {
            let (dx, dy) = (rng.random_range(-0.6..0.6), rng.random_range(-0.6..0.6));
            let moved = furniture[i].moved_by(dx, dy);
            if home.furniture_fits(moved.room, &moved.rect, &furniture, Some(i), 0.65) {
                furniture[i] = moved;
                break;
            }
        }
    }
    let mut grid = Grid::new(&home.footprint, &home.obstacles(&furniture));
    if unreachable_room(home, &grid, clear).is_some() {
        furniture = home.furniture.clone();
        grid = Grid::new(&home.footprint, &home.obstacles(&furniture));
    }

    let count = spec.image_count();
    let duration = (count.saturating_sub(1)) as f64 * spec.time_step_s;
    let robot = Motion {
        speed_m_per_s: config.speed_m_per_s,
        accel_m_per_s2: 0.3,
        turn_rad_per_s: 0.6,
    };
    let start_room = rng.random_range(0..home.rooms.len());
    let (path, states) = walk(
        home,
        &grid,
        &mut rng,
        start_room,
        &robot,
        clear,
        config.robot_radius_m + 0.02,
        duration,
        true,
    )
    .ok_or_else(|| HomesimError::Generation {
        home: home.name.clone(),
        reason: format!("no collision-free tour for run {}", spec.name),
    })?;
    let wobble: [f64; 2] = [rng.random_range(0.0..6.3), rng.random_range(0.0..6.3)];

    let noise_xy = Normal::new(0.0, config.ground_truth_noise.position_m)
        .expect("validated: finite, non-negative");
    let noise_psi = Normal::new(0.0, config.ground_truth_noise.heading_deg.to_radians())
        .expect("validated: finite, non-negative");
    let images = (0..count)
        .map(|k| {
            let t = k as f64 * spec.time_step_s;
            let st = path::state_at(&states, t);
            let (x, y) = path.at(st.s_m);
            let psi = st.psi_rad
                + 0.015 * (std::f64::consts::TAU * t / 6.1 + wobble[0]).sin()
                + 0.01 * (std::f64::consts::TAU * t / 2.7 + wobble[1]).sin();
            let true_pose = WorldPose {
                x_m: x,
                y_m: y,
                psi_rad: wrap_angle(psi),
            };
            let mut gt =
                Pcg64Mcg::seed_from_u64(mix(&[config.seed, TRUTH_SALT, index as u64, k as u64]));
            let recorded_pose = WorldPose {
                x_m: x + noise_xy.sample(&mut gt),
                y_m: y + noise_xy.sample(&mut gt),
                psi_rad: wrap_angle(psi + noise_psi.sample(&mut gt)),
            };
            Shot {
                t_s: t,
                true_pose,
                recorded_pose,
                room: home.room_at(x, y).map(|r| home.rooms[r].name.clone()),
            }
        })
        .collect();

    let people_count = (config.people as f64 * dynamics).round() as usize;
    let walker_motion = Motion {
        speed_m_per_s: 0.7,
        accel_m_per_s2: 1.0,
        turn_rad_per_s: 2.5,
    };
    let mut people = Vec::new();
    for p in 0..people_count {
        let mut prng =
            Pcg64Mcg::seed_from_u64(mix(&[config.seed, PERSON_SALT, index as u64, p as u64]));
        let half = 0.2;
        let start = prng.random_range(0..home.rooms.len());
        let Some((path, states)) = walk(
            home,
            &grid,
            &mut prng,
            start,
            &walker_motion,
            half + 0.1,
            half + 0.05,
            duration,
            false,
        ) else {
            continue;
        };
        let seed = prng.random::<u64>();
        let clothes = lib.material(TextureSpec::Person { seed }, Mapping::Fit, false);
        let hair = lib.material(
            TextureSpec::Paint {
                albedo: prng.random_range(0.03..0.4),
                seed,
            },
            Mapping::Tiled { size_m: 1.0 },
            false,
        );
        people.push(Walker {
            path,
            states,
            half_m: half,
            height_m: prng.random_range(1.6..1.9),
            clothes,
            hair,
        });
    }

    let change = config.lighting_change * dynamics;
    let home_light =
        (mix(&[config.seed, home_index as u64, 0x11]) >> 11) as f64 / (1u64 << 53) as f64;
    let lighting = Lighting {
        gain: 1.0 + change * rng.random_range(-0.8..0.8),
        azimuth_rad: home_light * std::f64::consts::TAU + change * rng.random_range(-3.0..3.0),
        drift_amplitude: config.lighting_drift * dynamics,
        drift_period_s: rng.random_range(300.0..900.0),
        drift_phase_rad: rng.random_range(0.0..std::f64::consts::TAU),
    };

    let mut blocks = home.fixed.clone();
    blocks.extend(furniture.iter().flat_map(|f| f.parts.iter().copied()));
    let run = SimRun {
        name: spec.name.clone(),
        home: home.name.clone(),
        home_index,
        role: spec.role,
        dynamics,
        furniture,
        images,
    };
    Ok((
        run,
        RunScene {
            blocks,
            people,
            lighting,
        },
    ))
}

/// Tours from room to room (depth-first through the doors, then again from
/// where the last tour ended) until the timeline covers `duration_s`.
/// Waypoints: a free point near each room's centre (jittered per visit);
/// legs: A* with clearance `plan_clear`; smoothing keeps `keep_clear`.
/// `robot`: stops at sharp turns and now and then, slow in doorways and on
/// random stretches. Otherwise (people): random rooms, a pause at each.
#[allow(clippy::too_many_arguments)]
fn walk(
    home: &Home,
    grid: &Grid,
    rng: &mut Pcg64Mcg,
    start_room: usize,
    motion: &Motion,
    plan_clear: f64,
    keep_clear: f64,
    duration_s: f64,
    robot: bool,
) -> Option<(Path, Vec<State>)> {
    // Waypoints only in cells connected to the hallway: a free cell in a
    // pocket between furniture would have no path to the rest.
    let hall = home.interior(0);
    let reach = grid.reachable(
        grid.free_cell_near(&hall, hall.centre_m(), plan_clear, None)?,
        plan_clear,
    );
    let mut points: Vec<(f64, f64)> = Vec::new();
    let mut junctions: Vec<usize> = Vec::new();
    let mut room = start_room;
    let mut current: Option<usize> = None;
    let mut stops: Vec<(usize, f64)> = Vec::new();
    let mut slow_stretches: Vec<(f64, f64)> = Vec::new();
    for _ in 0..200 {
        let order = if robot {
            tour_order(home, rng, room)
        } else {
            (0..6)
                .map(|_| rng.random_range(0..home.rooms.len()))
                .collect()
        };
        // The tour starts where the previous one ended (a pinned waypoint).
        let mut tour: Vec<(f64, f64)> = points.last().copied().into_iter().collect();
        let mut tour_junctions: Vec<usize> = if tour.is_empty() { Vec::new() } else { vec![0] };
        for &r in &order {
            let interior = home.interior(r);
            let (cx, cy) = interior.centre_m();
            let target = (
                cx + rng.random_range(-0.3..0.3) * interior.width_m(),
                cy + rng.random_range(-0.3..0.3) * interior.depth_m(),
            );
            let cell = grid
                .free_cell_near(&interior, target, plan_clear + 0.1, Some(&reach))
                .or_else(|| grid.free_cell_near(&interior, target, plan_clear, Some(&reach)))?;
            match current {
                None => {
                    tour.push(grid.point(cell));
                    tour_junctions.push(0);
                }
                Some(from) if from == cell => continue,
                Some(from) => {
                    let leg = grid.plan(from, cell, plan_clear)?;
                    tour.extend(leg.into_iter().skip(1));
                    tour_junctions.push(tour.len() - 1);
                }
            }
            current = Some(cell);
        }
        room = order.last().copied().unwrap_or(room);
        // Thin the 5 cm grid path to 15 cm, keeping the waypoints, then smooth.
        // Waypoints where the path turns sharply (or reverses out of a room)
        // stay put: the robot stops and turns there. Gentle ones are rounded.
        let sharp_at = |i: usize| {
            let (a, b, c) = (
                tour[i.saturating_sub(3)],
                tour[i],
                tour[(i + 3).min(tour.len() - 1)],
            );
            let a_in = (b.1 - a.1).atan2(b.0 - a.0);
            let a_out = (c.1 - b.1).atan2(c.0 - b.0);
            wrap_angle(a_out - a_in).abs() > 1.0
        };
        let mut thinned = Vec::new();
        let mut is_waypoint = Vec::new();
        let mut pinned = Vec::new();
        for (i, p) in tour.iter().enumerate() {
            let waypoint = tour_junctions.contains(&i);
            if waypoint || i % 3 == 0 || i + 1 == tour.len() {
                is_waypoint.push(waypoint);
                pinned.push(waypoint && (i == 0 || i + 1 == tour.len() || sharp_at(i)));
                thinned.push(*p);
            }
        }
        path::smooth(&mut thinned, &pinned, grid, keep_clear, 120);
        let offset = points.len();
        let skip_first = usize::from(offset > 0);
        for (i, &waypoint) in is_waypoint.iter().enumerate().skip(skip_first) {
            if waypoint {
                junctions.push(offset + i - skip_first);
            }
        }
        points.extend(thinned.into_iter().skip(skip_first));
        if points.len() < 2 {
            continue;
        }
        let path = Path::new(points.clone(), &junctions);
        // Stops at the new waypoints: sharp turns always, otherwise now and then.
        for &j in &junctions {
            if j == 0
                || j + 1 >= points.len()
                || j + 1 < offset
                || stops.iter().any(|&(s, _)| s == j)
            {
                continue;
            }
            let before = points[j.saturating_sub(2)];
            let after = points[(j + 2).min(points.len() - 1)];
            let here = points[j];
            let a_in = (here.1 - before.1).atan2(here.0 - before.0);
            let a_out = (after.1 - here.1).atan2(after.0 - here.0);
            let sharp = wrap_angle(a_out - a_in).abs() > 1.0;
            let wait = if !robot {
                Some(rng.random_range(1.0..5.0))
            } else if sharp {
                Some(rng.random_range(0.5..2.0))
            } else if rng.random_bool(0.35) {
                Some(rng.random_range(2.0..6.0))
            } else {
                None
            };
            if let Some(w) = wait {
                stops.push((j, w));
            }
        }
        if robot {
            let (lo, hi) = (path.s[offset.saturating_sub(1)], path.length_m());
            if hi > lo + 1.0 {
                let a = rng.random_range(lo..hi);
                slow_stretches.push((a, a + rng.random_range(1.0..3.0)));
            }
        }
        let stop_s: Vec<(f64, f64)> = stops.iter().map(|&(j, w)| (path.s[j], w)).collect();
        let slow = |s: f64| {
            if !robot {
                return 1.0;
            }
            let (x, y) = path.at(s);
            let door = if grid.clearance_at(x, y) < 0.55 {
                0.5
            } else {
                1.0
            };
            let stretch = if slow_stretches.iter().any(|&(a, b)| s >= a && s <= b) {
                0.4
            } else {
                1.0
            };
            door * stretch
        };
        let states = path::drive(&path, motion, slow, &stop_s, 0.0, 0.05);
        if states.last().is_some_and(|st| st.t_s >= duration_s) {
            return Some((path, states));
        }
    }
    None
}

/// Depth-first order of the rooms from `start` through the doors, with the
/// returns through already visited rooms, ending at the last new room.
fn tour_order(home: &Home, rng: &mut Pcg64Mcg, start: usize) -> Vec<usize> {
    let mut order = Vec::new();
    let mut seen = vec![false; home.rooms.len()];
    fn visit(
        home: &Home,
        rng: &mut Pcg64Mcg,
        room: usize,
        seen: &mut [bool],
        order: &mut Vec<usize>,
    ) {
        seen[room] = true;
        order.push(room);
        let mut next = home.neighbours(room);
        for i in (1..next.len()).rev() {
            let j = rng.random_range(0..=i);
            next.swap(i, j);
        }
        for n in next {
            if !seen[n] {
                visit(home, rng, n, seen, order);
                order.push(room);
            }
        }
    }
    visit(home, rng, start, &mut seen, &mut order);
    // Drop the trailing returns after the last newly visited room.
    let mut first_visits = vec![false; home.rooms.len()];
    let mut last_new = 0;
    for (i, &r) in order.iter().enumerate() {
        if !first_visits[r] {
            first_visits[r] = true;
            last_new = i;
        }
    }
    order.truncate(last_new + 1);
    order
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;

    use super::*;

    /// The content keys (texture seeds, photo cells) of everything drawn in
    /// each home: its walls, floors, ceiling, windows, pictures, furniture
    /// and clutter in every run, and the people walking through it.
    fn content_per_home(scn: &Scenario) -> Vec<BTreeSet<(u64, u64)>> {
        let mut out = vec![BTreeSet::new(); scn.homes.len()];
        let mut add = |home: usize, mat: MatId| {
            let texture = scn.materials[mat.0 as usize].texture as usize;
            if let Some(key) = scn.specs[texture].content() {
                out[home].insert(key);
            }
        };
        let add_block = |home: usize, b: &Block, add: &mut dyn FnMut(usize, MatId)| {
            for &m in b.sides.iter().chain(b.top.iter()).chain(b.bottom.iter()) {
                add(home, m);
            }
        };
        for (h, home) in scn.homes.iter().enumerate() {
            for &m in home.floors.iter().chain([&home.ceiling]) {
                add(h, m);
            }
            for b in home
                .fixed
                .iter()
                .chain(home.furniture.iter().flat_map(|f| &f.parts))
            {
                add_block(h, b, &mut add);
            }
        }
        for (run, scene) in scn.runs.iter().zip(&scn.scenes) {
            for b in &scene.blocks {
                add_block(run.home_index, b, &mut add);
            }
            for p in &scene.people {
                add(run.home_index, p.clothes);
                add(run.home_index, p.hair);
            }
        }
        out
    }

    fn chapter_homes(shared_fraction: f64) -> Scenario {
        let mut config = HomesimConfig {
            shared_fraction,
            ..HomesimConfig::default()
        };
        for run in &mut config.runs {
            run.images = Some(4);
        }
        Scenario::generate(&config).expect("the chapter's homes generate")
    }

    #[test]
    fn no_texture_seed_or_photo_cell_appears_in_two_homes() {
        let content = content_per_home(&chapter_homes(0.0));
        for (h, set) in content.iter().enumerate() {
            assert!(set.len() > 50, "home {h} has only {} textures", set.len());
        }
        // The furnished homes crop photos (rugs, pictures), from their own cells.
        for set in &content[..2] {
            assert!(set.iter().filter(|&&(kind, _)| kind > 0).count() >= 3);
        }
        for a in 0..content.len() {
            for b in a + 1..content.len() {
                let shared: Vec<_> = content[a].intersection(&content[b]).collect();
                assert!(shared.is_empty(), "homes {a} and {b} share {shared:?}");
            }
        }
        // The check can fail: with the shared pool on, homes do share.
        let pooled = content_per_home(&chapter_homes(0.5));
        assert!(pooled[0].intersection(&pooled[1]).next().is_some());
    }
}
