//! Benchmarks of extraction, one 1024×256 image, single thread, extracted as
//! a wrapping panorama with the default configuration (upright `surf32`,
//! threshold 0.0004, 4 octaves, initial step 1):
//!
//! * `surf/extract_1024x256`: a rendered panorama
//!   (`tests/fixtures/bench/almere4_000_1024x256.png`, 213 features);
//! * `surf/extract_1024x256_graf`: a photograph of a painted wall cropped to
//!   panorama size (`tests/fixtures/bench/graf1_1024x256.png`, about 1000
//!   features), where the descriptors dominate.
//!
//! The README next to the images says where they come from;
//! `scripts/bench_peers.py` times OpenCV's SIFT, ORB and AKAZE on the same
//! files.

use criterion::{Criterion, criterion_group, criterion_main};
use features::{SurfConfig, extract, to_gray};

fn bench(c: &mut Criterion) {
    let config = SurfConfig::default();
    for (id, file) in [
        ("surf/extract_1024x256", "almere4_000_1024x256.png"),
        ("surf/extract_1024x256_graf", "graf1_1024x256.png"),
    ] {
        let path = format!("{}/tests/fixtures/bench/{file}", env!("CARGO_MANIFEST_DIR"));
        let image = to_gray(&image::open(&path).expect("the benchmark image is in the repository"))
            .expect("an 8-bit grey PNG");
        let n = extract(&image, &config, true).expect("valid config").len();
        eprintln!("{id}: {n} features per image");
        c.bench_function(id, |b| {
            b.iter(|| extract(std::hint::black_box(&image), &config, true).expect("valid config"))
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
