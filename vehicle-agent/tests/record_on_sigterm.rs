//! `vehicle-agent run --record` leaves a complete MCAP file (summary and
//! footer written) when it is stopped by SIGTERM or Ctrl-C, as a user stops it.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use std::net::TcpListener;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

#[test]
fn a_recording_is_complete_after_sigterm_and_sigint() {
    let dir = tempfile::tempdir().unwrap();
    for signal in ["TERM", "INT"] {
        let path = dir.path().join(format!("{signal}.mcap"));
        let agent = Command::new(env!("CARGO_BIN_EXE_vehicle-agent"))
            .args(["run", "--listen"])
            .arg(format!("tcp/127.0.0.1:{}", free_port()))
            .arg("--record")
            .arg(&path)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        // Wait until it publishes (the file exists and grows), then stop it.
        let start = Instant::now();
        while std::fs::metadata(&path).map_or(0, |m| m.len()) < 64 * 1024 {
            assert!(start.elapsed() < Duration::from_secs(60), "no recording");
            std::thread::sleep(Duration::from_millis(100));
        }
        let status = Command::new("kill")
            .arg(format!("-{signal}"))
            .arg(agent.id().to_string())
            .status()
            .unwrap();
        assert!(status.success());
        let output = agent.wait_with_output().unwrap();
        assert!(output.status.success(), "{signal}: {:?}", output.status);
        let stdout = String::from_utf8_lossy(&output.stdout);
        assert!(stdout.contains("recorded"), "{stdout}");

        let bytes = std::fs::read(&path).unwrap();
        let summary = mcap::Summary::read(&bytes)
            .unwrap()
            .expect("summary and footer written");
        let stats = summary.stats.unwrap();
        let topics: Vec<&str> = summary
            .channels
            .values()
            .map(|c| c.topic.as_str())
            .collect();
        assert!(topics.contains(&"teleop/car1/state"), "{topics:?}");
        assert!(topics.contains(&"/lidar"), "{topics:?}");
        let streamed = mcap::MessageStream::new(&bytes).unwrap().count() as u64;
        assert_eq!(stats.message_count, streamed);
        println!("SIG{signal}: {} messages, {} bytes", streamed, bytes.len());
    }
}
