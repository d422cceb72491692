//! Matching cost per pair of unit-normalised 32-d descriptors (the `surf32`
//! shape), one thread: `match/surf32_500x500` (the size) and
//! `match/surf32_150x150` (the mean keypoint count of the real images is about
//! 130) for the fast matcher with its default f32 first pass,
//! `match/surf32_500x500_naive` for the exact reference, for the ratio;
//! `…_int8` with the int8 first pass and `…_int8_prepared` for
//! [`match_prepared`] on sets quantised once outside the loop (as when one
//! image is matched against many).
//!
//! The rows are uniform random directions, half of `b` noisy copies of rows
//! of `a`: nearest neighbours are far better separated than between SURF
//! descriptors of real images, which flatters the int8 pass (see
//! `FirstPass::Int8`). `match/surf32_rendered_213x226` (and `…_int8`)
//! match the real `surf32` descriptors of two rendered panoramas about 30 cm
//! apart (`benches/fixtures/`, see the README there).

use correspondences::{
    DescriptorSet, FirstPass, MatchConfig, PreparedDescriptors, match_descriptors,
    match_descriptors_naive, match_prepared,
};
use criterion::{Criterion, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

/// Unit 32-d rows; half of `b` are noisy copies of rows of `a`, as between
/// two views of the same place.
fn descriptors(rows: usize, dim: usize) -> (Vec<f32>, Vec<f32>) {
    let mut rng = Pcg64::seed_from_u64(2008);
    let mut uniform = move || (rng.next_u32() >> 8) as f32 / (1u32 << 24) as f32 - 0.5;
    let mut unit_rows = |base: Option<&[f32]>| -> Vec<f32> {
        let mut out = Vec::with_capacity(rows * dim);
        for r in 0..rows {
            let mut row: Vec<f32> = (0..dim)
                .map(|k| match base {
                    Some(a) if r % 2 == 0 => a[((r * 7) % rows) * dim + k] + 0.05 * uniform(),
                    _ => uniform(),
                })
                .collect();
            let n = row.iter().map(|x| x * x).sum::<f32>().sqrt();
            row.iter_mut().for_each(|x| *x /= n);
            out.extend(row);
        }
        out
    };
    let a = unit_rows(None);
    let b = unit_rows(Some(&a));
    (a, b)
}

/// Little-endian f32 values of a fixture file.
fn floats(bytes: &[u8]) -> Vec<f32> {
    bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect()
}

fn bench(c: &mut Criterion) {
    let config = MatchConfig::default();
    let mut group = c.benchmark_group("match");
    for rows in [500, 150] {
        let (a, b) = descriptors(rows, 32);
        let sa = DescriptorSet::new(&a, 32, None).expect("valid set");
        let sb = DescriptorSet::new(&b, 32, None).expect("valid set");
        group.bench_function(format!("surf32_{rows}x{rows}"), |bench| {
            bench.iter(|| match_descriptors(&sa, &sb, &config).expect("valid"))
        });
        let int8 = MatchConfig {
            first_pass: FirstPass::Int8,
            ..config
        };
        group.bench_function(format!("surf32_{rows}x{rows}_int8"), |bench| {
            bench.iter(|| match_descriptors(&sa, &sb, &int8).expect("valid"))
        });
        let (pa, pb) = (
            PreparedDescriptors::new(&sa, FirstPass::Int8),
            PreparedDescriptors::new(&sb, FirstPass::Int8),
        );
        group.bench_function(format!("surf32_{rows}x{rows}_int8_prepared"), |bench| {
            bench.iter(|| match_prepared(&pa, &pb, &int8).expect("valid"))
        });
    }
    let (a, b) = (
        floats(include_bytes!("fixtures/almere4_000.f32")),
        floats(include_bytes!("fixtures/almere4_001.f32")),
    );
    let sa = DescriptorSet::new(&a, 32, None).expect("valid set");
    let sb = DescriptorSet::new(&b, 32, None).expect("valid set");
    assert_eq!((sa.rows(), sb.rows()), (213, 226));
    for (id, config) in [
        ("surf32_rendered_213x226", config),
        (
            "surf32_rendered_213x226_int8",
            MatchConfig {
                first_pass: FirstPass::Int8,
                ..config
            },
        ),
    ] {
        group.bench_function(id, |bench| {
            bench.iter(|| match_descriptors(&sa, &sb, &config).expect("valid"))
        });
    }
    let (a, b) = descriptors(500, 32);
    let sa = DescriptorSet::new(&a, 32, None).expect("valid set");
    let sb = DescriptorSet::new(&b, 32, None).expect("valid set");
    group.bench_function("surf32_500x500_naive", |bench| {
        bench.iter(|| match_descriptors_naive(&sa, &sb, &config).expect("valid"))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
