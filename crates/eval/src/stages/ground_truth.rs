//! The ground truth the evaluation compares against: each pair's homes,
//! rooms and true relative pose, and a cache key over it.

use dataset::{Dataset, PairId, RelativePose};

use crate::cache::CacheKey;

/// Ground truth of one evaluated pair.
#[derive(Clone, Copy, Debug)]
pub struct PairTruth {
    /// The pair.
    pub pair: PairId,
    /// Home index of image i (in the order of [`home_names`]).
    pub home_i: u16,
    /// Home index of image j.
    pub home_j: u16,
    /// Room index of image i (in the order of [`room_names`]), if it has a room.
    pub room_i: Option<u16>,
    /// Room index of image j.
    pub room_j: Option<u16>,
    /// The true relative pose of the cameras.
    pub pose: RelativePose,
    /// Distance between the two cameras, metres (meaningful within a home).
    pub baseline_m: f64,
}

/// The distinct homes of the dataset's runs, in order of first appearance.
pub fn home_names(dataset: &Dataset) -> Vec<String> {
    let mut homes: Vec<String> = Vec::new();
    for run in &dataset.runs {
        if !homes.contains(&run.home) {
            homes.push(run.home.clone());
        }
    }
    homes
}

/// The distinct rooms of the dataset's images, each as `home/room`, in
/// order of first appearance (a room name means one room per home).
pub fn room_names(dataset: &Dataset) -> Vec<String> {
    let mut rooms: Vec<String> = Vec::new();
    for k in 0..dataset.images.len() {
        if let Some(name) = room_name(dataset, dataset::ImageId(k as u32))
            && !rooms.contains(&name)
        {
            rooms.push(name);
        }
    }
    rooms
}

fn room_name(dataset: &Dataset, image: dataset::ImageId) -> Option<String> {
    let room = dataset.images[image.index()].room.as_deref()?;
    Some(format!("{}/{room}", dataset.home_of(image)))
}

/// The room index (in [`room_names`] order) of every image that has a room.
pub fn room_indices(dataset: &Dataset) -> Vec<Option<u16>> {
    let rooms = room_names(dataset);
    (0..dataset.images.len())
        .map(|k| {
            room_name(dataset, dataset::ImageId(k as u32))
                .and_then(|name| rooms.iter().position(|r| *r == name))
                .map(|r| r as u16)
        })
        .collect()
}

/// The ground truth of every pair.
pub fn pair_truth(dataset: &Dataset, pairs: &[PairId]) -> Vec<PairTruth> {
    let homes = home_names(dataset);
    let rooms = room_indices(dataset);
    let home_index = |id: dataset::ImageId| {
        homes
            .iter()
            .position(|h| h == dataset.home_of(id))
            .expect("every run's home is listed") as u16
    };
    pairs
        .iter()
        .map(|&pair| {
            let (pi, pj) = (
                dataset.camera_pose(pair.lo()),
                dataset.camera_pose(pair.hi()),
            );
            PairTruth {
                pair,
                home_i: home_index(pair.lo()),
                home_j: home_index(pair.hi()),
                room_i: rooms[pair.lo().index()],
                room_j: rooms[pair.hi().index()],
                pose: RelativePose::from_world(&pi, &pj),
                baseline_m: pi.distance_m(&pj),
            }
        })
        .collect()
}

/// A key over the ground truth of the images of `pairs`: each one's camera
/// pose, home and room (what a trained model must be retrained on when
/// it changes).
pub fn key(dataset: &Dataset, pairs: &[dataset::PairId]) -> CacheKey {
    let mut images: Vec<dataset::ImageId> = pairs.iter().flat_map(|p| [p.lo(), p.hi()]).collect();
    images.sort_unstable();
    images.dedup();
    #[derive(serde::Serialize)]
    struct Truth<'a> {
        image: u32,
        pose: (f64, f64, f64),
        home: &'a str,
        room: Option<&'a str>,
    }
    let truth: Vec<Truth<'_>> = images
        .iter()
        .map(|&id| {
            let pose = dataset.camera_pose(id);
            Truth {
                image: id.0,
                pose: (pose.x_m, pose.y_m, pose.psi_rad),
                home: dataset.home_of(id),
                room: dataset.images[id.index()].room.as_deref(),
            }
        })
        .collect();
    CacheKey::new("ground-truth", 1, &truth, &[])
}
