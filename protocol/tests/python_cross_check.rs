//! A program in another language, given only `proto/ptgc.proto`, reads what
//! this crate writes and writes what this crate reads: Python with Google's
//! protobuf runtime and protoc (from grpcio-tools, installed into `.venv` by
//! `scripts/setup.sh`; set `PTGC_PYTHON` to use another interpreter).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

mod common;

use std::path::{Path, PathBuf};
use std::process::Command as Process;

use protocol::{Command, LeaseToken, Message, VERSION_MAJOR, VERSION_MINOR};
use serde_json::{Value, json};

fn manifest_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn python() -> PathBuf {
    if let Some(python) = std::env::var_os("PTGC_PYTHON") {
        return python.into();
    }
    let venv = manifest_dir().join("../.venv/bin/python");
    assert!(
        venv.exists(),
        "no Python environment at {}: run scripts/setup.sh, or set PTGC_PYTHON to a Python \
         with grpcio-tools",
        venv.display()
    );
    venv
}

fn cross_check(args: &[&Path]) -> String {
    let output = Process::new(python())
        .arg(manifest_dir().join("tests/python/cross_check.py"))
        .arg(manifest_dir().join("proto"))
        .args(args)
        .output()
        .expect("run Python");
    assert!(
        output.status.success(),
        "cross_check.py failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    String::from_utf8(output.stdout).unwrap()
}

fn fields(command: &Command) -> Value {
    json!({
        "station_id": command.station_id.as_str(),
        "seq": command.seq,
        "station_stamp_ns": command.station_stamp.as_nanos(),
        "steering": command.steering,
        "throttle": command.throttle,
        "brake": command.brake,
        "echo": command.echo.map(|echo| json!({
            "vehicle_stamp_ns": echo.vehicle_stamp.as_nanos(),
            "held_ns": echo.held.as_nanos() as u64,
        })),
        "e_stop": command.e_stop,
        "deadman": command.deadman,
        "lease_token": command.lease.map_or(0, LeaseToken::get),
        "reverse": command.reverse,
    })
}

#[test]
fn python_decodes_our_commands_from_the_schema_alone() {
    let dir = tempfile::tempdir().unwrap();
    for command in [
        common::command(),
        common::first_command(),
        common::reversing_command(),
    ] {
        let path = dir.path().join("command.bin");
        std::fs::write(&path, command.encode().unwrap()).unwrap();
        let decoded: Value =
            serde_json::from_str(&cross_check(&[Path::new("decode"), &path])).unwrap();
        assert_eq!(decoded["version"], json!([VERSION_MAJOR, VERSION_MINOR]));
        assert_eq!(decoded["command"], fields(&command));
    }
}

#[test]
fn we_decode_commands_python_encodes_from_the_schema_alone() {
    let dir = tempfile::tempdir().unwrap();
    let command = common::reversing_command();
    let input = dir.path().join("command.json");
    let output = dir.path().join("command.bin");
    std::fs::write(&input, fields(&command).to_string()).unwrap();
    cross_check(&[Path::new("encode"), &input, &output]);
    let bytes = std::fs::read(&output).unwrap();
    assert_eq!(Command::decode(&bytes).unwrap(), command);
}
