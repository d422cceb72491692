//! Pictures of the data themselves: floor plans with trajectories, a
//! contact sheet of panoramas, and images with their keypoints drawn.

use std::path::Path;

use anyhow::Result;
use dataset::ImageId;
use image::{Rgb, RgbImage};

use super::figures::write_png;
use super::html::PageFigure;
use crate::config::ReportConfig;
use crate::stages::dataset_stage::PreparedDataset;
use crate::stages::features_stage::ImageFeatures;

/// Writes the floor plans (synthetic homes only), the contact sheet and the
/// keypoint pictures.
pub fn write_dataset_pictures(
    out: &Path,
    prepared: &PreparedDataset,
    features: &ImageFeatures,
    config: &ReportConfig,
    page: &mut Vec<PageFigure>,
) -> Result<()> {
    let dataset = &prepared.dataset;
    if let Some(scenario) = &prepared.scenario {
        for home in scenario.homes() {
            let trajectories: Vec<(&str, Vec<dataset::WorldPose>)> = scenario
                .runs()
                .iter()
                .filter(|run| run.home == home.name)
                .map(|run| {
                    (
                        run.name.as_str(),
                        run.images.iter().map(|s| s.true_pose).collect(),
                    )
                })
                .collect();
            let borrowed: Vec<(&str, &[dataset::WorldPose])> = trajectories
                .iter()
                .map(|(n, p)| (*n, p.as_slice()))
                .collect();
            let picture = homesim::draw_floor_plan(home, &borrowed);
            let stem = format!("floor_plan_{}", home.name);
            write_png(&out.join(format!("{stem}.png")), &picture)?;
            let runs: Vec<&str> = borrowed.iter().map(|(n, _)| *n).collect();
            page.push(PageFigure {
                stem,
                has_svg: false,
                caption: format!(
                    "Floor plan of {} with the trajectories of {}",
                    home.name,
                    runs.join(", ")
                ),
            });
        }
    }
    let count = config.contact_sheet_images.min(dataset.images.len());
    if let Some(step) = dataset.images.len().checked_div(count) {
        let chosen: Vec<ImageId> = (0..count).map(|k| ImageId((k * step) as u32)).collect();
        let sheet = stacked(prepared, &chosen)?;
        write_png(&out.join("contact_sheet.png"), &sheet)?;
        let names: Vec<String> = chosen
            .iter()
            .map(|i| dataset.images[i.index()].path.clone())
            .collect();
        page.push(PageFigure {
            stem: "contact_sheet".into(),
            has_svg: false,
            caption: format!("Sample panoramas, top to bottom: {}", names.join(", ")),
        });
    }
    for k in 0..config.keypoint_images.min(dataset.images.len()) {
        let id = ImageId((k * dataset.images.len() / config.keypoint_images.max(1)) as u32);
        let picture = with_keypoints(prepared, features, id)?;
        let stem = format!("keypoints_{}", id.0);
        write_png(&out.join(format!("{stem}.png")), &picture)?;
        page.push(PageFigure {
            stem,
            has_svg: false,
            caption: format!(
                "{} with its {} SURF keypoints (circle radius: the blob σ of its scale)",
                dataset.images[id.index()].path,
                features.per_image[id.index()].len()
            ),
        });
    }
    Ok(())
}

/// The chosen images stacked top to bottom with a thin white gap (4
/// pixels), as the measures see them.
pub(crate) fn stacked(prepared: &PreparedDataset, images: &[ImageId]) -> Result<RgbImage> {
    let (width, height) = prepared.dataset.camera.size();
    let gap = 4;
    let mut sheet = RgbImage::from_pixel(
        width,
        images.len() as u32 * (height + gap),
        Rgb([255, 255, 255]),
    );
    for (row, &id) in images.iter().enumerate() {
        let grey = prepared.dataset.read_image(id)?;
        for (x, y, p) in grey.enumerate_pixels() {
            sheet.put_pixel(x, row as u32 * (height + gap) + y, Rgb([p.0[0]; 3]));
        }
    }
    Ok(sheet)
}

/// An image with a circle per keypoint (radius: the blob σ its scale answers to).
fn with_keypoints(
    prepared: &PreparedDataset,
    features: &ImageFeatures,
    id: ImageId,
) -> Result<RgbImage> {
    let grey = prepared.dataset.read_image(id)?;
    let mut picture = RgbImage::from_fn(grey.width(), grey.height(), |x, y| {
        Rgb([grey.get_pixel(x, y).0[0]; 3])
    });
    let (w, h) = (picture.width() as i64, picture.height() as i64);
    for keypoint in features.per_image[id.index()].keypoints() {
        let colour = if keypoint.laplacian_positive {
            Rgb([255, 60, 0])
        } else {
            Rgb([0, 160, 255])
        };
        let radius = f64::from(keypoint.blob_sigma_px()).max(1.5);
        let steps = (radius * 8.0).ceil() as usize;
        for s in 0..steps {
            let angle = std::f64::consts::TAU * s as f64 / steps as f64;
            let x = (f64::from(keypoint.x_px) + radius * angle.cos()).round() as i64;
            let y = (f64::from(keypoint.y_px) + radius * angle.sin()).round() as i64;
            if y >= 0 && y < h {
                picture.put_pixel(x.rem_euclid(w) as u32, y as u32, colour);
            }
        }
    }
    Ok(picture)
}
