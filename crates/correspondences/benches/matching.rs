//! Matching cost per pair of unit-normalised 32-d descriptors (the `surf32`
//! shape), one thread: `match/surf32_500x500` (the size) and
//! `match/surf32_150x150` (the mean keypoint count of the real images is about
//! 130) for the fast matcher, `match/surf32_500x500_naive` for the exact
//! reference, for the ratio; `…_prepared` for [`match_prepared`] on sets
//! prepared once outside the loop (as when one image is matched against
//! many).

use correspondences::{
    DescriptorSet, MatchConfig, PreparedDescriptors, match_descriptors, match_descriptors_naive,
    match_prepared,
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
        let (pa, pb) = (PreparedDescriptors::new(&sa), PreparedDescriptors::new(&sb));
        group.bench_function(format!("surf32_{rows}x{rows}_prepared"), |bench| {
            bench.iter(|| match_prepared(&pa, &pb, &config).expect("valid"))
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
