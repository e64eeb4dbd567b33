//! A station survives a restart of the vehicle's software: `vehicle-agent`
//! killed with SIGKILL mid-lap and started again. The station sees the new
//! boot id, starts a new session (its clock compared only with itself, the
//! lap in progress dropped, not stitched to what follows), claims control
//! again and drives within 2 s of the new vehicle's first state.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use operator_station::session::{self, SessionOptions};
use protocol::session::Endpoints;
use ptgc_tests::{binary, free_port, small_loop, station_options};

/// The vehicle binary on the small loop, without the camera.
fn vehicle(port: u16) -> Child {
    Command::new(binary("vehicle-agent"))
        .args(["run", "--no-camera", "--seconds", "90", "--listen"])
        .arg(format!("tcp/127.0.0.1:{port}"))
        .arg("--road")
        .arg(small_loop())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

#[test]
fn a_station_drives_a_restarted_vehicle_again_within_two_seconds_and_stitches_no_lap() {
    let port = free_port();
    let mut first = vehicle(port);
    let options = SessionOptions {
        time_limit: Duration::from_secs(80),
        ..station_options(
            "car1",
            Endpoints {
                connect: vec![format!("tcp/127.0.0.1:{port}")],
                ..Endpoints::default()
            },
        )
    };
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let started = Instant::now();
    let station = std::thread::spawn(move || session::run(&options, &flag).unwrap());

    // Mid-lap (a lap of the small loop takes about half a minute).
    std::thread::sleep(Duration::from_secs(10));
    first.kill().unwrap();
    first.wait().unwrap();
    let killed_at = started.elapsed();
    std::thread::sleep(Duration::from_millis(500));
    let mut second = vehicle(port);

    let summary = station.join().unwrap();
    let ended_at = started.elapsed();
    second.kill().unwrap();
    second.wait().unwrap();
    eprintln!(
        "restarts {}, laps cut {}, link losses {}, resumed after {:?} ms, laps {:?}, session {:.1} s, killed at {:.1} s",
        summary.restarts,
        summary.laps_cut,
        summary.link_losses,
        summary.resumed_after_restart_ms,
        summary.laps.iter().map(|l| l.tct).collect::<Vec<_>>(),
        summary.seconds,
        killed_at.as_secs_f64()
    );
    assert_eq!(summary.restarts, 1, "the new boot id was seen");
    assert_eq!(summary.laps_cut, 1, "the lap in progress was dropped");
    assert!(summary.link_losses >= 1, "the lost link was noticed");
    let resumed = summary.resumed_after_restart_ms.first().copied();
    assert!(
        resumed.is_some_and(|ms| ms <= 2_000.0),
        "drove again after {resumed:?} ms"
    );
    // The one lap driven lies wholly after the restart.
    assert_eq!(summary.laps.len(), 1, "{:?}", summary.unfinished);
    let after_restart = (ended_at - killed_at).as_secs_f64();
    assert!(
        summary.laps[0].tct < after_restart,
        "lap of {:.1} s in the {after_restart:.1} s after the restart",
        summary.laps[0].tct
    );
}
