//! A picture of a home's floor plan with run trajectories.

use dataset::WorldPose;
use image::{Rgb, RgbImage};

use crate::home::{Home, RoomKind};
use crate::scene::Rect;

/// Pixels per metre of the floor-plan picture.
pub const FLOOR_PLAN_PX_PER_M: f64 = 50.0;
/// Border around the home, pixels.
const MARGIN_PX: f64 = 20.0;

/// Trajectory colours, one per run in order (then repeating).
const PALETTE: [[u8; 3]; 6] = [
    [214, 39, 40],
    [31, 119, 180],
    [44, 160, 44],
    [148, 103, 189],
    [255, 127, 14],
    [23, 190, 207],
];

/// Draws the floor plan of `home` (rooms tinted by kind, walls, doors in
/// green, windows in light blue, posters in violet, furniture in grey) with
/// each trajectory `(run name, poses)` as a polyline in its own colour and a
/// square at its start. World y points up in the picture.
pub fn draw_floor_plan(home: &Home, trajectories: &[(&str, &[WorldPose])]) -> RgbImage {
    let fp = home.footprint;
    let width = (fp.width_m() * FLOOR_PLAN_PX_PER_M + 2.0 * MARGIN_PX).ceil() as u32;
    let height = (fp.depth_m() * FLOOR_PLAN_PX_PER_M + 2.0 * MARGIN_PX).ceil() as u32;
    let mut img = RgbImage::from_pixel(width, height, Rgb([255, 255, 255]));
    let to_px = |x: f64, y: f64| {
        (
            MARGIN_PX + (x - fp.x0_m) * FLOOR_PLAN_PX_PER_M,
            height as f64 - MARGIN_PX - (y - fp.y0_m) * FLOOR_PLAN_PX_PER_M,
        )
    };
    let fill = |img: &mut RgbImage, r: &Rect, colour: [u8; 3]| {
        let (x0, y1) = to_px(r.x0_m, r.y0_m);
        let (x1, y0) = to_px(r.x1_m, r.y1_m);
        let (x0, x1) = (x0.floor().max(0.0) as u32, (x1.ceil() as u32).min(width));
        let (y0, y1) = (y0.floor().max(0.0) as u32, (y1.ceil() as u32).min(height));
        for y in y0..y1 {
            for x in x0..x1 {
                img.put_pixel(x, y, Rgb(colour));
            }
        }
    };
    for room in &home.rooms {
        let tint = match room.kind {
            RoomKind::Hallway => [235, 235, 235],
            RoomKind::LivingRoom => [250, 240, 215],
            RoomKind::Kitchen => [220, 240, 250],
            RoomKind::Bedroom => [240, 225, 240],
            RoomKind::Bathroom => [215, 245, 235],
            RoomKind::Study => [245, 245, 210],
        };
        fill(&mut img, &room.rect, tint);
    }
    for f in &home.furniture {
        let grey = if f.is_obstacle() {
            [150, 150, 150]
        } else {
            [200, 200, 190]
        };
        fill(&mut img, &f.rect, grey);
    }
    for wall in &home.walls {
        fill(&mut img, wall, [40, 40, 40]);
    }
    for door in &home.doors {
        fill(&mut img, &door.opening, [60, 180, 75]);
    }
    for window in &home.windows {
        fill(&mut img, &window.grown(0.02), [120, 190, 255]);
    }
    for poster in &home.posters {
        fill(&mut img, &poster.grown(0.02), [170, 90, 200]);
    }
    for (k, (_, poses)) in trajectories.iter().enumerate() {
        let colour = Rgb(PALETTE[k % PALETTE.len()]);
        for pair in poses.windows(2) {
            let a = to_px(pair[0].x_m, pair[0].y_m);
            let b = to_px(pair[1].x_m, pair[1].y_m);
            line(&mut img, a, b, colour);
        }
        if let Some(p) = poses.first() {
            let (x, y) = to_px(p.x_m, p.y_m);
            for dy in -3i64..=3 {
                for dx in -3i64..=3 {
                    put(&mut img, x as i64 + dx, y as i64 + dy, colour);
                }
            }
        }
    }
    img
}

fn put(img: &mut RgbImage, x: i64, y: i64, colour: Rgb<u8>) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, colour);
    }
}

/// A line two pixels wide by stepping along its longer axis.
fn line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), colour: Rgb<u8>) {
    let steps = (b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil().max(1.0) as usize;
    for i in 0..=steps {
        let f = i as f64 / steps as f64;
        let x = (a.0 + f * (b.0 - a.0)).round() as i64;
        let y = (a.1 + f * (b.1 - a.1)).round() as i64;
        put(img, x, y, colour);
        put(img, x + 1, y, colour);
        put(img, x, y + 1, colour);
    }
}
