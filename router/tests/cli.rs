//! The `ptgc-router` binary: it carries samples between two clients and
//! stops cleanly on SIGTERM; bad flags and files give a clear error and a
//! non-zero exit, never a panic.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: failed setup should panic"
)]

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use ptgc_tests::fleet::client_of;
use ptgc_tests::{free_port, sigterm, wait_for_listener};
use zenoh::Wait as _;

fn router(args: &[&str]) -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_ptgc-router"));
    command.args(args).env("RUST_LOG", "warn");
    command
}

/// The router process, killed if a test fails before it has stopped.
struct Running(Child);

impl Drop for Running {
    fn drop(&mut self) {
        if self.0.try_wait().is_ok_and(|status| status.is_none()) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

impl Running {
    /// Its exit code, once it has exited within `within`.
    fn exit_within(&mut self, within: Duration) -> Option<i32> {
        let deadline = Instant::now() + within;
        while Instant::now() < deadline {
            if let Some(status) = self.0.try_wait().unwrap() {
                return status.code();
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        None
    }
}

#[test]
fn routes_a_sample_between_two_clients_and_stops_on_sigterm() {
    let port = free_port();
    let mut child = Running(
        router(&["--listen", &format!("tcp/127.0.0.1:{port}")])
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    wait_for_listener(port);
    let client = || {
        zenoh::open(client_of(port).config().unwrap())
            .wait()
            .unwrap()
    };
    let (receiver, sender) = (client(), client());
    let subscriber = receiver.declare_subscriber("router-test/x").wait().unwrap();
    // The subscription reaches the sender through the router: put until
    // a sample arrives.
    let deadline = Instant::now() + Duration::from_secs(20);
    let sample = loop {
        sender.put("router-test/x", "hello").wait().unwrap();
        if let Ok(Some(sample)) = subscriber.recv_timeout(Duration::from_millis(200)) {
            break sample;
        }
        assert!(Instant::now() < deadline, "no sample through the router");
    };
    assert_eq!(sample.payload().to_bytes().as_ref(), b"hello");
    sender.close().wait().unwrap();
    receiver.close().wait().unwrap();

    assert!(sigterm(&child.0));
    assert_eq!(
        child.exit_within(Duration::from_secs(15)),
        Some(0),
        "the router did not stop cleanly on SIGTERM"
    );
}

/// `ptgc-router args`' error output, once it has exited with 1 without
/// panicking.
fn refused(args: &[&str]) -> String {
    let out = router(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    err
}

#[test]
fn bad_flags_and_files_are_named() {
    let err = refused(&["--client", "--connect", "tcp/127.0.0.1:1"]);
    assert!(
        err.contains("--client") && err.contains("--connect"),
        "{err}"
    );
    let err = refused(&["--zenoh-config", "/nonexistent/centre.json5"]);
    assert!(err.contains("/nonexistent/centre.json5"), "{err}");
    let err = refused(&["--listen", "carrier-pigeon/here"]);
    assert!(err.contains("carrier-pigeon"), "{err}");
}
