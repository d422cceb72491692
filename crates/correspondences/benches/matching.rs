//! Matching cost per pair of unit-normalised 32-d descriptors (the `surf32`
//! shape), one thread: `match/surf32_500x500` (the size) and
//! `match/surf32_150x150` (the mean keypoint count of the real images is about
//! 130) for the fast matcher with its default first pass (split bf16 on AMX
//! tiles where the CPU has them, else int16),
//! `match/surf32_500x500_naive` for the exact reference, for the ratio;
//! `…_f32`, `…_int8` and `…_int16` with the other first passes, and `…_prepared` of
//! each for [`match_prepared`] on sets packed (and quantised) once outside
//! the loop (as when one image is matched against many, as the pipeline
//! does).
//!
//! The rows are uniform random directions, half of `b` noisy copies of rows
//! of `a`: nearest neighbours are far better separated than between SURF
//! descriptors of real images, which flatters the int8 pass (see
//! `FirstPass::Int8`). `match/surf32_rendered_213x226` (and its variants)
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

/// The first passes with the suffixes of their benchmark ids: none for the
/// default one.
fn passes() -> Vec<(&'static str, FirstPass)> {
    let default = FirstPass::default();
    let others = [
        ("_f32", FirstPass::F32),
        ("_int8", FirstPass::Int8),
        ("_int16", FirstPass::Int16),
        ("_bf16", FirstPass::Bf16),
    ];
    std::iter::once(("", default))
        .chain(others.into_iter().filter(|&(_, p)| p != default))
        .collect()
}

/// `match/{name}{suffix}` and `match/{name}{suffix}_prepared` for every
/// first pass.
fn bench_passes(
    group: &mut criterion::BenchmarkGroup<criterion::measurement::WallTime>,
    name: &str,
    (sa, sb): (&DescriptorSet, &DescriptorSet),
) {
    for (suffix, first_pass) in passes() {
        let config = MatchConfig {
            first_pass,
            ..MatchConfig::default()
        };
        group.bench_function(format!("{name}{suffix}"), |bench| {
            bench.iter(|| match_descriptors(sa, sb, &config).expect("valid"))
        });
        let (pa, pb) = (
            PreparedDescriptors::new(sa, first_pass),
            PreparedDescriptors::new(sb, first_pass),
        );
        group.bench_function(format!("{name}{suffix}_prepared"), |bench| {
            bench.iter(|| match_prepared(&pa, &pb, &config).expect("valid"))
        });
    }
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("match");
    for rows in [500, 150] {
        let (a, b) = descriptors(rows, 32);
        let sa = DescriptorSet::new(&a, 32, None).expect("valid set");
        let sb = DescriptorSet::new(&b, 32, None).expect("valid set");
        bench_passes(&mut group, &format!("surf32_{rows}x{rows}"), (&sa, &sb));
    }
    let (a, b) = (
        floats(include_bytes!("fixtures/almere4_000.f32")),
        floats(include_bytes!("fixtures/almere4_001.f32")),
    );
    let sa = DescriptorSet::new(&a, 32, None).expect("valid set");
    let sb = DescriptorSet::new(&b, 32, None).expect("valid set");
    assert_eq!((sa.rows(), sb.rows()), (213, 226));
    bench_passes(&mut group, "surf32_rendered_213x226", (&sa, &sb));
    let (a, b) = descriptors(500, 32);
    let sa = DescriptorSet::new(&a, 32, None).expect("valid set");
    let sb = DescriptorSet::new(&b, 32, None).expect("valid set");
    let config = MatchConfig::default();
    group.bench_function("surf32_500x500_naive", |bench| {
        bench.iter(|| match_descriptors_naive(&sa, &sb, &config).expect("valid"))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
