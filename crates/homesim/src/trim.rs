//! The fittings every real home has around its doors and along its walls
//! (`docs/homes.md` §2): door frames, open door leaves in the home's own door
//! style, skirting boards, light switches and sockets. Their shapes are
//! generic, as in real homes; their materials (door style, trim paint) are
//! the home's own.

use rand::RngExt;

use crate::home::{Ctx, DOOR_HEIGHT_M, DOOR_WIDTH_M, Family, Home, SIDES, touches, unit};
use crate::scene::{Block, MatId, Rect};
use crate::texture::TextureSpec;

/// Width of a door frame's moulding, metres.
const FRAME_WIDTH_M: f64 = 0.07;
/// How far a door frame stands out of the wall, metres.
const FRAME_DEPTH_M: f64 = 0.02;
/// Thickness of a door leaf, metres.
const LEAF_DEPTH_M: f64 = 0.04;

/// Adds frames and open leaves to every door, skirting boards, switches
/// and sockets to every room. Call before [`crate::home`]'s decoration, so
/// that pictures and windows keep clear of what it puts on the walls (it
/// records them in [`Home::posters`]).
pub(crate) fn fit_out(ctx: &mut Ctx, home: &mut Home) {
    let plain = ctx.spec.feature_poor;
    let trim = ctx.paint(0.55, 0.95);
    let door_style = if plain {
        ctx.paint(0.4, 0.8)
    } else {
        let seed = ctx.seed(Family::Wood);
        let albedo = 0.2 + 0.6 * unit(seed, 11);
        ctx.fit(TextureSpec::Door { albedo, seed })
    };
    let plate = ctx.paint(0.75, 0.95);
    let doors = home.doors.clone();
    for (k, door) in doors.iter().enumerate() {
        let o = door.opening;
        // Walls along x have openings thin in y, and the other way round.
        let along_x = o.width_m() > o.depth_m();
        let (a0, a1) = if along_x {
            (o.x0_m, o.x1_m)
        } else {
            (o.y0_m, o.y1_m)
        };
        let (c0, c1) = if along_x {
            (o.y0_m, o.y1_m)
        } else {
            (o.x0_m, o.x1_m)
        };
        // A box from `a` to `b` along the wall and `c` to `d` across it.
        let rect = |a: f64, b: f64, c: f64, d: f64| {
            if along_x {
                Rect::new(a, c, b, d)
            } else {
                Rect::new(c, a, d, b)
            }
        };
        let swing_face = ctx.rng.random_range(0..2);
        for face in 0..2 {
            // The wall face and the direction into the room in front of it.
            let (wall, out) = if face == 0 { (c0, -1.0) } else { (c1, 1.0) };
            let front = wall + out * FRAME_DEPTH_M;
            let (fw, top) = (FRAME_WIDTH_M, DOOR_HEIGHT_M + FRAME_WIDTH_M);
            for jamb in [
                rect(a0 - fw, a0, wall, front),
                rect(a1, a1 + fw, wall, front),
            ] {
                home.fixed.push(Block::uniform(jamb, 0.0, top, trim));
                home.posters.push(jamb);
            }
            // The head spans the opening above the robot: no obstacle.
            let head = rect(a0 - fw, a1 + fw, wall, front);
            home.fixed
                .push(Block::uniform(head, DOOR_HEIGHT_M, top, trim));
            // A light switch beside the frame.
            let s = a1 + fw + 0.05;
            let switch = rect(s, s + 0.08, wall, wall + out * 0.012);
            home.fixed.push(Block::uniform(switch, 1.0, 1.08, plate));
            // The leaf stands open against the wall beside the frame, on
            // one face, hinged on the side where it fits.
            if face != swing_face {
                continue;
            }
            let Some(room) = (if along_x {
                home.room_at(0.5 * (a0 + a1), wall + out * 0.2)
            } else {
                home.room_at(wall + out * 0.2, 0.5 * (a0 + a1))
            }) else {
                continue;
            };
            let interior = home.interior(room);
            let (lo, hi) = if along_x {
                (interior.x0_m, interior.x1_m)
            } else {
                (interior.y0_m, interior.y1_m)
            };
            let leaf_w = DOOR_WIDTH_M - 0.05;
            let hinge_first = ctx.rng.random_bool(0.5);
            let candidates = [
                (a0 - fw - leaf_w, a0 - fw),
                (a1 + fw + 0.15, a1 + fw + 0.15 + leaf_w),
            ];
            let order = if hinge_first { [0, 1] } else { [1, 0] };
            let leaf = order.into_iter().map(|i| candidates[i]).find(|&(a, b)| {
                let r = rect(a, b, front, front + out * LEAF_DEPTH_M);
                a > lo + 0.05
                    && b < hi - 0.05
                    && !doors
                        .iter()
                        .enumerate()
                        .any(|(j, d)| j != k && d.opening.grown(0.3).near(&r, 0.0))
            });
            if let Some((a, b)) = leaf {
                let r = rect(a, b, front, front + out * LEAF_DEPTH_M);
                home.fixed
                    .push(Block::uniform(r, 0.01, DOOR_HEIGHT_M - 0.01, door_style));
                home.posters.push(r);
            }
        }
    }
    for room in 0..home.rooms.len() {
        skirting_and_sockets(ctx, home, room, trim, plate);
    }
}

/// Skirting boards along the room's walls, broken at the doors, and a few
/// sockets just above them.
fn skirting_and_sockets(ctx: &mut Ctx, home: &mut Home, room: usize, trim: MatId, plate: MatId) {
    let interior = home.interior(room);
    let r = home.rooms[room].rect;
    let height = ctx.rng.random_range(0.06..0.12);
    for side in SIDES {
        let (lo, hi) = side.along(&interior);
        let mut gaps: Vec<(f64, f64)> = home
            .doors
            .iter()
            .filter(|d| touches(side, &r, &d.opening))
            .map(|d| {
                let (a, b) = side.along(&d.opening);
                (a - FRAME_WIDTH_M, b + FRAME_WIDTH_M)
            })
            .collect();
        gaps.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut start = lo;
        for (a, b) in gaps.into_iter().chain([(hi, hi)]) {
            if a - start > 0.02 {
                let piece = side.place(&interior, start, a - start, 0.015, 0.0);
                home.fixed.push(Block::uniform(piece, 0.0, height, trim));
            }
            start = start.max(b);
        }
        if ctx.rng.random_bool(0.5) && hi - lo > 1.0 {
            let a = ctx.rng.random_range(lo + 0.3..hi - 0.4);
            let free = !home.doors.iter().any(|d| {
                touches(side, &r, &d.opening) && {
                    let (d0, d1) = side.along(&d.opening);
                    a < d1 + 0.2 && a + 0.16 > d0 - 0.2
                }
            });
            if free {
                let rect = side.place(&interior, a, 0.16, 0.012, 0.0);
                home.fixed.push(Block::uniform(rect, 0.25, 0.33, plate));
            }
        }
    }
}
