//! Furniture and clutter (`docs/homes.md` §2): each piece is built from several
//! boxes (a table's top and legs, a sofa's seat, back, arms and cushions, a
//! bookshelf's boards), carries its own textures, and has small objects
//! standing on it (books, boxes, bottles, vases, framed photos, lamps,
//! plants). Rooms also get plants, floor lamps, wall shelves, built-in
//! closets in corners (so rooms are not all plain rectangles) and a
//! ceiling lamp, whose position is the renderer's point light.

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

use crate::HomesimError;
use crate::home::{
    Ctx, Family, Furniture, FurnitureKind, Home, RoomKind, SIDES, Side, WALL_HEIGHT_M, free_span,
    plain_room, touches, unit, unreachable_room,
};
use crate::path::Grid;
use crate::scene::{Block, MatId, Rect, mix};
use crate::texture::TextureSpec;

/// A piece's own frame: `u` runs along its back (the wall it stands
/// against, or any side for free-standing pieces), `v` from the back
/// towards the front.
#[derive(Clone, Copy)]
struct Frame {
    rect: Rect,
    side: Side,
}

/// The materials of one box: its front face, the other sides, the top.
#[derive(Clone, Copy)]
struct Mats {
    front: MatId,
    rest: MatId,
    top: MatId,
}

impl Mats {
    fn all(m: MatId) -> Self {
        Self {
            front: m,
            rest: m,
            top: m,
        }
    }
}

impl Frame {
    /// Extent along the back, metres.
    fn width(&self) -> f64 {
        let (a, b) = self.side.along(&self.rect);
        b - a
    }

    /// Extent from back to front, metres.
    fn depth(&self) -> f64 {
        match self.side {
            Side::XMin | Side::XMax => self.rect.width_m(),
            Side::YMin | Side::YMax => self.rect.depth_m(),
        }
    }

    /// The world rectangle of `u ∈ [u0, u1]`, `v ∈ [v0, v1]`.
    fn area(&self, u: [f64; 2], v: [f64; 2]) -> Rect {
        let r = &self.rect;
        match self.side {
            Side::XMin => Rect::new(r.x0_m + v[0], r.y0_m + u[0], r.x0_m + v[1], r.y0_m + u[1]),
            Side::XMax => Rect::new(r.x1_m - v[1], r.y0_m + u[0], r.x1_m - v[0], r.y0_m + u[1]),
            Side::YMin => Rect::new(r.x0_m + u[0], r.y0_m + v[0], r.x0_m + u[1], r.y0_m + v[1]),
            Side::YMax => Rect::new(r.x0_m + u[0], r.y1_m - v[1], r.x0_m + u[1], r.y1_m - v[0]),
        }
    }

    /// A box of the piece.
    fn part(&self, u: [f64; 2], v: [f64; 2], z: [f64; 2], m: Mats) -> Block {
        let mut sides = [m.rest; 4];
        sides[self.side.front_face()] = m.front;
        Block {
            rect: self.area(u, v),
            z0_m: z[0],
            z1_m: z[1],
            sides,
            top: Some(m.top),
            bottom: (z[0] > 0.0).then_some(m.rest),
        }
    }

    /// Four square legs of side `s` under a top at height `z`.
    fn legs(&self, s: f64, z: f64, m: MatId) -> Vec<Block> {
        let (w, d) = (self.width(), self.depth());
        [(0.0, 0.0), (w - s, 0.0), (0.0, d - s), (w - s, d - s)]
            .into_iter()
            .map(|(u, v)| self.part([u, u + s], [v, v + s], [0.0, z], Mats::all(m)))
            .collect()
    }
}

impl FurnitureKind {
    /// Pieces a room has at most one of.
    fn one_per_room(self) -> bool {
        use FurnitureKind::*;
        matches!(
            self,
            Bed | Bathtub | Counter | TvCabinet | Rug | Sofa | Closet | CoatRack
        )
    }
}

/// One entry of a room's furniture list.
struct Item {
    kind: FurnitureKind,
    probability: f64,
}

fn items(kind: RoomKind) -> Vec<Item> {
    use FurnitureKind::*;
    let list: &[(FurnitureKind, f64)] = match kind {
        RoomKind::LivingRoom => &[
            (Sofa, 1.0),
            (Bookshelf, 0.9),
            (TvCabinet, 0.8),
            (Rug, 0.7),
            (CoffeeTable, 0.8),
            (Armchair, 0.6),
            (Plant, 0.8),
            (FloorLamp, 0.7),
            (Cabinet, 0.6),
            (Bookshelf, 0.5),
            (Plant, 0.5),
            (Armchair, 0.3),
            (Cabinet, 0.3),
        ],
        RoomKind::Kitchen => &[
            (Counter, 1.0),
            (Table, 0.8),
            (Chair, 0.8),
            (Chair, 0.7),
            (Chair, 0.5),
            (Cabinet, 0.6),
            (Plant, 0.4),
            (Cabinet, 0.3),
        ],
        RoomKind::Bedroom => &[
            (Bed, 1.0),
            (Wardrobe, 0.9),
            (Closet, 0.4),
            (Nightstand, 0.8),
            (Nightstand, 0.5),
            (Rug, 0.4),
            (Cabinet, 0.4),
            (Bookshelf, 0.4),
            (Plant, 0.3),
            (Desk, 0.3),
        ],
        RoomKind::Bathroom => &[(Bathtub, 0.9), (Cabinet, 0.8), (Plant, 0.3), (Cabinet, 0.4)],
        RoomKind::Study => &[
            (Desk, 1.0),
            (Bookshelf, 0.9),
            (Chair, 0.8),
            (Bookshelf, 0.6),
            (FloorLamp, 0.5),
            (Plant, 0.5),
            (Cabinet, 0.5),
            (Rug, 0.3),
        ],
        RoomKind::Hallway => &[
            (CoatRack, 0.8),
            (ShoeCabinet, 0.7),
            (Closet, 0.5),
            (Plant, 0.4),
            (Cabinet, 0.4),
            (Bookshelf, 0.3),
        ],
    };
    list.iter()
        .map(|&(kind, probability)| Item { kind, probability })
        .collect()
}

/// Width along the wall, depth, height ranges and whether the item stands
/// against a wall.
fn dimensions(kind: FurnitureKind) -> ([f64; 2], [f64; 2], [f64; 2], bool) {
    use FurnitureKind::*;
    match kind {
        Sofa => ([1.6, 2.2], [0.85, 0.95], [0.75, 0.9], true),
        Armchair => ([0.75, 0.9], [0.75, 0.9], [0.75, 0.9], false),
        CoffeeTable => ([0.8, 1.2], [0.5, 0.7], [0.4, 0.5], false),
        Bookshelf => ([0.8, 1.4], [0.3, 0.4], [1.6, 2.0], true),
        TvCabinet => ([1.2, 1.8], [0.4, 0.5], [0.5, 0.7], true),
        Counter => ([1.8, 3.0], [0.6, 0.62], [0.88, 0.92], true),
        WallCupboard => ([1.8, 3.0], [0.33, 0.36], [0.7, 0.7], true),
        Table => ([1.0, 1.6], [0.7, 0.9], [0.72, 0.78], false),
        Chair => ([0.42, 0.5], [0.42, 0.5], [0.85, 0.95], false),
        Bed => ([1.4, 1.8], [2.0, 2.1], [0.5, 0.6], true),
        Wardrobe => ([1.0, 1.6], [0.55, 0.65], [1.9, 2.1], true),
        Nightstand => ([0.4, 0.5], [0.35, 0.45], [0.45, 0.55], true),
        Desk => ([1.2, 1.6], [0.6, 0.75], [0.72, 0.76], true),
        Bathtub => ([1.6, 1.8], [0.7, 0.8], [0.55, 0.6], true),
        Cabinet => ([0.6, 1.0], [0.35, 0.5], [0.8, 1.2], true),
        ShoeCabinet => ([0.6, 1.0], [0.3, 0.35], [0.8, 1.0], true),
        Rug => ([1.4, 2.2], [1.0, 1.6], [0.01, 0.01], false),
        Plant => ([0.35, 0.6], [0.35, 0.6], [0.7, 1.7], true),
        FloorLamp => ([0.3, 0.45], [0.3, 0.45], [1.45, 1.8], true),
        Closet => (
            [0.8, 1.6],
            [0.55, 0.7],
            [WALL_HEIGHT_M, WALL_HEIGHT_M],
            true,
        ),
        CoatRack => ([0.6, 1.2], [0.3, 0.35], [1.7, 1.8], true),
    }
}

/// Places the furniture of every room, then removes pieces (last placed
/// first) from rooms the robot could not reach.
pub(crate) fn furnish(ctx: &mut Ctx, home: &mut Home) -> Result<(), HomesimError> {
    let spec = ctx.spec;
    for room in 0..home.rooms.len() {
        let kind = home.rooms[room].kind;
        if kind == RoomKind::Hallway && spec.feature_poor_hallway {
            continue;
        }
        let plain = plain_room(spec, kind);
        // Larger rooms hold more: one more pass over the list per 15 m²
        // (at half the odds, without the pieces a room has only one of).
        let area = home.rooms[room].rect.width_m() * home.rooms[room].rect.depth_m();
        let passes = 1 + ((area / 15.0) as usize).min(2);
        let list: Vec<(Item, f64)> = (0..passes)
            .flat_map(|pass| {
                items(kind)
                    .into_iter()
                    .filter(move |item| pass == 0 || !item.kind.one_per_room())
                    .map(move |item| (item, if pass == 0 { 1.0 } else { 0.5 }))
            })
            .collect();
        for (item, odds) in list {
            let p = item.probability * odds * (0.3 + 0.7 * spec.clutter);
            if !ctx.rng.random_bool(p.min(1.0)) {
                continue;
            }
            let seed = ctx.seed(Family::Furniture);
            let seed = mix(&[seed, item.kind as u64]);
            let mut item_rng = Pcg64Mcg::seed_from_u64(seed);
            let (w, d, h, against_wall) = dimensions(item.kind);
            let width = item_rng.random_range(w[0]..=w[1]);
            let depth = item_rng.random_range(d[0]..=d[1]);
            let height = item_rng.random_range(h[0]..=h[1]);
            let Some(frame) = place(
                ctx,
                home,
                room,
                item.kind,
                width,
                depth,
                height,
                against_wall,
            ) else {
                continue;
            };
            let mut build = Build {
                ctx,
                rng: item_rng,
                seed,
                plain,
                clutter: spec.clutter,
            };
            let parts = build.piece(item.kind, &frame, height)?;
            home.furniture.push(Furniture {
                kind: item.kind,
                room,
                rect: frame.rect,
                z0_m: 0.0,
                z1_m: height,
                movable: !against_wall && item.kind != FurnitureKind::Rug,
                parts,
            });
            if item.kind == FurnitureKind::Counter
                && ctx.rng.random_bool(0.8)
                && !home.windows.iter().any(|w| w.near(&frame.rect, 0.1))
            {
                let (_, d, _, _) = dimensions(FurnitureKind::WallCupboard);
                let back = Frame {
                    rect: frame.area([0.0, frame.width()], [0.0, d[0]]),
                    side: frame.side,
                };
                let mut build = Build {
                    ctx,
                    rng: Pcg64Mcg::seed_from_u64(mix(&[seed, 0xc0b])),
                    seed: mix(&[seed, 0xc0b]),
                    plain,
                    clutter: spec.clutter,
                };
                let parts = build.piece(FurnitureKind::WallCupboard, &back, 2.15)?;
                home.furniture.push(Furniture {
                    kind: FurnitureKind::WallCupboard,
                    room,
                    rect: back.rect,
                    z0_m: 1.45,
                    z1_m: 2.15,
                    movable: false,
                    parts,
                });
            }
        }
        if !plain {
            wall_shelves(ctx, home, room)?;
        }
    }
    ensure_reachable(ctx, home);
    Ok(())
}

/// A footprint for a piece in `room` that fits beside what is there, with
/// the side its back faces; `None` after 60 tries.
#[allow(clippy::too_many_arguments)]
fn place(
    ctx: &mut Ctx,
    home: &Home,
    room: usize,
    kind: FurnitureKind,
    width: f64,
    depth: f64,
    height: f64,
    against_wall: bool,
) -> Option<Frame> {
    let interior = home.interior(room);
    (0..60).find_map(|_| {
        let side = SIDES[ctx.rng.random_range(0..4)];
        let rect = if against_wall {
            let (lo, hi) = side.along(&interior);
            if hi - lo < width + 0.1 {
                return None;
            }
            // Closets stand in a corner.
            let a = if kind == FurnitureKind::Closet {
                if ctx.rng.random_bool(0.5) {
                    lo
                } else {
                    hi - width
                }
            } else {
                ctx.rng.random_range(lo + 0.02..hi - width - 0.02)
            };
            let gap = if kind == FurnitureKind::Closet {
                0.0
            } else {
                0.03
            };
            side.place(&interior, a, width, depth, gap)
        } else {
            let m = 0.7;
            // The frame's u runs along y for the x sides, along x for the y sides.
            let (x_extent, y_extent) = match side {
                Side::XMin | Side::XMax => (depth, width),
                Side::YMin | Side::YMax => (width, depth),
            };
            let (x0, x1) = (interior.x0_m + m, interior.x1_m - m - x_extent);
            let (y0, y1) = (interior.y0_m + m, interior.y1_m - m - y_extent);
            if x1 <= x0 || y1 <= y0 {
                return None;
            }
            let x = ctx.rng.random_range(x0..x1);
            let y = ctx.rng.random_range(y0..y1);
            Rect::new(x, y, x + x_extent, y + y_extent)
        };
        let gap = if kind == FurnitureKind::Rug {
            -1.0
        } else if against_wall {
            0.05
        } else {
            0.65
        };
        let tall_blocks_window = height > 0.9 && home.windows.iter().any(|w| w.near(&rect, 0.1));
        let fits =
            home.furniture_fits(room, &rect, &home.furniture, None, gap) && !tall_blocks_window;
        let rug_ok = kind != FurnitureKind::Rug
            || !home
                .furniture
                .iter()
                .any(|f| f.kind == FurnitureKind::Rug && f.room == room);
        (fits && rug_ok).then_some(Frame { rect, side })
    })
}

/// What building one piece needs.
struct Build<'c, 'a> {
    ctx: &'c mut Ctx<'a>,
    rng: Pcg64Mcg,
    seed: u64,
    plain: bool,
    clutter: f64,
}

impl<'c, 'a> Build<'c, 'a> {
    /// A builder for one of a room's fittings (wall shelves, the ceiling
    /// lamp): a seed of its own, rich materials.
    fn fixture(ctx: &'c mut Ctx<'a>, salt: u64) -> Self {
        let seed = mix(&[ctx.seed(Family::Furniture), salt]);
        Self {
            ctx,
            rng: Pcg64Mcg::seed_from_u64(seed),
            seed,
            plain: false,
            clutter: 1.0,
        }
    }

    /// A fresh seed for another texture of this piece.
    fn next_seed(&mut self) -> u64 {
        mix(&[self.seed, self.rng.random::<u64>()])
    }

    fn paint_or(&mut self, lo: f32, hi: f32, rich: impl FnOnce(&mut Self) -> MatId) -> MatId {
        if self.plain {
            let seed = self.next_seed();
            let albedo = lo + (hi - lo) * unit(seed, 7);
            self.ctx.tiled(TextureSpec::Paint { albedo, seed }, 2.0)
        } else {
            rich(self)
        }
    }

    fn wood(&mut self) -> MatId {
        self.paint_or(0.2, 0.6, |b| {
            let seed = b.next_seed();
            b.ctx.wood(seed)
        })
    }

    fn fabric(&mut self) -> MatId {
        self.paint_or(0.2, 0.6, |b| {
            let seed = b.next_seed();
            let albedo = unit(seed, 5) * 0.5 + 0.12;
            b.ctx.tiled(TextureSpec::Fabric { albedo, seed }, 0.8)
        })
    }

    fn fronts(&mut self, lo: f32, hi: f32) -> MatId {
        self.paint_or(lo, hi, |b| {
            let seed = b.next_seed();
            let albedo = lo + (hi - lo) * unit(seed, 9);
            b.ctx.fit(TextureSpec::Fronts { albedo, seed })
        })
    }

    fn label(&mut self) -> MatId {
        self.paint_or(0.1, 0.9, |b| {
            let seed = b.next_seed();
            b.ctx.fit(TextureSpec::Label { seed })
        })
    }

    fn paint(&mut self, lo: f32, hi: f32) -> MatId {
        let seed = self.next_seed();
        let albedo = lo + (hi - lo) * unit(seed, 7);
        self.ctx.tiled(TextureSpec::Paint { albedo, seed }, 2.0)
    }

    /// The boxes of a piece of furniture of `kind` in `frame`, with what
    /// stands on it.
    fn piece(
        &mut self,
        kind: FurnitureKind,
        f: &Frame,
        h: f64,
    ) -> Result<Vec<Block>, HomesimError> {
        use FurnitureKind::*;
        let (w, d) = (f.width(), f.depth());
        let mut parts = Vec::new();
        match kind {
            Sofa | Armchair => {
                let cloth = self.fabric();
                let cushion_cloth = if self.rng.random_bool(0.5) {
                    self.fabric()
                } else {
                    cloth
                };
                let seat = 0.42;
                let arm = self.rng.random_range(0.12..0.22f64).min(w * 0.2);
                let back = self.rng.random_range(0.18..0.25);
                parts.push(f.part([0.0, w], [0.0, d], [0.0, seat - 0.1], Mats::all(cloth)));
                parts.push(f.part([0.0, w], [0.0, back], [seat - 0.1, h], Mats::all(cloth)));
                for u in [[0.0, arm], [w - arm, w]] {
                    parts.push(f.part(u, [back, d], [seat - 0.1, seat + 0.2], Mats::all(cloth)));
                }
                let cushions = if kind == Sofa {
                    self.rng.random_range(2..4)
                } else {
                    1
                };
                let inner = (w - 2.0 * arm) / cushions as f64;
                for k in 0..cushions {
                    let u0 = arm + inner * k as f64 + 0.01;
                    let m = Mats::all(cushion_cloth);
                    parts.push(f.part(
                        [u0, u0 + inner - 0.02],
                        [back, d - 0.02],
                        [seat - 0.1, seat],
                        m,
                    ));
                }
                if !self.plain && self.rng.random_bool(0.7) {
                    let pillow = self.fabric();
                    let u0 =
                        arm + 0.05 + self.rng.random_range(0.0..(w - 2.0 * arm - 0.5).max(0.01));
                    parts.push(f.part(
                        [u0, u0 + 0.4],
                        [back, back + 0.12],
                        [seat, seat + 0.38],
                        Mats::all(pillow),
                    ));
                }
            }
            CoffeeTable | Table | Desk => {
                let wood = self.wood();
                let top = if kind == Table && self.rng.random_bool(0.3) {
                    self.fabric()
                } else {
                    wood
                };
                let thick = 0.04;
                parts.push(f.part(
                    [0.0, w],
                    [0.0, d],
                    [h - thick, h],
                    Mats {
                        front: top,
                        rest: top,
                        top,
                    },
                ));
                if kind == Desk && self.rng.random_bool(0.6) {
                    let fronts = self.fronts(0.3, 0.8);
                    let pw = self.rng.random_range(0.35..0.45);
                    let m = Mats {
                        front: fronts,
                        rest: wood,
                        top: wood,
                    };
                    parts.push(f.part([0.0, pw], [0.0, d - 0.02], [0.0, h - thick], m));
                    parts.push(f.part(
                        [w - 0.05, w],
                        [0.0, d - 0.02],
                        [0.0, h - thick],
                        Mats::all(wood),
                    ));
                } else {
                    parts.extend(f.legs(0.05, h - thick, wood));
                }
                let area = f.area([0.05, w - 0.05], [0.05, d - 0.05]);
                let count = self.rng.random_range(2..5 + (4.0 * self.clutter) as usize);
                parts.extend(self.objects_on(area, h, count)?);
            }
            Chair => {
                let wood = self.wood();
                let seat = if self.rng.random_bool(0.5) {
                    self.fabric()
                } else {
                    wood
                };
                parts.push(f.part([0.0, w], [0.0, d], [0.43, 0.47], Mats::all(seat)));
                parts.extend(f.legs(0.035, 0.43, wood));
                parts.push(f.part([0.0, w], [0.0, 0.04], [0.47, h], Mats::all(wood)));
            }
            Bookshelf => {
                let wood = self.wood();
                let books = if self.plain {
                    wood
                } else {
                    let seed = self.next_seed();
                    self.ctx.fit(TextureSpec::Bookshelf { seed })
                };
                let t = 0.02;
                parts.push(f.part([0.0, t], [0.0, d], [0.0, h], Mats::all(wood)));
                parts.push(f.part([w - t, w], [0.0, d], [0.0, h], Mats::all(wood)));
                parts.push(f.part([0.0, w], [0.0, d], [h - t, h], Mats::all(wood)));
                let m = Mats {
                    front: books,
                    rest: wood,
                    top: wood,
                };
                parts.push(f.part([t, w - t], [0.0, d - 0.05], [0.0, h - t], m));
                // Real boards in front of the four shelf boards the texture draws.
                let row = (h - t) / 4.0;
                for k in 0..4 {
                    let z = row * k as f64;
                    parts.push(f.part(
                        [t, w - t],
                        [d - 0.05, d],
                        [z, z + row * 0.08],
                        Mats::all(wood),
                    ));
                }
                let area = f.area([0.02, w - 0.02], [0.02, d - 0.02]);
                let count = self.rng.random_range(0..3);
                parts.extend(self.objects_on(area, h, count)?);
            }
            TvCabinet | Cabinet | ShoeCabinet | Nightstand | Wardrobe => {
                let body = self.wood();
                let fronts = self.fronts(0.2, 0.85);
                let m = Mats {
                    front: fronts,
                    rest: body,
                    top: body,
                };
                let plinth = 0.06;
                parts.push(f.part([0.0, w], [0.0, d], [plinth, h], m));
                parts.push(f.part(
                    [0.02, w - 0.02],
                    [0.0, d - 0.03],
                    [0.0, plinth],
                    Mats::all(body),
                ));
                if kind == TvCabinet {
                    let screen = self.paint(0.01, 0.05);
                    let sw = self.rng.random_range(0.8..1.3f64).min(w - 0.1);
                    let sh = sw * 0.58;
                    let u0 = (w - sw) / 2.0;
                    parts.push(f.part(
                        [u0, u0 + sw],
                        [0.1, 0.15],
                        [h + 0.05, h + 0.05 + sh],
                        Mats::all(screen),
                    ));
                    parts.push(f.part(
                        [w / 2.0 - 0.15, w / 2.0 + 0.15],
                        [0.05, 0.25],
                        [h, h + 0.05],
                        Mats::all(screen),
                    ));
                }
                let area = f.area([0.02, w - 0.02], [0.02, d - 0.02]);
                let count = match kind {
                    Wardrobe => self.rng.random_range(0..3),
                    Nightstand => self.rng.random_range(1..3),
                    _ => self.rng.random_range(2..4 + (4.0 * self.clutter) as usize),
                };
                if kind == Nightstand || self.rng.random_bool(0.2) {
                    parts.extend(self.table_lamp(area, h));
                }
                parts.extend(self.objects_on(area, h, count)?);
            }
            Counter => {
                let fronts = self.fronts(0.3, 0.9);
                let body = self.paint(0.3, 0.8);
                let top = self.paint_or(0.1, 0.8, |b| {
                    if b.rng.random_bool(0.5) {
                        let seed = b.next_seed();
                        b.ctx.wood(seed)
                    } else {
                        b.ctx.tiles(0.2, 0.8, 0.6)
                    }
                });
                let m = Mats {
                    front: fronts,
                    rest: body,
                    top: body,
                };
                parts.push(f.part([0.0, w], [0.0, d - 0.03], [0.1, h - 0.04], m));
                parts.push(f.part([0.0, w], [0.0, d - 0.08], [0.0, 0.1], Mats::all(body)));
                parts.push(f.part([0.0, w], [0.0, d], [h - 0.04, h], Mats::all(top)));
                let area = f.area([0.05, w - 0.05], [0.05, d - 0.1]);
                let count = self.rng.random_range(3..5 + (6.0 * self.clutter) as usize);
                parts.extend(self.objects_on(area, h, count)?);
            }
            Bed => {
                let wood = self.wood();
                let sheet = self.fabric();
                let duvet = self.fabric();
                let base = 0.3;
                parts.push(f.part([0.0, w], [0.0, d], [0.0, base], Mats::all(wood)));
                parts.push(f.part(
                    [0.02, w - 0.02],
                    [0.05, d - 0.02],
                    [base, h],
                    Mats::all(sheet),
                ));
                let head = self.rng.random_range(0.35..0.7);
                parts.push(f.part([0.0, w], [0.0, 0.06], [0.0, h + head], Mats::all(wood)));
                let fold = self.rng.random_range(0.45..0.8);
                parts.push(f.part(
                    [-0.02, w + 0.02],
                    [fold, d + 0.02],
                    [base + 0.05, h + 0.05],
                    Mats::all(duvet),
                ));
                let pillows = if w > 1.2 { 2 } else { 1 };
                let pw = (w - 0.1) / pillows as f64;
                let pillow = self.fabric();
                for k in 0..pillows {
                    let u0 = 0.05 + pw * k as f64;
                    parts.push(f.part(
                        [u0 + 0.03, u0 + pw - 0.03],
                        [0.08, 0.4],
                        [h, h + 0.13],
                        Mats::all(pillow),
                    ));
                }
            }
            Bathtub => {
                let enamel = self.paint(0.6, 0.9);
                let panel = self.paint_or(0.4, 0.8, |b| b.ctx.tiles(0.3, 0.8, 0.8));
                let m = Mats {
                    front: panel,
                    rest: enamel,
                    top: enamel,
                };
                parts.push(f.part([0.0, w], [0.0, d], [0.0, h], m));
                let area = f.area([0.02, w - 0.02], [0.0, 0.12]);
                let count = self.rng.random_range(1..4);
                parts.extend(self.objects_on(area, h, count)?);
            }
            Rug => {
                let top = if self.plain {
                    self.paint(0.1, 0.5)
                } else if self.rng.random_bool(0.5) {
                    self.ctx.photo_crop()?.0
                } else {
                    self.fabric()
                };
                parts.push(f.part([0.0, w], [0.0, d], [0.0, h], Mats::all(top)));
            }
            Plant => {
                let pot = self.paint_or(0.1, 0.7, |b| {
                    if b.rng.random_bool(0.5) {
                        b.label()
                    } else {
                        b.ctx.tiles(0.2, 0.7, 0.3)
                    }
                });
                let pot_h = self.rng.random_range(0.25..0.4);
                let inset = w * 0.25;
                parts.push(f.part(
                    [inset, w - inset],
                    [inset, d - inset],
                    [0.0, pot_h],
                    Mats::all(pot),
                ));
                let leaves = self.leaves();
                parts.push(f.part([0.0, w], [0.0, d], [pot_h, h], Mats::all(leaves)));
            }
            FloorLamp => {
                let metal = self.paint(0.05, 0.6);
                let shade = self.shade();
                let c = w / 2.0;
                parts.push(f.part(
                    [c - 0.13, c + 0.13],
                    [c - 0.13, c + 0.13],
                    [0.0, 0.03],
                    Mats::all(metal),
                ));
                parts.push(f.part(
                    [c - 0.015, c + 0.015],
                    [c - 0.015, c + 0.015],
                    [0.03, h - 0.3],
                    Mats::all(metal),
                ));
                parts.push(f.part([0.0, w], [0.0, d], [h - 0.32, h], Mats::all(shade)));
            }
            Closet => {
                let fronts = self.fronts(0.35, 0.9);
                let body = self.paint(0.4, 0.8);
                let m = Mats {
                    front: fronts,
                    rest: body,
                    top: body,
                };
                parts.push(f.part([0.0, w], [0.0, d], [0.0, h], m));
            }
            CoatRack => {
                let wood = self.wood();
                parts.push(f.part([0.0, w], [0.0, 0.05], [h - 0.1, h], Mats::all(wood)));
                let coats = self.rng.random_range(2..5);
                let slot = w / coats as f64;
                for k in 0..coats {
                    let coat = self.fabric();
                    let u0 = slot * k as f64 + self.rng.random_range(0.0..slot * 0.2);
                    let bottom = self.rng.random_range(0.75..1.1);
                    parts.push(f.part(
                        [u0, u0 + slot * 0.85],
                        [0.05, 0.22],
                        [bottom, h - 0.12],
                        Mats::all(coat),
                    ));
                }
                for k in 0..self.rng.random_range(1..4) {
                    let shoe = self.paint(0.02, 0.6);
                    let u0 = 0.05 + 0.3 * k as f64;
                    if u0 + 0.25 < w {
                        parts.push(f.part(
                            [u0, u0 + 0.25],
                            [0.05, 0.3],
                            [0.0, 0.1],
                            Mats::all(shoe),
                        ));
                    }
                }
            }
            WallCupboard => {
                // Hung above a counter, its bottom at 1.45 m, its top at `h`.
                let fronts = self.fronts(0.5, 0.9);
                let paint = self.ctx.paint(0.5, 0.9);
                let m = Mats {
                    front: fronts,
                    rest: paint,
                    top: paint,
                };
                parts.push(f.part([0.0, w], [0.0, d], [1.45, h], m));
            }
        }
        Ok(parts)
    }

    fn leaves(&mut self) -> MatId {
        self.paint_or(0.05, 0.3, |b| {
            let seed = b.next_seed();
            b.ctx.fit(TextureSpec::Leaves { seed })
        })
    }

    /// A lamp shade: cloth that glows.
    fn shade(&mut self) -> MatId {
        let seed = self.next_seed();
        let albedo = 0.55 + 0.4 * unit(seed, 3);
        self.ctx.lib.material(
            TextureSpec::Fabric { albedo, seed },
            crate::scene::Mapping::Tiled { size_m: 0.5 },
            true,
        )
    }

    /// A table lamp near a corner of `area` on a surface at height `z`.
    fn table_lamp(&mut self, area: Rect, z: f64) -> Vec<Block> {
        let s = self
            .rng
            .random_range(0.18..0.3f64)
            .min(area.width_m())
            .min(area.depth_m());
        let (x, y) = (area.x0_m + s / 2.0, area.y0_m + s / 2.0);
        let metal = self.paint(0.05, 0.7);
        let shade = self.shade();
        let b = 0.04;
        vec![
            Block::uniform(Rect::new(x - b, y - b, x + b, y + b), z, z + 0.25, metal),
            Block::uniform(
                Rect::new(x - s / 2.0, y - s / 2.0, x + s / 2.0, y + s / 2.0),
                z + 0.22,
                z + 0.45,
                shade,
            ),
        ]
    }

    /// Up to `count` small objects standing on `area` at height `z`, not
    /// overlapping each other.
    fn objects_on(&mut self, area: Rect, z: f64, count: usize) -> Result<Vec<Block>, HomesimError> {
        let mut out: Vec<Block> = Vec::new();
        let mut taken: Vec<Rect> = Vec::new();
        for _ in 0..count {
            let kind = self.rng.random_range(0..6);
            let (w, d, h) = match kind {
                0 => (
                    self.rng.random_range(0.14..0.26),
                    self.rng.random_range(0.1..0.2),
                    0.0,
                ),
                1 => (
                    self.rng.random_range(0.08..0.3),
                    self.rng.random_range(0.08..0.25),
                    self.rng.random_range(0.06..0.3),
                ),
                2 => {
                    let s = self.rng.random_range(0.05..0.1);
                    (s, s, self.rng.random_range(0.15..0.32))
                }
                3 => {
                    let s = self.rng.random_range(0.08..0.18);
                    (s, s, self.rng.random_range(0.12..0.4))
                }
                4 => (
                    self.rng.random_range(0.12..0.25),
                    0.03,
                    self.rng.random_range(0.12..0.3),
                ),
                _ => {
                    let s = self.rng.random_range(0.12..0.25);
                    (s, s, self.rng.random_range(0.2..0.45))
                }
            };
            let (w, d) = if self.rng.random_bool(0.5) {
                (w, d)
            } else {
                (d, w)
            };
            if w > area.width_m() || d > area.depth_m() {
                continue;
            }
            let spot = (0..10).find_map(|_| {
                let x = area.x0_m + self.rng.random_range(0.0..=area.width_m() - w);
                let y = area.y0_m + self.rng.random_range(0.0..=area.depth_m() - d);
                let r = Rect::new(x, y, x + w, y + d);
                (!taken.iter().any(|t| t.near(&r, 0.02))).then_some(r)
            });
            let Some(r) = spot else { continue };
            taken.push(r);
            match kind {
                0 => {
                    // A stack of books.
                    let mut top = z;
                    for _ in 0..self.rng.random_range(1..5) {
                        let t = self.rng.random_range(0.02..0.05);
                        let cover = self.label();
                        let s = self.rng.random_range(0.0..0.02);
                        let book = Rect::new(r.x0_m + s, r.y0_m, r.x1_m - 0.02 + s, r.y1_m);
                        out.push(Block::uniform(book, top, top + t, cover));
                        top += t;
                    }
                }
                3 => {
                    let vase = self.paint_or(0.1, 0.9, |b| b.ctx.tiles(0.1, 0.9, 0.15));
                    out.push(Block::uniform(r, z, z + h, vase));
                }
                4 => {
                    // A framed photo standing up, its picture on every side.
                    let picture = if self.plain {
                        self.paint(0.2, 0.8)
                    } else {
                        self.ctx.photo_crop()?.0
                    };
                    out.push(Block::uniform(r, z, z + h, picture));
                }
                5 => {
                    let pot = self.paint(0.1, 0.8);
                    let leaves = self.leaves();
                    let inset = r.grown(-r.width_m().min(r.depth_m()) * 0.2);
                    out.push(Block::uniform(inset, z, z + h * 0.35, pot));
                    out.push(Block::uniform(r, z + h * 0.35, z + h, leaves));
                }
                _ => {
                    let label = self.label();
                    out.push(Block::uniform(r, z, z + h, label));
                }
            }
        }
        Ok(out)
    }
}

/// Wall shelves with objects on them, on free wall spans of a room.
fn wall_shelves(ctx: &mut Ctx, home: &mut Home, room: usize) -> Result<(), HomesimError> {
    let interior = home.interior(room);
    let tries = 2;
    let count = (0..tries)
        .filter(|_| ctx.rng.random_bool(0.6 * ctx.spec.clutter))
        .count();
    for _ in 0..count {
        let width = ctx.rng.random_range(0.6..1.2);
        let side = SIDES[ctx.rng.random_range(0..4)];
        let r = home.rooms[room].rect;
        let taken: Vec<(Side, f64, f64)> = home
            .doors
            .iter()
            .filter(|d| touches(side, &r, &d.opening))
            .map(|d| {
                let (a, b) = side.along(&d.opening);
                (side, a - 0.3, b + 0.3)
            })
            .collect();
        let Some(a) = free_span(&mut ctx.rng, side, &interior, width, &taken) else {
            continue;
        };
        let rect = side.place(&interior, a, width, 0.22, 0.0);
        let clash = home
            .posters
            .iter()
            .chain(&home.windows)
            .any(|p| p.near(&rect, 0.05))
            || home
                .furniture
                .iter()
                .any(|f| f.rect.near(&rect, 0.05) && f.z1_m > 1.2);
        if clash {
            continue;
        }
        let mut build = Build::fixture(ctx, 0x5e1f);
        let z = build.ctx.rng.random_range(1.25..1.75);
        let board = build.wood();
        let mut parts = vec![Block::uniform(rect, z - 0.025, z, board)];
        let n = build.rng.random_range(2..5);
        parts.extend(build.objects_on(rect.grown(-0.01), z, n)?);
        home.posters.push(rect);
        home.fixed.extend(parts);
    }
    Ok(())
}

/// A lamp under the ceiling of every room (a pendant shade or a flush
/// disc), and the room's point light at its position.
pub(crate) fn ceiling_lamps(ctx: &mut Ctx, home: &mut Home) {
    for room in 0..home.rooms.len() {
        let interior = home.interior(room);
        let (cx, cy) = interior.centre_m();
        let (x, y) = (
            cx + ctx.rng.random_range(-0.2..0.2) * interior.width_m(),
            cy + ctx.rng.random_range(-0.2..0.2) * interior.depth_m(),
        );
        let mut build = Build::fixture(ctx, 0x1a3b);
        let shade = build.shade();
        let s = build.rng.random_range(0.15..0.3);
        let z = if build.rng.random_bool(0.6) {
            let drop = build.rng.random_range(0.3..0.7);
            let cord = build.paint(0.05, 0.5);
            let top = WALL_HEIGHT_M - drop;
            home.fixed.push(Block::uniform(
                Rect::new(x - 0.01, y - 0.01, x + 0.01, y + 0.01),
                top,
                WALL_HEIGHT_M,
                cord,
            ));
            let h = build.rng.random_range(0.12..0.3);
            home.fixed.push(Block::uniform(
                Rect::new(x - s, y - s, x + s, y + s),
                top - h,
                top,
                shade,
            ));
            top - h
        } else {
            home.fixed.push(Block::uniform(
                Rect::new(x - s, y - s, x + s, y + s),
                WALL_HEIGHT_M - 0.06,
                WALL_HEIGHT_M,
                shade,
            ));
            WALL_HEIGHT_M - 0.06
        };
        home.lights.push([x, y, z - 0.05]);
    }
}

/// Removes furniture (last placed first) from rooms the robot cannot reach
/// from the hallway, then from the hallway itself (which pieces there may
/// cut in two).
fn ensure_reachable(ctx: &mut Ctx, home: &mut Home) {
    let clear = ctx.config.robot_radius_m + 0.05;
    loop {
        let grid = Grid::new(&home.footprint, &home.obstacles(&home.furniture));
        let blocked = unreachable_room(home, &grid, clear);
        let Some(room) = blocked else { return };
        match home
            .furniture
            .iter()
            .rposition(|f| f.room == room && f.is_obstacle())
            .or_else(|| {
                home.furniture
                    .iter()
                    .rposition(|f| f.room == 0 && f.is_obstacle())
            }) {
            Some(i) => {
                home.furniture.remove(i);
            }
            None => return,
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::HomesimConfig;
    use crate::scenario::Scenario;

    #[test]
    fn every_part_lies_on_its_piece_and_inside_its_room() {
        let mut config = HomesimConfig::default();
        for run in &mut config.runs {
            run.images = Some(2);
        }
        let scenario = Scenario::generate(&config).expect("the chapter's homes generate");
        let mut parts = 0;
        for home in scenario.homes() {
            for f in &home.furniture {
                let interior = home.interior(f.room);
                assert!(!f.parts.is_empty(), "{:?} has no parts", f.kind);
                for p in &f.parts {
                    parts += 1;
                    // Duvets and worktops overhang by 2 cm at most.
                    assert!(
                        f.rect.grown(0.021).encloses(&p.rect),
                        "{:?}: part {:?} outside {:?}",
                        f.kind,
                        p.rect,
                        f.rect
                    );
                    assert!(
                        interior.grown(0.021).encloses(&p.rect),
                        "{:?} leaves its room",
                        f.kind
                    );
                    assert!(
                        p.z0_m < p.z1_m && p.z0_m >= 0.0,
                        "{:?}: {} .. {}",
                        f.kind,
                        p.z0_m,
                        p.z1_m
                    );
                    assert!(
                        p.z1_m <= crate::WALL_HEIGHT_M + 1e-9,
                        "{:?} goes through the ceiling",
                        f.kind
                    );
                }
                // What stands on a piece starts at or above the floor and
                // its lowest part is on the floor (or hangs, for wall cupboards).
                let lowest = f.parts.iter().map(|p| p.z0_m).fold(f64::INFINITY, f64::min);
                assert!(
                    (lowest - f.z0_m).abs() < 0.11,
                    "{:?} floats: {lowest}",
                    f.kind
                );
            }
        }
        assert!(parts > 300, "{parts} parts in the chapter's homes");
    }
}
