//! Station, relay and vehicle on three hosts: network namespaces with their
//! own addresses, joined by veth links (station ↔ relay ↔ vehicle), the real
//! binaries with explicit endpoints, a lap through the relay. Needs root
//! (CI runs as root); the namespaces are deleted afterwards.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use std::process::{Child, Command, Stdio};

use ptgc_tests::binary;

fn ip(args: &[&str]) {
    let status = Command::new("ip").args(args).status().unwrap();
    assert!(status.success(), "ip {}", args.join(" "));
}

/// Three namespaces and two links, deleted on drop.
struct Hosts {
    names: [String; 3],
}

impl Hosts {
    fn create() -> Self {
        let id = std::process::id() % 100_000;
        let names = [
            format!("ptgc-st-{id}"),
            format!("ptgc-rl-{id}"),
            format!("ptgc-vh-{id}"),
        ];
        let hosts = Self { names };
        let [st, rl, vh] = &hosts.names;
        for ns in &hosts.names {
            ip(&["netns", "add", ns]);
            ip(&["-n", ns, "link", "set", "lo", "up"]);
        }
        // station 10.77.1.1 — 10.77.1.2 relay 10.77.2.1 — 10.77.2.2 vehicle
        let links = [
            (
                st,
                "10.77.1.1/24",
                rl,
                "10.77.1.2/24",
                format!("pst{id}"),
                format!("prs{id}"),
            ),
            (
                rl,
                "10.77.2.1/24",
                vh,
                "10.77.2.2/24",
                format!("prv{id}"),
                format!("pvh{id}"),
            ),
        ];
        for (a, a_addr, b, b_addr, a_if, b_if) in &links {
            ip(&[
                "link", "add", a_if, "netns", a, "type", "veth", "peer", "name", b_if, "netns", b,
            ]);
            ip(&["-n", a, "addr", "add", a_addr, "dev", a_if]);
            ip(&["-n", b, "addr", "add", b_addr, "dev", b_if]);
            ip(&["-n", a, "link", "set", a_if, "up"]);
            ip(&["-n", b, "link", "set", b_if, "up"]);
        }
        hosts
    }

    fn spawn(&self, host: usize, program: &std::path::Path, args: &[&str]) -> Child {
        Command::new("ip")
            .args(["netns", "exec", &self.names[host]])
            .arg(program)
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for ns in &self.names {
            let _ = Command::new("ip").args(["netns", "delete", ns]).status();
        }
    }
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
}

#[test]
fn a_lap_with_station_relay_and_vehicle_on_three_hosts() {
    if !is_root() {
        eprintln!("SKIPPED: network namespaces need root (CI runs this as root)");
        return;
    }
    let road = concat!(env!("CARGO_MANIFEST_DIR"), "/roads/small-loop.toml");
    let hosts = Hosts::create();
    let mut vehicle = hosts.spawn(
        2,
        &binary("vehicle-agent"),
        &[
            "run",
            "--road",
            road,
            "--listen",
            "tcp/10.77.2.2:7447",
            "--seconds",
            "150",
        ],
    );
    let mut relay = hosts.spawn(
        1,
        &binary("netem"),
        &[
            "--link",
            "radio@tcp/10.77.1.2:7448=10.77.2.2:7447",
            "--preset",
            "rtt-400",
        ],
    );
    let station = hosts
        .spawn(
            0,
            &binary("operator-station"),
            &[
                "--headless",
                "--quiet",
                "--road",
                road,
                "--connect",
                "tcp/10.77.1.2:7448",
                "--laps",
                "1",
                "--time-limit",
                "120",
            ],
        )
        .wait_with_output()
        .unwrap();
    let _ = relay.kill();
    let _ = vehicle.kill();
    let _ = relay.wait();
    let _ = vehicle.wait();
    let stdout = String::from_utf8_lossy(&station.stdout);
    println!("{stdout}");
    assert!(
        station.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&station.stderr)
    );
    assert!(stdout.contains("1 of 1 laps"), "{stdout}");
    // rtt-400: the vehicle measures about 400 ms.
    let p50: f64 = stdout
        .split("p50 ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse().ok())
        .unwrap();
    assert!((400.0..460.0).contains(&p50), "p50 {p50} ms");
}
