//! The build script of the crates with kernels for particular instruction
//! sets (`correspondences`, `lut`, `fabmap`): it sets `cpu_has = "<name>"`
//! for every extension those kernels choose among that the CPU building
//! (and so testing) the crate has. A kernel's test is then
//! `#[cfg_attr(not(cpu_has = "…"), ignore = "…")]`: ignored, with the
//! reason, where the hardware is missing, and run, asserting the hardware
//! is there, where it is not; so no kernel test passes without running.
//!
//! The script runs again when `VIEW_SIMILARITY_CPU` changes: `.ci/run` sets
//! it to the CPU's flags, so a build folder reused on another machine is
//! rebuilt for it. Without it, a build folder moved to another CPU keeps the
//! first CPU's answer, and the tests' own checks then fail, naming the
//! extension.

/// The extensions the kernels choose among, as `cpu_has` spells them.
const NAMES: [&str; 12] = [
    "avx2",
    "fma",
    "avx512f",
    "avx512bw",
    "avx512dq",
    "avx512vl",
    "avx512vnni",
    "avx512vbmi",
    "avx512bf16",
    "avxvnni",
    "amx_int8",
    "amx_bf16",
];

fn main() {
    println!("cargo::rerun-if-changed=../../build/cpu_features.rs");
    println!("cargo::rerun-if-env-changed=VIEW_SIMILARITY_CPU");
    let values: Vec<String> = NAMES.iter().map(|n| format!("\"{n}\"")).collect();
    println!(
        "cargo::rustc-check-cfg=cfg(cpu_has, values({}))",
        values.join(", ")
    );
    // Only a native build can ask the CPU it will run on.
    if std::env::var("TARGET").ok() != std::env::var("HOST").ok() {
        return;
    }
    for name in detected() {
        println!("cargo::rustc-cfg=cpu_has=\"{name}\"");
    }
}

/// The extensions of [`NAMES`] this CPU has (and the OS enables).
fn detected() -> Vec<&'static str> {
    #[allow(unused_mut)]
    let mut found = Vec::new();
    #[cfg(target_arch = "x86_64")]
    {
        macro_rules! detect {
            ($($name:literal => $feature:tt),* $(,)?) => {
                $(if std::arch::is_x86_feature_detected!($feature) {
                    found.push($name);
                })*
            };
        }
        detect!(
            "avx2" => "avx2",
            "fma" => "fma",
            "avx512f" => "avx512f",
            "avx512bw" => "avx512bw",
            "avx512dq" => "avx512dq",
            "avx512vl" => "avx512vl",
            "avx512vnni" => "avx512vnni",
            "avx512vbmi" => "avx512vbmi",
            "avx512bf16" => "avx512bf16",
            "avxvnni" => "avxvnni",
        );
        // AMX's detection is not stable in `std`: Linux lists the flags it
        // enables.
        let flags = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        let flags: Vec<&str> = flags
            .lines()
            .find_map(|line| line.strip_prefix("flags"))
            .map(|rest| {
                rest.trim_start_matches([' ', '\t', ':'])
                    .split(' ')
                    .collect()
            })
            .unwrap_or_default();
        for (name, flag) in [("amx_int8", "amx_int8"), ("amx_bf16", "amx_bf16")] {
            if flags.contains(&flag) && flags.contains(&"amx_tile") {
                found.push(name);
            }
        }
    }
    found
}
