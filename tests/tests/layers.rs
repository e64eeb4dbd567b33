//! The layering rule, checked from Cargo's own view of the workspace: no
//! core crate lists an I/O crate (zenoh, tokio, wgpu, openh264, rapier,
//! parry) in its manifest, none reaches one through its dependencies, and
//! the lab pulls in no network, rendering or video crate. And the house
//! rule on size: no source file outside tests is over 1000 lines (functions
//! over 80 lines of code are clippy's `too_many_lines`). And every binary
//! is built by `cargo test --workspace`, for the tests that spawn it. See
//! `ARCHITECTURE.md`.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use std::collections::BTreeSet;
use std::path::PathBuf;
use std::process::Command;

/// The sans-IO cores: they run unchanged on a real vehicle, in the lab and
/// in tests.
const CORES: &[&str] = &[
    "vehicle-control",
    "station-core",
    "predictor",
    "congestion",
    "netem-core",
];
/// Crates that do I/O: networking, async runtimes, the GPU, the video
/// codec, the physics engine and its geometry.
const IO_CRATES: &[&str] = &["zenoh", "tokio", "wgpu", "openh264", "rapier3d", "parry3d"];
/// What the lab must not compile: it runs the cores on the simulated car
/// (rapier and parry are its world), but no network, GPU or video, and of
/// netem only its impairment core (not the relay's HTTP control, its
/// scheduling or its statistics).
const NOT_IN_THE_LAB: &[&str] = &[
    "zenoh",
    "tokio",
    "wgpu",
    "openh264",
    "tiny_http",
    "realtime",
    "hdrhistogram",
];

fn workspace_manifest() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../Cargo.toml"))
}

fn cargo(args: &[&str]) -> String {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let output = Command::new(cargo)
        .args(args)
        .arg("--manifest-path")
        .arg(workspace_manifest())
        .output()
        .expect("cargo runs");
    assert!(
        output.status.success(),
        "cargo {args:?}: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    String::from_utf8(output.stdout).expect("cargo prints UTF-8")
}

/// The workspace's packages, as `cargo metadata` describes them.
fn workspace_packages() -> Vec<serde_json::Value> {
    let metadata: serde_json::Value = serde_json::from_str(&cargo(&[
        "metadata",
        "--no-deps",
        "--format-version",
        "1",
        "--frozen",
    ]))
    .unwrap();
    metadata["packages"].as_array().unwrap().clone()
}

/// Whether `name` is one of `crates` or one of their parts (`zenoh-ext`, `wgpu-core`, …).
fn is_one_of(name: &str, crates: &[&str]) -> bool {
    crates.iter().any(|c| {
        name == *c || name.starts_with(&format!("{c}-")) || name.starts_with(&format!("{c}_"))
    })
}

/// The packages `package` builds with (normal and build dependencies,
/// transitively), with the features a build of `package` alone enables.
fn dependency_closure(package: &str) -> BTreeSet<String> {
    cargo(&[
        "tree",
        "--frozen",
        "-p",
        package,
        "-e",
        "normal,build",
        "--prefix",
        "none",
        "--format",
        "{p}",
    ])
    .lines()
    .filter_map(|line| line.split_whitespace().next())
    .map(str::to_owned)
    .collect()
}

#[test]
fn no_core_manifest_lists_an_io_crate() {
    let packages = workspace_packages();
    for core in CORES {
        let package = packages
            .iter()
            .find(|p| p["name"] == *core)
            .unwrap_or_else(|| panic!("the core crate {core} is a workspace member"));
        let listed: Vec<&str> = package["dependencies"]
            .as_array()
            .unwrap()
            .iter()
            // Normal (null) and build dependencies; tests may use anything.
            .filter(|d| d["kind"] != "dev")
            .map(|d| d["name"].as_str().unwrap())
            .filter(|name| is_one_of(name, IO_CRATES))
            .collect();
        assert!(
            listed.is_empty(),
            "the core crate {core} lists I/O crates {listed:?}; move that code to a binary or a world crate"
        );
    }
}

#[test]
fn no_core_reaches_an_io_crate_through_its_dependencies() {
    for core in CORES {
        let io: Vec<String> = dependency_closure(core)
            .into_iter()
            .filter(|name| is_one_of(name, IO_CRATES))
            .collect();
        assert!(io.is_empty(), "{core} pulls in {io:?}");
    }
}

#[test]
fn the_lab_compiles_no_network_gpu_or_video_crate() {
    let closure = dependency_closure("ptgc-lab");
    assert!(
        closure.contains("vehicle-control")
            && closure.contains("station-core")
            && closure.contains("netem-core")
    );
    let io: Vec<&String> = closure
        .iter()
        .filter(|name| is_one_of(name, NOT_IN_THE_LAB))
        .collect();
    assert!(io.is_empty(), "ptgc-lab pulls in {io:?}");
}

/// The `.rs` files under `dir`, recursively, but not test modules (`tests.rs`,
/// or anything under a `tests` folder).
fn sources(dir: &std::path::Path, found: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if path.is_dir() {
            if name != "tests" {
                sources(&path, found);
            }
        } else if name.ends_with(".rs") && name != "tests.rs" {
            found.push(path);
        }
    }
}

#[test]
fn no_source_file_outside_tests_is_over_1000_lines() {
    let mut files = Vec::new();
    for package in &workspace_packages() {
        let manifest = PathBuf::from(package["manifest_path"].as_str().unwrap());
        let src = manifest.parent().unwrap().join("src");
        if src.is_dir() {
            sources(&src, &mut files);
        }
    }
    assert!(files.len() > 50, "found only {} source files", files.len());
    let long: Vec<(usize, &PathBuf)> = files
        .iter()
        .map(|f| (std::fs::read_to_string(f).unwrap().lines().count(), f))
        .filter(|(lines, _)| *lines > 1000)
        .collect();
    assert!(
        long.is_empty(),
        "files over 1000 lines, to split by what they do: {long:?}"
    );
}

/// The end-to-end tests spawn the workspace's binaries, and `cargo test
/// --workspace` builds a package's binaries only for that package's own
/// integration tests: a package with a binary and no `tests/` leaves the
/// binary unbuilt on a clean clone.
#[test]
fn every_package_with_a_binary_has_an_integration_test() {
    let kinds = |package: &serde_json::Value, kind: &str| {
        package["targets"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|t| t["kind"].as_array().unwrap().iter().any(|k| k == kind))
            .count()
    };
    let untested: Vec<_> = workspace_packages()
        .iter()
        .filter(|p| kinds(p, "bin") > 0 && kinds(p, "test") == 0)
        .map(|p| p["name"].as_str().unwrap().to_owned())
        .collect();
    assert!(
        untested.is_empty(),
        "binaries that `cargo test --workspace` would not build: {untested:?}"
    );
}
