//! Golden byte vectors: the exact bytes of one sample of every message.
//!
//! A change to the schema or the codec that changes what goes on the wire
//! fails here. After a deliberate, versioned change, rewrite the vectors with
//! `PTGC_BLESS_GOLDEN=1 cargo test -p protocol --test golden` and review the diff.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

mod common;

use std::fmt::Debug;
use std::path::PathBuf;

use protocol::Message;

fn check<M: Message + PartialEq + Debug>(name: &str, sample: &M) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/golden")
        .join(format!("{name}.hex"));
    let bytes = sample.encode().unwrap();
    if std::env::var_os("PTGC_BLESS_GOLDEN").is_some() {
        std::fs::write(&path, format!("{}\n", hex::encode(&bytes))).unwrap();
    }
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let golden = hex::decode(text.trim()).unwrap();
    assert_eq!(
        hex::encode(&bytes),
        hex::encode(&golden),
        "{name}: encoding changed"
    );
    assert_eq!(
        &M::decode(&golden).unwrap(),
        sample,
        "{name}: decoding changed"
    );
}

#[test]
fn command() {
    check("command", &common::command());
    check("command_first", &common::first_command());
    check("command_reverse", &common::reversing_command());
}

#[test]
fn granted_claim() {
    check("granted_claim", &common::granted_claim());
}

#[test]
fn vehicle_state() {
    check("vehicle_state", &common::vehicle_state());
}

#[test]
fn video_frame() {
    check("video_frame", &common::video_frame(16));
    check("video_frame_part", &common::video_frame_part());
}

#[test]
fn video_report() {
    check("video_report", &common::video_report());
}

#[test]
fn guidance() {
    check("guidance", &common::guidance());
}

#[test]
fn control_request() {
    for (i, request) in common::control_requests().iter().enumerate() {
        check(&format!("control_request_{i}"), request);
    }
}

#[test]
fn control_reply() {
    check("control_reply", &common::control_reply());
    check("refused_claim", &common::refused_claim());
}

#[test]
fn fleet() {
    check("vehicle_state_fleet", &common::vehicle_state_fleet());
    check("announce", &common::announce());
}

#[test]
fn safeguards() {
    check(
        "vehicle_state_safeguards",
        &common::vehicle_state_safeguards(),
    );
}

#[test]
fn heartbeat() {
    check("heartbeat", &common::heartbeat());
}
