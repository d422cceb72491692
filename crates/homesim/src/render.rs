//! The panoramic renderer: a column-wise ray caster (`docs/homes.md` §4).
//!
//! Every surface is either vertical (box sides) or horizontal (floor,
//! ceiling, box tops and bottoms). So one horizontal ray per sub-column finds
//! all boxes it passes, sorted by distance, and each sub-row then only has to
//! find the first box whose side, top or bottom its elevation meets, or else
//! the floor or ceiling. Pixels average `supersampling²` rays; textures are
//! sampled bilinearly on the mip level that matches the ray's footprint.
//! Then exposure, the gamma curve and seeded sensor noise.

use image::GrayImage;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use rand_pcg::Pcg64Mcg;

use crate::config::HomesimConfig;
use crate::scenario::Scenario;
use crate::scene::{Block, Mapping, MatId, mix};
use crate::texture::Texture;

const NOISE_SALT: u64 = 0x4e_4f_49;
/// Entries of the gamma table, indexed by the square root of radiance (fine steps in the shadows).
const LUT_SIZE: usize = 4096;
/// No face is seen more obliquely than this cosine for mip selection.
const MIN_COS: f64 = 0.2;
/// Share of the old single-light model kept as daylight and ambient; the
/// room lamps give the rest of the light.
const DAYLIGHT: f64 = 0.6;
/// Ambient occlusion: how much darker a surface gets where it meets the
/// floor, the ceiling or a wall, and over what distance, metres.
const AO_DEPTH: f32 = 0.3;
const AO_REACH_M: f32 = 0.3;

/// A box met by a horizontal ray: where the ray enters and leaves its
/// footprint, and through which side (`None` if the camera stands above or
/// below it).
#[derive(Clone, Copy)]
struct Hit {
    t_in: f64,
    t_out: f64,
    block: u32,
    face: Option<u8>,
}

/// What one ray sees.
enum Surface {
    /// A box side: index into the column's hits.
    Side {
        hit: usize,
    },
    Top {
        block: u32,
        t: f64,
    },
    Bottom {
        block: u32,
        t: f64,
    },
    Floor,
    Ceiling,
}

/// Per sub-row constants.
struct Row {
    tan_e: f64,
    /// 1 / cos²(elevation): how much a side's footprint grows off the horizon.
    sec_sq_e: f64,
    /// Horizontal distance to the floor (looking down) or ceiling (looking up).
    t_plane: f64,
    /// Footprint of a ray on the floor or ceiling, metres.
    plane_foot_m: f64,
    /// Footprint on a box top or bottom per metre of horizontal distance.
    top_foot_per_m: f64,
}

pub(crate) fn render(scn: &Scenario, run: usize, image: usize) -> GrayImage {
    let config = &scn.config;
    let cam = &scn.camera;
    let (w, h) = (cam.width() as usize, cam.height() as usize);
    let ss = config.render.supersampling as usize;
    let sim = &scn.runs[run];
    let scene = &scn.scenes[run];
    let home = &scn.homes[sim.home_index];
    let shot = &sim.images[image];
    let pose = shot.true_pose;
    let cam_h = config.camera.height_m;
    let wall_h = home.wall_height_m;

    let mut blocks: Vec<Block> = scene.blocks.clone();
    for person in &scene.people {
        let rect = person.rect_at(shot.t_s);
        // Departure from reality: people step through the robot rather than
        // enclosing the camera.
        if rect.grown(0.1).contains(pose.x_m, pose.y_m) {
            continue;
        }
        blocks.push(Block {
            rect,
            z0_m: 0.0,
            z1_m: person.height_m,
            sides: [person.clothes; 4],
            top: Some(person.hair),
            bottom: None,
        });
    }
    blocks.extend(scn.markers[sim.home_index].iter().copied());

    // Daylight: Lambertian shading by one distant light above the horizon,
    // plus ambient, at DAYLIGHT of its full strength; the rooms' lamps add
    // the rest (`Ctx::lamp`).
    let gain = scene.lighting.gain_at(shot.t_s) as f32;
    let (sin_l, cos_l) = 40f64.to_radians().sin_cos();
    let az = scene.lighting.azimuth_rad;
    let light = [az.cos() * cos_l, az.sin() * cos_l, sin_l];
    let lambert = |n: [f64; 3]| {
        let d = n[0] * light[0] + n[1] * light[1] + n[2] * light[2];
        (DAYLIGHT * (0.35 + 0.65 * d.max(0.0))) as f32
    };
    // −x, +x, −y, +y sides, top, bottom, floor, ceiling.
    let shade = [
        lambert([-1.0, 0.0, 0.0]),
        lambert([1.0, 0.0, 0.0]),
        lambert([0.0, -1.0, 0.0]),
        lambert([0.0, 1.0, 0.0]),
        lambert([0.0, 0.0, 1.0]),
        0.5 * DAYLIGHT as f32,
        0.9 * lambert([0.0, 0.0, 1.0]),
        0.8 * DAYLIGHT as f32,
    ];

    let step = cam.azimuth_step_rad() / ss as f64;
    let rows: Vec<Row> = (0..h * ss)
        .map(|k| {
            let v = (k / ss) as f64 - 0.5 + ((k % ss) as f64 + 0.5) / ss as f64;
            let e = cam.row_to_elevation_rad(v);
            let tan_e = e.tan();
            let sec_e = 1.0 / e.cos();
            let t_plane = if tan_e < 0.0 {
                cam_h / -tan_e
            } else if tan_e > 0.0 {
                (wall_h - cam_h) / tan_e
            } else {
                f64::INFINITY
            };
            Row {
                tan_e,
                sec_sq_e: sec_e * sec_e,
                t_plane,
                plane_foot_m: t_plane * sec_e * step / e.sin().abs().max(MIN_COS),
                top_foot_per_m: sec_e * step / e.sin().abs().max(MIN_COS),
            }
        })
        .collect();
    let texels_per_m: Vec<f64> = scn
        .materials
        .iter()
        .map(|m| match m.mapping {
            Mapping::Tiled { size_m } => {
                scn.textures[m.texture as usize].side() as f64 / size_m as f64
            }
            Mapping::Fit => 0.0,
        })
        .collect();
    let ctx = Ctx {
        scn,
        home,
        blocks: &blocks,
        texels_per_m: &texels_per_m,
        shade: &shade,
        origin: (pose.x_m, pose.y_m),
        cam_h,
        step,
        lamp_power: config.render.lamp_power as f32,
    };

    let mut accum = vec![0.0f32; w * h];
    let mut hits: Vec<Hit> = Vec::with_capacity(64);
    let mut sides: Vec<SideInfo> = Vec::with_capacity(64);
    for c in 0..w {
        let column = &mut accum[c * h..(c + 1) * h];
        for sx in 0..ss {
            let u = c as f64 - 0.5 + (sx as f64 + 0.5) / ss as f64;
            let angle = pose.psi_rad + cam.column_to_azimuth_rad(u);
            let (dy, dx) = angle.sin_cos();
            cast(&blocks, pose.x_m, pose.y_m, dx, dy, wall_h, &mut hits);
            sides.clear();
            sides.extend(hits.iter().map(|hit| ctx.side_info(hit, dx, dy)));
            let mut room_hint = 0usize;
            for (r, out) in column.iter_mut().enumerate() {
                let mut sum = 0.0f32;
                for row in &rows[r * ss..(r + 1) * ss] {
                    sum += match first_surface(&blocks, &hits, row, cam_h) {
                        Surface::Side { hit } => sides[hit].shade(row),
                        Surface::Top { block, t } => {
                            ctx.horizontal(block, true, t, row.top_foot_per_m * t, dx, dy)
                        }
                        Surface::Bottom { block, t } => {
                            ctx.horizontal(block, false, t, row.top_foot_per_m * t, dx, dy)
                        }
                        Surface::Floor => ctx.plane(true, row, dx, dy, &mut room_hint),
                        Surface::Ceiling => ctx.plane(false, row, dx, dy, &mut room_hint),
                    };
                }
                *out += sum * gain;
            }
        }
    }

    let scale = config.render.exposure as f32 / (ss * ss) as f32;
    let noise_seed = mix(&[config.seed, NOISE_SALT, run as u64, image as u64]);
    expose(config, &mut accum, w, h, scale, noise_seed)
}

/// The camera's side of an image: blur, exposure (`scale` times the
/// column-major `w × h` radiance sums), the gamma curve and seeded sensor
/// noise.
pub(crate) fn expose(
    config: &HomesimConfig,
    accum: &mut [f32],
    w: usize,
    h: usize,
    scale: f32,
    noise_seed: u64,
) -> GrayImage {
    if config.render.blur_sigma_px > 0.0 {
        blur(accum, w, h, config.render.blur_sigma_px as f32, 1.5 / scale);
    }
    let gamma = config.render.gamma;
    let lut: Vec<f32> = (0..LUT_SIZE)
        .map(|i| {
            let s = i as f64 / (LUT_SIZE - 1) as f64;
            (255.0 * (s * s).powf(1.0 / gamma)) as f32
        })
        .collect();
    let sigma = config.render.noise_sigma;
    let mut rng = Pcg64Mcg::seed_from_u64(noise_seed);
    let noise = (sigma > 0.0)
        .then(|| Normal::new(0.0f32, sigma as f32).expect("validated: finite, positive"));
    let mut out = GrayImage::new(w as u32, h as u32);
    for (i, p) in out.as_mut().iter_mut().enumerate() {
        let (r, c) = (i / w, i % w);
        let radiance = (accum[c * h + r] * scale).clamp(0.0, 1.0);
        let index = (radiance.sqrt() * (LUT_SIZE - 1) as f32) as usize;
        let n = noise.as_ref().map_or(0.0, |d| d.sample(&mut rng));
        *p = (lut[index] + n).round().clamp(0.0, 255.0) as u8;
    }
    out
}

/// The optics' mild blur: a separable three-tap Gaussian of standard
/// deviation `sigma` pixels over the column-major `w × h` radiance,
/// wrapping around in azimuth (a full panorama) and clamped at the top and
/// bottom rows. Radiance above 1.5 is clipped first, so a window blooms only
/// a little.
fn blur(accum: &mut [f32], w: usize, h: usize, sigma: f32, clip: f32) {
    let side = (-1.0 / (2.0 * sigma * sigma)).exp();
    let (c0, c1) = (1.0 / (1.0 + 2.0 * side), side / (1.0 + 2.0 * side));
    let copy: Vec<f32> = accum.iter().map(|v| v.min(clip)).collect();
    // Along the rows (columns are contiguous: c * h + r).
    for c in 0..w {
        let (l, r) = ((c + w - 1) % w, (c + 1) % w);
        for row in 0..h {
            accum[c * h + row] =
                c0 * copy[c * h + row] + c1 * (copy[l * h + row] + copy[r * h + row]);
        }
    }
    let copy = accum.to_vec();
    for c in 0..w {
        let col = &copy[c * h..(c + 1) * h];
        let out = &mut accum[c * h..(c + 1) * h];
        for row in 0..h {
            let up = col[row.saturating_sub(1)];
            let down = col[(row + 1).min(h - 1)];
            out[row] = c0 * col[row] + c1 * (up + down);
        }
    }
}

/// All boxes a horizontal ray from `(ox, oy)` along `(dx, dy)` passes, by
/// distance, up to the first full-height box (a wall: nothing behind it is
/// visible).
fn cast(blocks: &[Block], ox: f64, oy: f64, dx: f64, dy: f64, wall_h: f64, hits: &mut Vec<Hit>) {
    hits.clear();
    let dx = if dx.abs() < 1e-12 { 1e-12 } else { dx };
    let dy = if dy.abs() < 1e-12 { 1e-12 } else { dy };
    let (ix, iy) = (1.0 / dx, 1.0 / dy);
    for (i, b) in blocks.iter().enumerate() {
        let tx0 = (b.rect.x0_m - ox) * ix;
        let tx1 = (b.rect.x1_m - ox) * ix;
        let ty0 = (b.rect.y0_m - oy) * iy;
        let ty1 = (b.rect.y1_m - oy) * iy;
        let (txn, txf) = if tx0 < tx1 { (tx0, tx1) } else { (tx1, tx0) };
        let (tyn, tyf) = if ty0 < ty1 { (ty0, ty1) } else { (ty1, ty0) };
        let t_in = txn.max(tyn);
        let t_out = txf.min(tyf);
        if t_out < t_in.max(0.0) {
            continue;
        }
        let face = if t_in < 0.0 {
            None
        } else if txn > tyn {
            Some(if dx > 0.0 { 0 } else { 1 })
        } else {
            Some(if dy > 0.0 { 2 } else { 3 })
        };
        hits.push(Hit {
            t_in: t_in.max(0.0),
            t_out,
            block: i as u32,
            face,
        });
    }
    hits.sort_unstable_by(|a, b| a.t_in.total_cmp(&b.t_in).then(a.block.cmp(&b.block)));
    if let Some(k) = hits.iter().position(|hit| {
        let b = &blocks[hit.block as usize];
        hit.face.is_some() && b.z0_m <= 0.0 && b.z1_m >= wall_h
    }) {
        hits.truncate(k + 1);
    }
}

/// The first surface a ray meets. Hits come sorted by where the ray
/// enters their footprints; a box's side is met there, its top or bottom
/// further on, so a top is only returned once no box entered before it
/// blocks the ray (a book on a table is seen in front of the table top).
#[inline]
fn first_surface(blocks: &[Block], hits: &[Hit], row: &Row, cam_h: f64) -> Surface {
    let tan_e = row.tan_e;
    let mut best: Option<(f64, Surface)> = None;
    for (i, hit) in hits.iter().enumerate() {
        let limit = best.as_ref().map_or(row.t_plane, |b| b.0);
        if hit.t_in >= limit {
            break;
        }
        let b = &blocks[hit.block as usize];
        let z_in = cam_h + hit.t_in * tan_e;
        if hit.face.is_some() && z_in >= b.z0_m && z_in <= b.z1_m {
            return Surface::Side { hit: i };
        }
        if z_in > b.z1_m && tan_e < 0.0 && b.top.is_some() {
            let t = (cam_h - b.z1_m) / -tan_e;
            if t <= hit.t_out && t < limit {
                best = Some((
                    t,
                    Surface::Top {
                        block: hit.block,
                        t,
                    },
                ));
            }
        } else if z_in < b.z0_m && tan_e > 0.0 && b.bottom.is_some() {
            let t = (b.z0_m - cam_h) / tan_e;
            if t <= hit.t_out && t < limit {
                best = Some((
                    t,
                    Surface::Bottom {
                        block: hit.block,
                        t,
                    },
                ));
            }
        }
    }
    match best {
        Some((_, surface)) => surface,
        None if tan_e < 0.0 => Surface::Floor,
        None => Surface::Ceiling,
    }
}

/// What every ray of an image shares.
struct Ctx<'a> {
    scn: &'a Scenario,
    home: &'a crate::home::Home,
    blocks: &'a [Block],
    /// Per material: texels per metre of a tiled texture, 0 for fitted ones.
    texels_per_m: &'a [f64],
    shade: &'a [f32; 8],
    origin: (f64, f64),
    cam_h: f64,
    step: f64,
    lamp_power: f32,
}

/// Ambient occlusion at `d` metres from where two surfaces meet.
#[inline]
fn occlusion(d: f32) -> f32 {
    let x = (1.0 - d.max(0.0) / AO_REACH_M).max(0.0);
    1.0 - AO_DEPTH * x * x
}

/// A box side met by one sub-column's ray, prepared once for all its rows:
/// the texture column is fixed, the texture row is affine in tan(elevation),
/// and so is the height of the point lit by the room's lamp.
struct SideInfo<'a> {
    texture: Option<&'a Texture>,
    wrap: bool,
    u_tex: f64,
    /// Texture row = v_at_horizon − v_per_tan · tan(e).
    v_at_horizon: f64,
    v_per_tan: f64,
    /// Footprint in texels = foot_texels · sec²(e).
    foot_texels: f32,
    /// Daylight on this face (1 for emissive faces).
    shade: f32,
    /// Height of the point = z_at_horizon + z_per_tan · tan(e), metres.
    z_at_horizon: f32,
    z_per_tan: f32,
    /// The lamp: its height, its squared horizontal distance, and the
    /// lamp power times the horizontal part of n · (lamp − point) (0 for
    /// emissive faces and faces turned away).
    lamp_z: f32,
    lamp_xy_sq: f32,
    lamp_nl: f32,
    /// Where the box meets the floor and the ceiling, for occlusion
    /// (−∞ and +∞ where it does not).
    floor_z: f32,
    ceiling_z: f32,
}

impl SideInfo<'_> {
    #[inline]
    fn shade(&self, row: &Row) -> f32 {
        let Some(tex) = self.texture else { return 0.0 };
        let v = self.v_at_horizon - self.v_per_tan * row.tan_e;
        let value = tex.sample(
            self.u_tex,
            v,
            self.foot_texels * row.sec_sq_e as f32,
            self.wrap,
        );
        if self.lamp_nl <= 0.0 && self.floor_z.is_infinite() && self.ceiling_z.is_infinite() {
            return value * self.shade;
        }
        let z = self.z_at_horizon + self.z_per_tan * row.tan_e as f32;
        let dz = self.lamp_z - z;
        let d2 = self.lamp_xy_sq + dz * dz;
        let lamp = self.lamp_nl / (d2 * d2.sqrt());
        let ao = occlusion(z - self.floor_z) * occlusion(self.ceiling_z - z);
        value * (self.shade + lamp) * ao
    }
}

impl<'a> Ctx<'a> {
    fn side_info(&self, hit: &Hit, dx: f64, dy: f64) -> SideInfo<'a> {
        let Some(face) = hit.face else {
            return SideInfo {
                texture: None,
                wrap: false,
                u_tex: 0.0,
                v_at_horizon: 0.0,
                v_per_tan: 0.0,
                foot_texels: 0.0,
                shade: 0.0,
                z_at_horizon: 0.0,
                z_per_tan: 0.0,
                lamp_z: 0.0,
                lamp_xy_sq: 1.0,
                lamp_nl: 0.0,
                floor_z: f32::NEG_INFINITY,
                ceiling_z: f32::INFINITY,
            };
        };
        let b = &self.blocks[hit.block as usize];
        let t = hit.t_in;
        let (x, y) = (self.origin.0 + t * dx, self.origin.1 + t * dy);
        let (mat, along_m, world_u_m, width_m, cos_h) = match face {
            0 => (b.sides[0], b.rect.y1_m - y, -y, b.rect.depth_m(), dx.abs()),
            1 => (b.sides[1], y - b.rect.y0_m, y, b.rect.depth_m(), dx.abs()),
            2 => (b.sides[2], x - b.rect.x0_m, x, b.rect.width_m(), dy.abs()),
            _ => (b.sides[3], b.rect.x1_m - x, -x, b.rect.width_m(), dy.abs()),
        };
        let m = &self.scn.materials[mat.0 as usize];
        let tex = &self.scn.textures[m.texture as usize];
        let k = self.texels_per_m[mat.0 as usize];
        let height_m = b.z1_m - b.z0_m;
        // Texture rows count down from the top: of the wall (tiled) or of the face (fitted).
        let (u_tex, v_scale, top_m, wrap) = if k > 0.0 {
            (world_u_m * k, k, self.home.wall_height_m, true)
        } else {
            let side = tex.side() as f64;
            (along_m / width_m * side, side / height_m, b.z1_m, false)
        };
        let foot_per_m = if k > 0.0 {
            k
        } else {
            tex.side() as f64 / width_m.min(height_m).max(1e-3)
        };
        // The lamp of the room in front of the face (a step back along the ray).
        let normal = [[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]][face as usize];
        let [lx, ly, lz] = self.lamp_at(x - 0.02 * dx, y - 0.02 * dy);
        let nl = normal[0] * (lx - x) + normal[1] * (ly - y);
        let wall_h = self.home.wall_height_m;
        SideInfo {
            texture: Some(tex),
            wrap,
            u_tex,
            v_at_horizon: (top_m - self.cam_h) * v_scale,
            v_per_tan: t * v_scale,
            foot_texels: (t * self.step * foot_per_m / cos_h.max(MIN_COS)) as f32,
            shade: if m.emissive {
                1.0
            } else {
                self.shade[face as usize]
            },
            z_at_horizon: self.cam_h as f32,
            z_per_tan: t as f32,
            lamp_z: lz as f32,
            lamp_xy_sq: ((lx - x).powi(2) + (ly - y).powi(2)) as f32,
            lamp_nl: if m.emissive {
                0.0
            } else {
                (self.lamp_power as f64 * nl.max(0.0)) as f32
            },
            floor_z: if b.z0_m <= 0.0 && !m.emissive {
                0.0
            } else {
                f32::NEG_INFINITY
            },
            ceiling_z: if b.z1_m >= wall_h && !m.emissive {
                wall_h as f32
            } else {
                f32::INFINITY
            },
        }
    }

    /// The lamp lighting a point of the floor plan: its room's (the first
    /// room's where the point lies under a wall).
    #[inline]
    fn lamp_at(&self, x: f64, y: f64) -> [f64; 3] {
        let room = self.home.room_at(x, y).unwrap_or(0);
        self.home.lights[room]
    }

    /// Light from the lamp `l` on a horizontal surface at `(x, y, z)` facing
    /// up (`up`) or down.
    #[inline]
    fn lamp_on_horizontal(&self, l: [f64; 3], x: f64, y: f64, z: f64, up: bool) -> f32 {
        let nl = if up { l[2] - z } else { z - l[2] };
        if nl <= 0.0 {
            return 0.0;
        }
        let d2 = (l[0] - x).powi(2) + (l[1] - y).powi(2) + (l[2] - z).powi(2);
        (self.lamp_power as f64 * nl / (d2 * d2.sqrt())) as f32
    }

    /// A box top or bottom at horizontal distance `t`.
    #[inline]
    fn horizontal(&self, block: u32, top: bool, t: f64, foot_m: f64, dx: f64, dy: f64) -> f32 {
        let b = &self.blocks[block as usize];
        let mat = if top { b.top } else { b.bottom }
            .expect("first_surface only returns faces that exist");
        let (x, y) = (self.origin.0 + t * dx, self.origin.1 + t * dy);
        let fit = [
            (x - b.rect.x0_m) / b.rect.width_m(),
            (y - b.rect.y0_m) / b.rect.depth_m(),
        ];
        let value = self.sample(
            mat,
            fit,
            [x, y],
            foot_m,
            b.rect.width_m().min(b.rect.depth_m()),
        );
        if self.scn.materials[mat.0 as usize].emissive {
            return value;
        }
        let z = if top { b.z1_m } else { b.z0_m };
        let lamp = self.lamp_on_horizontal(self.lamp_at(x, y), x, y, z, top);
        value * (self.shade[if top { 4 } else { 5 }] + lamp)
    }

    /// The floor or the ceiling.
    #[inline]
    fn plane(&self, floor: bool, row: &Row, dx: f64, dy: f64, room_hint: &mut usize) -> f32 {
        let t = row.t_plane;
        let (x, y) = (self.origin.0 + t * dx, self.origin.1 + t * dy);
        let rooms = &self.home.rooms;
        if !rooms[*room_hint].rect.contains(x, y) {
            // The rooms tile the footprint and the outer walls are full
            // height, so a visible floor or ceiling point lies in some room;
            // points under a wall keep the hint.
            if let Some(room) = rooms.iter().position(|r| r.rect.contains(x, y)) {
                *room_hint = room;
            }
        }
        let room = *room_hint;
        let mat = if floor {
            self.home.floors[room]
        } else {
            self.home.ceiling
        };
        let value = self.sample(mat, [0.0, 0.0], [x, y], row.plane_foot_m, 1.0);
        // The room's lamp lights the point; the room's walls occlude it.
        let z = if floor { 0.0 } else { self.home.wall_height_m };
        let lamp = self.lamp_on_horizontal(self.home.lights[room], x, y, z, floor);
        let inside = self.home.interior(room);
        let to_wall = (x - inside.x0_m)
            .min(inside.x1_m - x)
            .min(y - inside.y0_m)
            .min(inside.y1_m - y)
            .max(0.0);
        value * (self.shade[if floor { 6 } else { 7 }] + lamp) * occlusion(to_wall as f32)
    }

    /// Texture value of a material: `fit` are face coordinates in [0, 1]
    /// (for textures stretched over the face), `world_m` world coordinates in
    /// metres (for tiled textures), `extent_m` the face's smaller side.
    #[inline]
    fn sample(
        &self,
        mat: MatId,
        fit: [f64; 2],
        world_m: [f64; 2],
        foot_m: f64,
        extent_m: f64,
    ) -> f32 {
        let m = &self.scn.materials[mat.0 as usize];
        let tex = &self.scn.textures[m.texture as usize];
        let k = self.texels_per_m[mat.0 as usize];
        if k > 0.0 {
            tex.sample(world_m[0] * k, world_m[1] * k, (foot_m * k) as f32, true)
        } else {
            let side = tex.side() as f64;
            tex.sample(
                fit[0] * side,
                fit[1] * side,
                (foot_m * side / extent_m.max(1e-3)) as f32,
                false,
            )
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Rect;

    /// A ray along +x from a camera 1 m high at the origin, looking down
    /// with slope `tan_e`, over a table (x 2–3 m, top at 0.75 m) with a book
    /// on it (x 2.4–2.6 m, 0.75–0.95 m).
    fn first_of(tan_e: f64) -> (Surface, Vec<Hit>) {
        let m = MatId(0);
        let blocks = [
            Block::uniform(Rect::new(2.0, -0.5, 3.0, 0.5), 0.0, 0.75, m),
            Block::uniform(Rect::new(2.4, -0.1, 2.6, 0.1), 0.75, 0.95, m),
        ];
        let mut hits = Vec::new();
        cast(&blocks, 0.0, 0.0, 1.0, 0.0, 2.6, &mut hits);
        let row = Row {
            tan_e,
            sec_sq_e: 1.0 + tan_e * tan_e,
            t_plane: 1.0 / -tan_e,
            plane_foot_m: 0.0,
            top_foot_per_m: 0.0,
        };
        (first_surface(&blocks, &hits, &row, 1.0), hits)
    }

    /// The ray's height is `1 + tan_e · x`; each case below is worked out
    /// from it by hand.
    #[test]
    fn a_book_on_a_table_hides_the_table_top_behind_it() {
        let side = |tan_e: f64| match first_of(tan_e) {
            (Surface::Side { hit }, hits) => Some(hits[hit].block),
            _ => None,
        };
        let top = |tan_e: f64| match first_of(tan_e) {
            (Surface::Top { block, .. }, _) => Some(block),
            _ => None,
        };
        // −0.1: over the table's edge (0.80 m at x = 2), into the book's side
        // at x = 2.4 (0.76 m), before the table top (reached at x = 2.5).
        assert_eq!(side(-0.1), Some(1));
        // −0.11: over the edge (0.78 m), onto the table top at x = 2.27,
        // in front of the book.
        assert_eq!(top(-0.11), Some(0));
        // −0.2: the table's side at x = 2 (0.6 m).
        assert_eq!(side(-0.2), Some(0));
        // −0.02: over the book's side (0.952 m at x = 2.4), onto its top at
        // x = 2.5.
        assert_eq!(top(-0.02), Some(1));
        // −0.01: over everything; the table top's height is reached only at
        // x = 25, past the table: the floor.
        assert!(matches!(first_of(-0.01).0, Surface::Floor));
    }
}
