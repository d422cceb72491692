//! Writes a few rendered panoramas, the floor plans and two unrelated control
//! images of a preset to a folder,
//! for looking at the data: `cargo run --release -p homesim --example preview -- OUT [tiny|quick|chapter]`.

use homesim::{HomesimConfig, Scenario, draw_floor_plan};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = std::path::PathBuf::from(
        args.next()
            .ok_or("usage: preview OUT [tiny|quick|chapter]")?,
    );
    let config = match args.next().as_deref() {
        Some("tiny") => HomesimConfig::tiny(),
        Some("chapter") => HomesimConfig::default(),
        _ => HomesimConfig::quick(),
    };
    std::fs::create_dir_all(&out)?;
    let t0 = std::time::Instant::now();
    let scenario = Scenario::generate(&config)?;
    println!("generated in {:.2} s", t0.elapsed().as_secs_f64());
    for (h, home) in scenario.homes().iter().enumerate() {
        let runs: Vec<(&str, Vec<dataset::WorldPose>)> = scenario
            .runs()
            .iter()
            .filter(|r| r.home_index == h)
            .map(|r| {
                (
                    r.name.as_str(),
                    r.images.iter().map(|s| s.true_pose).collect(),
                )
            })
            .collect();
        let refs: Vec<(&str, &[dataset::WorldPose])> =
            runs.iter().map(|(n, p)| (*n, p.as_slice())).collect();
        draw_floor_plan(home, &refs).save(out.join(format!("plan_{}.png", home.name)))?;
        let rooms: Vec<&str> = home.rooms.iter().map(|r| r.name.as_str()).collect();
        println!(
            "{}: {:.1} × {:.1} m, rooms {:?}, {} pieces of furniture",
            home.name,
            home.footprint.width_m(),
            home.footprint.depth_m(),
            rooms,
            home.furniture.len()
        );
    }
    for (r, run) in scenario.runs().iter().enumerate() {
        // The middle image of the first visit to every room.
        let mut picks = Vec::new();
        let mut seen = std::collections::BTreeSet::new();
        for (k, shot) in run.images.iter().enumerate() {
            if seen.insert(shot.room.clone()) {
                let end = run.images[k..]
                    .iter()
                    .position(|s| s.room != shot.room)
                    .unwrap_or(run.images.len() - k);
                picks.push(k + end / 2);
            }
        }
        for k in picks {
            let t = std::time::Instant::now();
            let img = scenario.render(r, k);
            println!(
                "{} #{k} ({:?}) rendered in {:.1} ms",
                run.name,
                run.images[k].room,
                t.elapsed().as_secs_f64() * 1e3
            );
            let room = run.images[k]
                .room
                .clone()
                .unwrap_or_default()
                .replace(' ', "_");
            img.save(out.join(format!("{}_{k:05}_{room}.png", run.name)))?;
        }
    }
    // Time per image on this thread: wall clock and CPU time (the machine may be shared).
    let cpu_ns = || -> Option<f64> {
        let stat = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
        stat.split_whitespace().next()?.parse().ok()
    };
    let n = scenario.runs()[0].images.len().min(20);
    let (t, c0) = (std::time::Instant::now(), cpu_ns());
    for k in 0..n {
        std::hint::black_box(scenario.render(0, k));
    }
    let wall = t.elapsed().as_secs_f64() * 1e3 / n as f64;
    match (c0, cpu_ns()) {
        (Some(a), Some(b)) => println!(
            "{n} images: {wall:.1} ms wall, {:.1} ms CPU per image",
            (b - a) / 1e6 / n as f64
        ),
        _ => println!("{n} images: {wall:.1} ms wall per image"),
    }
    // Two of the images that cannot alias with any home (the report's
    // "unrelated" control).
    for k in 0..2 {
        homesim::unrelated_panorama(&config, k)?.save(out.join(format!("unrelated_{k}.png")))?;
    }
    Ok(())
}
