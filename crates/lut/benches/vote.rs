//! Criterion benchmarks of the LUT measure (issue 6): the per-pair vote with
//! 50 correspondences for LUT16 and LUT128 (`lut/vote_…`: the best-bin score
//! of Eq. 4.5; `lut/rotation_…`: the best-rotation posterior of the `-rot`
//! measures; `lut/window_…`: the rotation window of the `-win` measures;
//! `lut/same_place_…`: the vote and the same-place probability of the
//! `-same` measures), the vote of every copy of the kernel this CPU runs
//! (`lut/kernel/<copy>/…`: portable, AVX2, AVX-512, AVX-512 with VBMI), and
//! training per million correspondences. One core: the vote is
//! single-threaded.

use std::f64::consts::PI;
use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use dataset::RelativePose;
use lut::{BinnedCorrespondence, LutConfig, LutTable, LutTrainer, TrainingSetHash};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

fn random_correspondences(rng: &mut Pcg64, n_bins: u16, count: usize) -> Vec<BinnedCorrespondence> {
    (0..count)
        .map(|_| BinnedCorrespondence {
            a_i: rng.random_range(0..n_bins),
            a_j: rng.random_range(0..n_bins),
            z: rng.random_range(0..n_bins),
        })
        .collect()
}

fn random_pose(rng: &mut Pcg64) -> RelativePose {
    RelativePose::new(rng.random_range(-PI..PI), rng.random_range(-PI..PI))
}

/// A table trained on random counts (its values do not change the cost).
fn table(n_bins: u16, rng: &mut Pcg64) -> LutTable {
    let config = LutConfig {
        n_bins,
        ..LutConfig::default()
    };
    let mut trainer = LutTrainer::new(&config).expect("valid config");
    for _ in 0..2_000 {
        let correspondences = random_correspondences(rng, n_bins, 50);
        trainer
            .add_pair(&correspondences, random_pose(rng))
            .expect("bins in range");
    }
    trainer.finish(TrainingSetHash([0; 32]))
}

/// The vote of every copy of the kernel this CPU runs (the portable and
/// AVX2 copies on any x86-64), `lut/kernel/<copy>/vote_n50_b<N>`.
fn vote_per_kernel(c: &mut Criterion) {
    let mut rng = Pcg64::seed_from_u64(6);
    for n_bins in [16, 128] {
        let table = table(n_bins, &mut rng);
        let pairs: Vec<_> = (0..64)
            .map(|_| random_correspondences(&mut rng, n_bins, 50))
            .collect();
        let mut grid = lut::LutScratch::default();
        for kernel in lut::VoteKernel::available() {
            let id = format!("lut/kernel/{}/vote_n50_b{n_bins}", kernel.name());
            let mut next = 0;
            c.bench_function(&id, |b| {
                b.iter(|| {
                    next = (next + 1) % pairs.len();
                    black_box(table.score_into_with(kernel, black_box(&pairs[next]), &mut grid))
                })
            });
        }
    }
}

fn vote(c: &mut Criterion) {
    let mut rng = Pcg64::seed_from_u64(6);
    for (n_bins, id) in [(16, "lut/vote_n50_b16"), (128, "lut/vote_n50_b128")] {
        let table = table(n_bins, &mut rng);
        // Several pairs, so that table rows are not all warm in cache.
        let pairs: Vec<_> = (0..64)
            .map(|_| random_correspondences(&mut rng, n_bins, 50))
            .collect();
        let mut grid = lut::LutScratch::default();
        let mut next = 0;
        c.bench_function(id, |b| {
            b.iter(|| {
                next = (next + 1) % pairs.len();
                black_box(table.score_into(black_box(&pairs[next]), &mut grid))
            })
        });
        let rotation = id.replace("vote", "rotation");
        c.bench_function(&rotation, |b| {
            b.iter(|| {
                next = (next + 1) % pairs.len();
                black_box(table.score_rotation_into(black_box(&pairs[next]), &mut grid))
            })
        });
        let window = id.replace("vote", "window");
        c.bench_function(&window, |b| {
            b.iter(|| {
                next = (next + 1) % pairs.len();
                black_box(table.score_window_into(black_box(&pairs[next]), PI / 16.0, &mut grid))
            })
        });
        let model = same_place_model(&table, &mut rng);
        let same_place = id.replace("vote", "same_place");
        c.bench_function(&same_place, |b| {
            b.iter(|| {
                next = (next + 1) % pairs.len();
                let c = black_box(&pairs[next]);
                let pose = table.score_into(c, &mut grid).expect("bins in range");
                black_box(model.score(&pose, c, 250, 230))
            })
        });
    }
}

/// A same-place model trained on random pairs (its values do not change
/// the cost).
fn same_place_model(table: &LutTable, rng: &mut Pcg64) -> lut::SamePlaceModel {
    let n_bins = table.n_bins();
    let mut trainer = lut::SamePlaceTrainer::new(&table.binning());
    for k in 0..2_000 {
        let count = rng.random_range(5..80);
        let forward = random_correspondences(rng, n_bins, count);
        trainer
            .add_pair(&forward, &forward, 250, 230, k % 4 == 0)
            .expect("bins in range");
    }
    trainer.finish(1.0).expect("pairs of both kinds")
}

fn train(c: &mut Criterion) {
    let mut rng = Pcg64::seed_from_u64(60);
    let config = LutConfig::default();
    // 20 000 pairs of 50 correspondences: one million.
    let pairs: Vec<_> = (0..20_000)
        .map(|_| {
            (
                random_correspondences(&mut rng, config.n_bins, 50),
                random_pose(&mut rng),
            )
        })
        .collect();
    let mut trainer = LutTrainer::new(&config).expect("valid config");
    let mut group = c.benchmark_group("lut");
    group.sample_size(10);
    group.bench_function("train_1m", |b| {
        b.iter(|| {
            for (correspondences, pose) in &pairs {
                trainer
                    .add_pair(correspondences, *pose)
                    .expect("bins in range");
            }
        })
    });
    group.finish();
}

criterion_group!(benches, vote, vote_per_kernel, train);
criterion_main!(benches);
