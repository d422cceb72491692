//! Seeded homes: floor plan, doors, windows, furniture, posters and the
//! materials of every surface (`docs/homes.md` §1–§3).
//!
//! Layout: a hallway runs along the home's long side; the other rooms line
//! it on one or both sides, each with a door to the hallway, some with a door
//! to their neighbour. Walls are 10 cm thick (each room owns the 5 cm half on
//! its side), 2.6 m high; doors are 0.9 m wide open gaps under a lintel at
//! 2.05 m.

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

use crate::HomesimError;
use crate::config::{HomeSpec, HomesimConfig};
use crate::path::Grid;
use crate::scene::{Block, Library, Mapping, MatId, Rect, mix};
use crate::texture::{PHOTO_CELLS, PHOTO_COUNT, PhotoCrop, TextureSpec};

/// Height of every wall (floor to ceiling), metres.
pub const WALL_HEIGHT_M: f64 = 2.6;
/// Half the wall thickness, metres.
const HALF_WALL_M: f64 = 0.05;
/// Width of a door opening, metres.
pub const DOOR_WIDTH_M: f64 = 0.9;
/// Height of the top of a door opening, metres.
pub(crate) const DOOR_HEIGHT_M: f64 = 2.05;
/// Smallest side of a room (between wall centre lines), metres.
const MIN_ROOM_M: f64 = 2.6;
/// Furniture keeps this far from door openings, metres (clear of the open
/// door leaf beside each one, too).
const DOOR_KEEP_CLEAR_M: f64 = 1.0;
/// Boxes lower than this block the robot.
pub(crate) const ROBOT_HEIGHT_M: f64 = 0.6;

/// What a room is used for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RoomKind {
    /// The corridor every other room opens onto.
    Hallway,
    /// The largest room.
    LivingRoom,
    /// Counter, cupboards, a table.
    Kitchen,
    /// Bed and wardrobe.
    Bedroom,
    /// Bathtub and cabinet.
    Bathroom,
    /// Desk and bookshelves.
    Study,
}

/// One rectangular room.
#[derive(Clone, Debug, PartialEq)]
pub struct Room {
    /// Name, unique within the home ("hallway", "living room", "bedroom 2"…).
    pub name: String,
    /// Use of the room.
    pub kind: RoomKind,
    /// The room between its walls' centre lines, metres.
    pub rect: Rect,
}

/// An open door between two rooms.
#[derive(Clone, Debug, PartialEq)]
pub struct Door {
    /// Indices of the two rooms in [`Home::rooms`].
    pub rooms: [usize; 2],
    /// The opening in the floor plan (door width × wall thickness), metres.
    pub opening: Rect,
}

/// Kinds of furniture.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[allow(missing_docs)]
pub enum FurnitureKind {
    Sofa,
    Armchair,
    CoffeeTable,
    Bookshelf,
    TvCabinet,
    Counter,
    WallCupboard,
    Table,
    Chair,
    Bed,
    Wardrobe,
    Nightstand,
    Desk,
    Bathtub,
    Cabinet,
    ShoeCabinet,
    Rug,
    Plant,
    FloorLamp,
    /// A built-in, floor-to-ceiling closet in a corner.
    Closet,
    /// Coats on hooks, shoes below.
    CoatRack,
}

/// A piece of furniture: a textured box.
#[derive(Clone, Debug, PartialEq)]
pub struct Furniture {
    /// What it is.
    pub kind: FurnitureKind,
    /// Index of its room in [`Home::rooms`].
    pub room: usize,
    /// Its footprint, metres.
    pub rect: Rect,
    /// Height of its bottom above the floor, metres (0 unless hung on a wall).
    pub z0_m: f64,
    /// Height of its top, metres.
    pub z1_m: f64,
    /// Whether runs may find it moved.
    pub movable: bool,
    /// The boxes it is made of (legs, seat, back, shelves…) and the small
    /// objects standing on it, in world coordinates.
    pub(crate) parts: Vec<Block>,
}

impl Furniture {
    /// The piece moved by `(dx, dy)` metres, with everything on it.
    pub(crate) fn moved_by(&self, dx: f64, dy: f64) -> Self {
        let shift = |r: &Rect| Rect::new(r.x0_m + dx, r.y0_m + dy, r.x1_m + dx, r.y1_m + dy);
        Self {
            rect: shift(&self.rect),
            parts: self
                .parts
                .iter()
                .map(|b| Block {
                    rect: shift(&b.rect),
                    ..*b
                })
                .collect(),
            ..self.clone()
        }
    }

    /// Whether the robot collides with it (rugs and wall cupboards it passes).
    pub fn is_obstacle(&self) -> bool {
        self.z0_m < ROBOT_HEIGHT_M && self.z1_m > 0.05
    }
}

/// A generated home.
#[derive(Clone, Debug)]
pub struct Home {
    /// Name from the config.
    pub name: String,
    /// The outline of the home, metres.
    pub footprint: Rect,
    /// The rooms; index 0 is the hallway.
    pub rooms: Vec<Room>,
    /// Plan rectangles of the wall pieces (each room's half of each wall).
    pub walls: Vec<Rect>,
    /// The door openings.
    pub doors: Vec<Door>,
    /// Plan rectangles of the windows (thin, in front of outer walls).
    pub windows: Vec<Rect>,
    /// Plan rectangles of the posters and paintings (thin, in front of walls).
    pub posters: Vec<Rect>,
    /// Furniture as placed before any run moves it.
    pub furniture: Vec<Furniture>,
    /// Floor-to-ceiling height, metres.
    pub wall_height_m: f64,
    /// Walls, lintels, windows and posters.
    pub(crate) fixed: Vec<Block>,
    /// Floor material per room.
    pub(crate) floors: Vec<MatId>,
    pub(crate) ceiling: MatId,
    /// The ceiling lamp of each room (world x, y and height, metres): the
    /// renderer's point light for the surfaces of that room.
    pub(crate) lights: Vec<[f64; 3]>,
}

impl Home {
    /// Index of the room containing a point (between wall centre lines).
    pub fn room_at(&self, x_m: f64, y_m: f64) -> Option<usize> {
        self.rooms.iter().position(|r| r.rect.contains(x_m, y_m))
    }

    /// Rooms connected by doors to room `room`.
    pub(crate) fn neighbours(&self, room: usize) -> Vec<usize> {
        self.doors
            .iter()
            .filter_map(|d| match d.rooms {
                [a, b] if a == room => Some(b),
                [a, b] if b == room => Some(a),
                _ => None,
            })
            .collect()
    }

    /// Plan rectangles of everything the robot must not touch, with the given furniture.
    pub(crate) fn obstacles(&self, furniture: &[Furniture]) -> Vec<Rect> {
        let mut out = self.walls.clone();
        out.extend(self.windows.iter().copied());
        out.extend(self.posters.iter().copied());
        out.extend(furniture.iter().filter(|f| f.is_obstacle()).map(|f| f.rect));
        out
    }

    /// The inside of a room (its wall faces), metres.
    pub(crate) fn interior(&self, room: usize) -> Rect {
        self.rooms[room].rect.grown(-HALF_WALL_M)
    }

    /// Whether a footprint may hold a piece of furniture in `room`, given the others.
    pub(crate) fn furniture_fits(
        &self,
        room: usize,
        rect: &Rect,
        others: &[Furniture],
        skip: Option<usize>,
        gap_m: f64,
    ) -> bool {
        self.interior(room).encloses(rect)
            && !self
                .doors
                .iter()
                .any(|d| d.opening.grown(DOOR_KEEP_CLEAR_M).near(rect, 0.0))
            && !others
                .iter()
                .enumerate()
                .any(|(i, f)| Some(i) != skip && f.is_obstacle() && f.rect.near(rect, gap_m))
    }
}

/// Which wall of a room: the wall at the interior's smallest x, largest x,
/// smallest y, largest y.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Side {
    XMin,
    XMax,
    YMin,
    YMax,
}

pub(crate) const SIDES: [Side; 4] = [Side::XMin, Side::XMax, Side::YMin, Side::YMax];

impl Side {
    /// Face index (−x, +x, −y, +y) of a box against this wall that faces the room.
    pub(crate) fn front_face(self) -> usize {
        match self {
            Side::XMin => 1,
            Side::XMax => 0,
            Side::YMin => 3,
            Side::YMax => 2,
        }
    }

    /// The range along the wall of an interior rectangle.
    pub(crate) fn along(self, r: &Rect) -> (f64, f64) {
        match self {
            Side::XMin | Side::XMax => (r.y0_m, r.y1_m),
            Side::YMin | Side::YMax => (r.x0_m, r.x1_m),
        }
    }

    /// A box against this wall: from `a` along the wall, `width` wide, `depth` deep.
    pub(crate) fn place(self, r: &Rect, a: f64, width: f64, depth: f64, gap: f64) -> Rect {
        match self {
            Side::XMin => Rect::new(r.x0_m + gap, a, r.x0_m + gap + depth, a + width),
            Side::XMax => Rect::new(r.x1_m - gap - depth, a, r.x1_m - gap, a + width),
            Side::YMin => Rect::new(a, r.y0_m + gap, a + width, r.y0_m + gap + depth),
            Side::YMax => Rect::new(a, r.y1_m - gap - depth, a + width, r.y1_m - gap),
        }
    }
}

/// Surface families whose seeds may come from the shared pool.
#[derive(Clone, Copy)]
pub(crate) enum Family {
    Paint = 1,
    Wallpaper,
    Poster,
    Tiles,
    Wood,
    Fabric,
    Window,
    Furniture,
}

/// Items in the shared pool of each family.
const SHARED_POOL: u64 = 3;

pub(crate) struct Ctx<'a> {
    pub(crate) config: &'a HomesimConfig,
    pub(crate) spec: &'a HomeSpec,
    home_index: usize,
    pub(crate) rng: Pcg64Mcg,
    pub(crate) lib: &'a mut Library,
    /// The photo cells this home may crop from (see [`photo_share`]).
    photo_cells: Vec<PhotoCell>,
    /// Every photo cell, for crops taken from the shared pool.
    all_photo_cells: Vec<PhotoCell>,
}

/// A cell of an embedded photo: (photo index, cell index).
type PhotoCell = (u8, u8);

impl Ctx<'_> {
    /// A seed for a slot of a family: from the shared pool with probability
    /// `shared_fraction`, otherwise private to this home.
    pub(crate) fn seed(&mut self, family: Family) -> u64 {
        if self.rng.random_bool(self.config.shared_fraction) {
            let k = self.rng.random_range(0..SHARED_POOL);
            mix(&[self.config.seed, 0x0005_a4ed, family as u64, k])
        } else {
            mix(&[
                self.config.seed,
                self.home_index as u64,
                family as u64,
                self.rng.random::<u64>(),
            ])
        }
    }

    pub(crate) fn tiled(&mut self, spec: TextureSpec, size_m: f32) -> MatId {
        self.lib.material(spec, Mapping::Tiled { size_m }, false)
    }

    /// A texture stretched once over each face it is on.
    pub(crate) fn fit(&mut self, spec: TextureSpec) -> MatId {
        self.lib.material(spec, Mapping::Fit, false)
    }

    /// A crop of a photo from this home's own cells (or, with probability
    /// `shared_fraction`, from any cell): its material stretched over a
    /// face, and its aspect (width / height).
    pub(crate) fn photo_crop(&mut self) -> Result<(MatId, f64), HomesimError> {
        let cells = if self.rng.random_bool(self.config.shared_fraction) {
            &self.all_photo_cells
        } else {
            &self.photo_cells
        };
        let (photo, cell) = cells[self.rng.random_range(0..cells.len())];
        let crop = PhotoCrop::random(photo, cell, &mut self.rng);
        Ok((self.fit(TextureSpec::PhotoCrop(crop)), crop.aspect()?))
    }

    pub(crate) fn paint(&mut self, lo: f32, hi: f32) -> MatId {
        let seed = self.seed(Family::Paint);
        let albedo = unit(seed, 1) * (hi - lo) + lo;
        self.tiled(TextureSpec::Paint { albedo, seed }, 2.0)
    }

    fn wall_material(&mut self, kind: RoomKind, plain: bool) -> MatId {
        if plain {
            return self.paint(0.3, 0.65);
        }
        let roll: f64 = self.rng.random();
        match kind {
            RoomKind::Kitchen | RoomKind::Bathroom if roll < 0.7 => self.tiles(0.35, 0.7, 1.2),
            RoomKind::LivingRoom | RoomKind::Bedroom | RoomKind::Study | RoomKind::Hallway
                if roll < 0.65 =>
            {
                let seed = self.seed(Family::Wallpaper);
                let albedo = unit(seed, 1) * 0.35 + 0.25;
                self.tiled(TextureSpec::Wallpaper { albedo, seed }, 1.6)
            }
            _ => self.paint(0.3, 0.65),
        }
    }

    pub(crate) fn tiles(&mut self, lo: f32, hi: f32, size_m: f32) -> MatId {
        let seed = self.seed(Family::Tiles);
        let albedo = unit(seed, 1) * (hi - lo) + lo;
        self.tiled(TextureSpec::Tiles { albedo, seed }, size_m)
    }

    pub(crate) fn wood(&mut self, seed: u64) -> MatId {
        let albedo = unit(seed, 2) * 0.3 + 0.1;
        self.tiled(TextureSpec::Wood { albedo, seed }, 1.2)
    }

    fn floor_material(&mut self, kind: RoomKind, plain: bool) -> MatId {
        if plain {
            return self.paint(0.12, 0.3);
        }
        match kind {
            RoomKind::Kitchen | RoomKind::Bathroom => self.tiles(0.2, 0.5, 1.2),
            _ if self.rng.random_bool(0.7) => {
                let seed = self.seed(Family::Wood);
                self.wood(seed)
            }
            _ => {
                let seed = self.seed(Family::Fabric);
                let albedo = unit(seed, 1) * 0.3 + 0.2;
                self.tiled(TextureSpec::Fabric { albedo, seed }, 1.0)
            }
        }
    }

    fn poster_material(&mut self) -> Result<(MatId, f64), HomesimError> {
        if self.rng.random_bool(0.4) {
            self.photo_crop()
        } else {
            let seed = self.seed(Family::Poster);
            let aspect = 0.7 + 0.7 * unit(seed, 3) as f64;
            Ok((self.fit(TextureSpec::Poster { seed }), aspect))
        }
    }
}

/// The photo cells of home `home_index` among `home_count`: every cell of
/// every embedded photo, shuffled by the master seed and dealt to the homes
/// in turn, so that no cell belongs to two homes.
fn photo_share(
    seed: u64,
    home_index: usize,
    home_count: usize,
) -> (Vec<PhotoCell>, Vec<PhotoCell>) {
    let mut all: Vec<PhotoCell> = (0..PHOTO_COUNT as u8)
        .flat_map(|p| (0..PHOTO_CELLS * PHOTO_CELLS).map(move |c| (p, c)))
        .collect();
    let mut rng = Pcg64Mcg::seed_from_u64(mix(&[seed, 0x9407_0ce1]));
    for i in (1..all.len()).rev() {
        let j = rng.random_range(0..=i);
        all.swap(i, j);
    }
    let own: Vec<PhotoCell> = all
        .iter()
        .enumerate()
        .filter(|(k, _)| k % home_count.max(1) == home_index % home_count.max(1))
        .map(|(_, &c)| c)
        .collect();
    // More homes than cells: the later homes share (documented on `shared_fraction`).
    let own = if own.is_empty() { all.clone() } else { own };
    (own, all)
}

/// A value in [0, 1) derived from a seed and a salt.
pub(crate) fn unit(seed: u64, salt: u64) -> f32 {
    (mix(&[seed, salt]) >> 40) as f32 / (1u64 << 24) as f32
}

/// Generates home `home_index` of the config.
pub(crate) fn generate(
    config: &HomesimConfig,
    home_index: usize,
    lib: &mut Library,
) -> Result<Home, HomesimError> {
    let spec = &config.homes[home_index];
    let (photo_cells, all_photo_cells) = photo_share(config.seed, home_index, config.homes.len());
    let mut ctx = Ctx {
        config,
        spec,
        home_index,
        rng: Pcg64Mcg::seed_from_u64(mix(&[config.seed, 0x40_3e, home_index as u64])),
        lib,
        photo_cells,
        all_photo_cells,
    };
    let (footprint, rooms) = layout(&mut ctx)?;
    let doors = doors(&mut ctx, &footprint, &rooms);
    let mut home = Home {
        name: spec.name.clone(),
        footprint,
        rooms,
        walls: Vec::new(),
        doors,
        windows: Vec::new(),
        posters: Vec::new(),
        furniture: Vec::new(),
        wall_height_m: WALL_HEIGHT_M,
        fixed: Vec::new(),
        floors: Vec::new(),
        ceiling: MatId(0),
        lights: Vec::new(),
    };
    // Each home's own ceiling paint (its seed has the home index).
    let ceiling_seed = ctx.seed(Family::Paint);
    let albedo = 0.7 + 0.2 * unit(ceiling_seed, 4);
    home.ceiling = ctx.tiled(
        TextureSpec::Paint {
            albedo,
            seed: ceiling_seed,
        },
        2.0,
    );
    surfaces(&mut ctx, &mut home);
    crate::trim::fit_out(&mut ctx, &mut home);
    decorate(&mut ctx, &mut home)?;
    crate::furnish::ceiling_lamps(&mut ctx, &mut home);
    crate::furnish::furnish(&mut ctx, &mut home)?;
    Ok(home)
}

pub(crate) fn plain_room(spec: &HomeSpec, kind: RoomKind) -> bool {
    spec.feature_poor || (spec.feature_poor_hallway && kind == RoomKind::Hallway)
}

/// Footprint and rooms: hallway first, then the rooms on its two sides.
fn layout(ctx: &mut Ctx) -> Result<(Rect, Vec<Room>), HomesimError> {
    let spec = ctx.spec;
    for _ in 0..500 {
        let n = ctx.rng.random_range(spec.rooms_min..=spec.rooms_max) as usize;
        let side_rooms = n - 1;
        let na = side_rooms.div_ceil(2);
        let nb = side_rooms - na;
        let area: f64 = ctx.rng.random_range(60.0..120.0);
        let aspect: f64 = ctx.rng.random_range(1.0..2.4);
        let w: f64 = (area * aspect).sqrt();
        let d = area / w;
        let hall = ctx.rng.random_range(1.3..1.7);
        let rest = d - hall;
        let (da, db) = if nb == 0 {
            (rest, 0.0)
        } else {
            let f = ctx.rng.random_range(0.4..0.6);
            (rest * f, rest * (1.0 - f))
        };
        let fits = |count: usize, depth: f64| {
            count == 0 || (w / count as f64 >= MIN_ROOM_M && (MIN_ROOM_M..=6.0).contains(&depth))
        };
        if !fits(na, da) || !fits(nb, db) {
            continue;
        }
        let mut rooms = vec![Room {
            name: "hallway".into(),
            kind: RoomKind::Hallway,
            rect: Rect::new(0.0, da, w, da + hall),
        }];
        for (count, y0, y1) in [(na, 0.0, da), (nb, da + hall, d)] {
            if count == 0 {
                continue;
            }
            let spare = w - MIN_ROOM_M * count as f64;
            let weights: Vec<f64> = (0..count).map(|_| ctx.rng.random_range(0.2..1.0)).collect();
            let total: f64 = weights.iter().sum();
            let mut x = 0.0;
            for (k, wt) in weights.iter().enumerate() {
                let x1 = if k + 1 == count {
                    w
                } else {
                    x + MIN_ROOM_M + spare * wt / total
                };
                rooms.push(Room {
                    name: String::new(),
                    kind: RoomKind::Bedroom,
                    rect: Rect::new(x, y0, x1, y1),
                });
                x = x1;
            }
        }
        name_rooms(&mut rooms);
        return Ok((Rect::new(0.0, 0.0, w, d), rooms));
    }
    Err(HomesimError::Generation {
        home: spec.name.clone(),
        reason: format!(
            "no floor plan of {}..={} rooms fits 60–120 m² in 500 attempts",
            spec.rooms_min, spec.rooms_max
        ),
    })
}

fn name_rooms(rooms: &mut [Room]) {
    let mut order: Vec<usize> = (1..rooms.len()).collect();
    let area = |r: &Room| r.rect.width_m() * r.rect.depth_m();
    order.sort_by(|&a, &b| area(&rooms[b]).total_cmp(&area(&rooms[a])));
    let n = order.len();
    let mut bedrooms = 0;
    for (rank, &i) in order.iter().enumerate() {
        let kind = match rank {
            0 => RoomKind::LivingRoom,
            1 => RoomKind::Kitchen,
            r if r + 1 == n && n >= 4 => RoomKind::Bathroom,
            4 | 6 => RoomKind::Study,
            _ => RoomKind::Bedroom,
        };
        let name = match kind {
            RoomKind::LivingRoom => "living room".to_string(),
            RoomKind::Kitchen => "kitchen".to_string(),
            RoomKind::Bathroom => "bathroom".to_string(),
            RoomKind::Study => {
                if rank == 4 {
                    "study".to_string()
                } else {
                    "study 2".to_string()
                }
            }
            RoomKind::Bedroom | RoomKind::Hallway => {
                bedrooms += 1;
                if bedrooms == 1 {
                    "bedroom".to_string()
                } else {
                    format!("bedroom {bedrooms}")
                }
            }
        };
        rooms[i].kind = kind;
        rooms[i].name = name;
    }
}

/// Every side room opens onto the hallway; neighbours on the same side get a
/// door with probability 0.35 (always between living room and kitchen).
fn doors(ctx: &mut Ctx, _footprint: &Rect, rooms: &[Room]) -> Vec<Door> {
    let mut doors = Vec::new();
    let hall = rooms[0].rect;
    let margin = 0.35 + DOOR_WIDTH_M / 2.0;
    for (i, room) in rooms.iter().enumerate().skip(1) {
        let r = room.rect;
        let y = if (r.y1_m - hall.y0_m).abs() < 1e-9 {
            hall.y0_m
        } else {
            hall.y1_m
        };
        let c = ctx.rng.random_range(r.x0_m + margin..r.x1_m - margin);
        doors.push(Door {
            rooms: [0, i],
            opening: Rect::new(
                c - DOOR_WIDTH_M / 2.0,
                y - HALF_WALL_M,
                c + DOOR_WIDTH_M / 2.0,
                y + HALF_WALL_M,
            ),
        });
    }
    for i in 1..rooms.len() {
        for j in i + 1..rooms.len() {
            let (a, b) = (rooms[i].rect, rooms[j].rect);
            let same_side = (a.y0_m - b.y0_m).abs() < 1e-9;
            let touching = (a.x1_m - b.x0_m).abs() < 1e-9;
            if !(same_side && touching) {
                continue;
            }
            let pair = [rooms[i].kind, rooms[j].kind];
            let always = pair.contains(&RoomKind::LivingRoom) && pair.contains(&RoomKind::Kitchen);
            if always || ctx.rng.random_bool(0.35) {
                let c = ctx.rng.random_range(a.y0_m + margin..a.y1_m - margin);
                doors.push(Door {
                    rooms: [i, j],
                    opening: Rect::new(
                        a.x1_m - HALF_WALL_M,
                        c - DOOR_WIDTH_M / 2.0,
                        a.x1_m + HALF_WALL_M,
                        c + DOOR_WIDTH_M / 2.0,
                    ),
                });
            }
        }
    }
    doors
}

/// Wall pieces with door gaps and lintels, floors.
fn surfaces(ctx: &mut Ctx, home: &mut Home) {
    for room in 0..home.rooms.len() {
        let kind = home.rooms[room].kind;
        let plain = plain_room(ctx.spec, kind);
        let wall = ctx.wall_material(kind, plain);
        let floor = ctx.floor_material(kind, plain);
        home.floors.push(floor);
        let r = home.rooms[room].rect;
        let strips = [
            (
                Side::XMin,
                Rect::new(r.x0_m, r.y0_m, r.x0_m + HALF_WALL_M, r.y1_m),
            ),
            (
                Side::XMax,
                Rect::new(r.x1_m - HALF_WALL_M, r.y0_m, r.x1_m, r.y1_m),
            ),
            (
                Side::YMin,
                Rect::new(r.x0_m, r.y0_m, r.x1_m, r.y0_m + HALF_WALL_M),
            ),
            (
                Side::YMax,
                Rect::new(r.x0_m, r.y1_m - HALF_WALL_M, r.x1_m, r.y1_m),
            ),
        ];
        for (side, strip) in strips {
            let mut gaps: Vec<(f64, f64)> = home
                .doors
                .iter()
                .filter(|d| d.opening.near(&strip, -1e-6))
                .map(|d| side.along(&d.opening))
                .collect();
            gaps.sort_by(|a, b| a.0.total_cmp(&b.0));
            let (lo, hi) = side.along(&strip);
            let mut start = lo;
            let mut pieces = Vec::new();
            for &(g0, g1) in &gaps {
                pieces.push((start, g0));
                let lintel = cut(side, &strip, g0, g1);
                home.fixed
                    .push(Block::uniform(lintel, DOOR_HEIGHT_M, WALL_HEIGHT_M, wall));
                start = g1;
            }
            pieces.push((start, hi));
            for (a, b) in pieces {
                if b - a > 1e-6 {
                    let piece = cut(side, &strip, a, b);
                    home.walls.push(piece);
                    home.fixed.push(Block {
                        top: None,
                        bottom: None,
                        ..Block::uniform(piece, 0.0, WALL_HEIGHT_M, wall)
                    });
                }
            }
        }
    }
}

/// The part of a wall strip between `a` and `b` along the wall.
fn cut(side: Side, strip: &Rect, a: f64, b: f64) -> Rect {
    match side {
        Side::XMin | Side::XMax => Rect::new(strip.x0_m, a, strip.x1_m, b),
        Side::YMin | Side::YMax => Rect::new(a, strip.y0_m, b, strip.y1_m),
    }
}

/// Windows on outer walls and posters on inner faces.
fn decorate(ctx: &mut Ctx, home: &mut Home) -> Result<(), HomesimError> {
    let spec = ctx.spec;
    let fp = home.footprint;
    for room in 0..home.rooms.len() {
        let interior = home.interior(room);
        let r = home.rooms[room].rect;
        // Wall spans already taken: (side, from, to) along the wall.
        let mut taken: Vec<(Side, f64, f64)> = Vec::new();
        for d in &home.doors {
            for side in SIDES {
                let (a, b) = side.along(&d.opening);
                if touches(side, &r, &d.opening) {
                    taken.push((side, a - 0.15, b + 0.15));
                }
            }
        }
        // What already hangs on the walls (door frames and leaves).
        for p in &home.posters {
            for side in SIDES {
                if against(side, &interior, p) {
                    let (a, b) = side.along(p);
                    taken.push((side, a - 0.1, b + 0.1));
                }
            }
        }
        let outer: Vec<Side> = SIDES
            .into_iter()
            .filter(|s| match s {
                Side::XMin => (r.x0_m - fp.x0_m).abs() < 1e-9,
                Side::XMax => (r.x1_m - fp.x1_m).abs() < 1e-9,
                Side::YMin => (r.y0_m - fp.y0_m).abs() < 1e-9,
                Side::YMax => (r.y1_m - fp.y1_m).abs() < 1e-9,
            })
            .collect();
        let windows = match home.rooms[room].kind {
            RoomKind::LivingRoom => 2,
            RoomKind::Hallway => 0,
            _ => 1,
        };
        for _ in 0..windows {
            if outer.is_empty() {
                break;
            }
            let side = outer[ctx.rng.random_range(0..outer.len())];
            let width = ctx.rng.random_range(0.8..1.8);
            let curtains = !plain_room(spec, home.rooms[room].kind) && ctx.rng.random_bool(0.6);
            let curtain_w = if curtains {
                ctx.rng.random_range(0.25..0.45)
            } else {
                0.0
            };
            let span = width + 2.0 * curtain_w;
            if let Some(a) = free_span(&mut ctx.rng, side, &interior, span, &taken) {
                let seed = ctx.seed(Family::Window);
                let mat = ctx
                    .lib
                    .material(TextureSpec::Window { seed }, Mapping::Fit, true);
                let sill_z = ctx.rng.random_range(0.45..1.0);
                let top_z = ctx.rng.random_range(1.95..2.35);
                let glass = a + curtain_w;
                let rect = side.place(&interior, glass, width, 0.01, 0.0);
                home.windows.push(rect);
                home.fixed.push(Block::uniform(rect, sill_z, top_z, mat));
                // A sill in front of the window's bottom edge.
                let sill_depth = ctx.rng.random_range(0.04..0.2);
                let sill = side.place(&interior, glass - 0.05, width + 0.1, sill_depth, 0.0);
                let sill_mat = ctx.paint(0.5, 0.9);
                home.fixed
                    .push(Block::uniform(sill, sill_z - 0.04, sill_z, sill_mat));
                home.posters.push(sill);
                if sill_z > 0.6 && ctx.rng.random_bool(0.6) {
                    let seed = ctx.seed(Family::Paint);
                    let albedo = 0.6 + 0.3 * unit(seed, 12);
                    let ribs = ctx.tiled(TextureSpec::Ribs { albedo, seed }, 0.5);
                    let rad = side.place(&interior, glass + 0.1 * width, 0.8 * width, 0.07, 0.04);
                    home.fixed
                        .push(Block::uniform(rad, 0.15, sill_z - 0.12, ribs));
                    home.posters.push(rad);
                }
                if curtains {
                    let albedo = ctx.rng.random_range(0.15..0.75);
                    let seed = ctx.seed(Family::Fabric);
                    let cloth = ctx.tiled(TextureSpec::Fabric { albedo, seed }, 0.7);
                    for start in [a, glass + width] {
                        let r = side.place(&interior, start, curtain_w, 0.07, 0.03);
                        home.fixed
                            .push(Block::uniform(r, 0.05, top_z + 0.15, cloth));
                        home.posters.push(r);
                    }
                }
                taken.push((side, a - 0.1, a + span + 0.1));
            }
        }
        if plain_room(spec, home.rooms[room].kind)
            && !(spec.feature_poor && ctx.rng.random_bool(0.15))
        {
            continue;
        }
        let richness = match home.rooms[room].kind {
            RoomKind::LivingRoom => 9.0,
            RoomKind::Hallway | RoomKind::Bathroom => 4.0,
            _ => 6.0,
        };
        let posters = (spec.clutter * richness * ctx.rng.random_range(0.6..1.2)).round() as usize;
        let posters = if spec.feature_poor {
            posters.min(1)
        } else {
            posters.max(1)
        };
        for _ in 0..posters {
            let (mat, aspect) = ctx.poster_material()?;
            let width: f64 = ctx.rng.random_range(0.5..1.4);
            let height = (width / aspect).clamp(0.35, 1.2);
            let centre_z = ctx.rng.random_range(1.35..1.7);
            let z0 = (centre_z - height / 2.0).max(0.95);
            let spot = (0..4).find_map(|_| {
                let side = SIDES[ctx.rng.random_range(0..4)];
                free_span(&mut ctx.rng, side, &interior, width, &taken).map(|a| (side, a))
            });
            if let Some((side, a)) = spot {
                // Most pictures hang in a frame a little wider than the picture.
                let frame = ctx
                    .rng
                    .random_bool(0.7)
                    .then(|| ctx.rng.random_range(0.02..0.08));
                let depth = if frame.is_some() { 0.035 } else { 0.01 };
                let rect = side.place(&interior, a, width, depth, 0.0);
                home.fixed.push(Block::uniform(rect, z0, z0 + height, mat));
                home.posters.push(rect);
                if let Some(f) = frame {
                    let seed = ctx.seed(Family::Wood);
                    let wood = ctx.wood(seed);
                    let outer = side.place(&interior, a - f, width + 2.0 * f, 0.025, 0.0);
                    home.fixed
                        .push(Block::uniform(outer, z0 - f, z0 + height + f, wood));
                    home.posters.push(outer);
                }
                taken.push((side, a - 0.15, a + width + 0.15));
            }
        }
    }
    Ok(())
}

/// Whether a thin box stands against the wall on `side` of a room's interior.
fn against(side: Side, interior: &Rect, p: &Rect) -> bool {
    let near = match side {
        Side::XMin => (p.x0_m - interior.x0_m).abs() < 0.1,
        Side::XMax => (p.x1_m - interior.x1_m).abs() < 0.1,
        Side::YMin => (p.y0_m - interior.y0_m).abs() < 0.1,
        Side::YMax => (p.y1_m - interior.y1_m).abs() < 0.1,
    };
    let (a, b) = side.along(p);
    let (lo, hi) = side.along(interior);
    near && b > lo && a < hi && interior.grown(0.1).encloses(p)
}

/// Whether a door opening lies in the wall on `side` of room rectangle `r`.
pub(crate) fn touches(side: Side, r: &Rect, opening: &Rect) -> bool {
    let (cx, cy) = opening.centre_m();
    let on_line = match side {
        Side::XMin => (cx - r.x0_m).abs() < 0.06,
        Side::XMax => (cx - r.x1_m).abs() < 0.06,
        Side::YMin => (cy - r.y0_m).abs() < 0.06,
        Side::YMax => (cy - r.y1_m).abs() < 0.06,
    };
    let (a, b) = side.along(opening);
    let (lo, hi) = side.along(r);
    on_line && b > lo && a < hi
}

/// A random start along `side` of `interior` for a span of `width` that
/// avoids the corners and every taken span; `None` after 20 tries.
pub(crate) fn free_span(
    rng: &mut Pcg64Mcg,
    side: Side,
    interior: &Rect,
    width: f64,
    taken: &[(Side, f64, f64)],
) -> Option<f64> {
    let (lo, hi) = side.along(interior);
    let (lo, hi) = (lo + 0.25, hi - 0.25 - width);
    if hi <= lo {
        return None;
    }
    (0..20).find_map(|_| {
        let a = rng.random_range(lo..hi);
        let free = !taken
            .iter()
            .any(|&(s, t0, t1)| s == side && a < t1 && a + width > t0);
        free.then_some(a)
    })
}

/// The first room whose interior has no free cell reachable from the
/// hallway (0 if the hallway has no free cell).
pub(crate) fn unreachable_room(home: &Home, grid: &Grid, clear: f64) -> Option<usize> {
    let hall = home.interior(0);
    // A hallway with no free cell at all is itself unreachable.
    let Some(start) = grid.free_cell_near(&hall, hall.centre_m(), clear, None) else {
        return Some(0);
    };
    let reach = grid.reachable(start, clear);
    (1..home.rooms.len()).find(|&room| {
        let interior = home.interior(room);
        grid.free_cell_near(&interior, interior.centre_m(), clear, None)
            .is_none_or(|cell| !reach[cell])
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn homes_have_the_specified_shape() {
        let config = HomesimConfig::default();
        let mut lib = Library::default();
        for (index, spec) in config.homes.iter().enumerate() {
            let home = generate(&config, index, &mut lib).expect("generates");
            let n = home.rooms.len() as u32;
            assert!((spec.rooms_min..=spec.rooms_max).contains(&n), "{n} rooms");
            let area = home.footprint.width_m() * home.footprint.depth_m();
            assert!((60.0..=120.0).contains(&area), "{area} m²");
            let summed: f64 = home
                .rooms
                .iter()
                .map(|r| r.rect.width_m() * r.rect.depth_m())
                .sum();
            assert!((summed - area).abs() < 1e-6, "rooms tile the footprint");
            // Every room is connected to the hallway by doors.
            let mut seen = vec![false; home.rooms.len()];
            let mut stack = vec![0];
            seen[0] = true;
            while let Some(r) = stack.pop() {
                for nb in home.neighbours(r) {
                    if !seen[nb] {
                        seen[nb] = true;
                        stack.push(nb);
                    }
                }
            }
            assert!(seen.iter().all(|&s| s));
            for door in &home.doors {
                assert!(
                    (door.opening.width_m().max(door.opening.depth_m()) - DOOR_WIDTH_M).abs()
                        < 1e-9
                );
            }
            assert!(
                home.furniture.len() >= home.rooms.len() / 2,
                "some furniture"
            );
            let names: std::collections::BTreeSet<&str> =
                home.rooms.iter().map(|r| r.name.as_str()).collect();
            assert_eq!(names.len(), home.rooms.len(), "unique room names");
        }
    }
}
