//! The `netem` binary: bad input gives a clear error and a non-zero exit, never a panic.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: failed setup should panic"
)]

use std::process::Command;

fn netem(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_netem"))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

#[test]
fn bad_profile_file_names_field_and_allowed_values() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("bad.toml");
    std::fs::write(
        &f,
        "[[link]]\nproto = \"tcp\"\nlisten = \"127.0.0.1:0\"\nupstream = \"127.0.0.1:1\"\n[link.forward]\nloss = { kind = \"gilbert-elliott\", p = 0.1, r = 1.5 }\n",
    )
    .unwrap();
    let (code, _, err) = netem(&["--profile", f.to_str().unwrap()]);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("link[0].forward.loss.r") && err.contains("0 ≤ p ≤ 1"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");

    std::fs::write(&f, "[[link]]\nproto = \"tcp\"\nlisten = \"127.0.0.1:0\"\nupstream = \"127.0.0.1:1\"\nforward = { delay = { kind = \"wobbly\" } }\n").unwrap();
    let (code, _, err) = netem(&["--profile", f.to_str().unwrap()]);
    assert_eq!(code, 1);
    assert!(
        err.contains("wobbly")
            && err.contains("radio")
            && err.contains("trace")
            && err.contains("line 5"),
        "{err}"
    );

    let (code, _, err) = netem(&["--profile", "/nonexistent/x.toml"]);
    assert_eq!(code, 1);
    assert!(err.contains("/nonexistent/x.toml"), "{err}");
}

#[test]
fn bad_flags_are_rejected_with_the_allowed_values() {
    let (code, _, err) = netem(&[
        "--link",
        "tcp/127.0.0.1:0=127.0.0.1:1",
        "--preset",
        "rtt-450",
    ]);
    assert_eq!(code, 1);
    assert!(err.contains("preset") && err.contains("rtt-400"), "{err}");
    let (code, _, err) = netem(&[
        "--link",
        "tcp/127.0.0.1:0=127.0.0.1:1",
        "--control",
        "10.0.0.1:9",
    ]);
    assert_eq!(code, 1);
    assert!(err.contains("loopback"), "{err}");
    let (code, _, err) = netem(&["--link", "tcp/127.0.0.1:0=127.0.0.1:1", "--loss-pct", "150"]);
    assert_eq!(code, 1);
    assert!(err.contains("loss.p") && err.contains("0 ≤ p ≤ 1"), "{err}");
    let (code, _, err) = netem(&["--distribution", "cauchy"]);
    assert_eq!(code, 2);
    assert!(
        err.contains("uniform") && err.contains("pareto-normal"),
        "{err}"
    );
}

#[test]
fn help_documents_control_interface_and_preset_semantics() {
    let (code, out, _) = netem(&["--help"]);
    assert_eq!(code, 0);
    assert!(
        out.contains("HTTP") && out.contains("loopback") && out.contains("/stats"),
        "{out}"
    );
    assert!(
        out.contains("ONE-WAY") && out.contains("ROUND TRIP") && out.contains("90-275"),
        "{out}"
    );
    let (code, out, err) = netem(&[
        "--link",
        "z@udp/127.0.0.1:0=127.0.0.1:1",
        "--preset",
        "rtt-600",
        "--check",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("300ms") && out.contains("Udp"), "{out}");
}

/// netem as a process that may not use real-time scheduling (no `CAP_SYS_NICE`,
/// dropped with util-linux's `setpriv`, and `RLIMIT_RTPRIO` 0), ended by `timeout`
/// after `seconds`. None when the test cannot drop them (not root, no `setpriv`).
fn netem_without_realtime(args: &str, seconds: u32) -> Option<String> {
    let script = format!(
        "ulimit -r 0 && exec timeout {seconds} \
         setpriv --bounding-set=-sys_nice --inh-caps=-sys_nice -- \"$0\" {args}"
    );
    let out = Command::new("bash")
        .args(["-c", &script, env!("CARGO_BIN_EXE_netem")])
        .env("RUST_LOG", "warn")
        .env("RUST_BACKTRACE", "0")
        .output()
        .ok()?;
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    (!err.contains("setpriv")).then_some(err)
}

#[test]
fn without_real_time_permission_realtime_refuses_and_auto_warns() {
    let link = "--link tcp/127.0.0.1:0=127.0.0.1:1";
    let Some(err) = netem_without_realtime(&format!("{link} --priority realtime"), 5) else {
        println!("SKIPPED: cannot drop CAP_SYS_NICE here (needs root and setpriv)");
        return;
    };
    assert!(
        err.contains("SCHED_FIFO is not permitted")
            && err.contains("Operation not permitted")
            && err.contains("--priority auto or normal"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    // `auto` (the default) starts anyway, time-shared, and says why.
    let err = netem_without_realtime(link, 1).unwrap();
    assert!(
        err.contains("not permitted") && err.contains("running time-shared"),
        "{err}"
    );
}

#[test]
fn shipped_cellular_traces_regenerate_byte_for_byte() {
    // The commands in netem/traces/README.md.
    for (seed, name) in [("1", "cellular-example.up"), ("2", "cellular-example.down")] {
        let (code, out, err) = netem(&["trace-gen", "--seed", seed, "--seconds", "180"]);
        assert_eq!(code, 0, "{err}");
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("traces")
            .join(name);
        let shipped = std::fs::read_to_string(&path).unwrap();
        assert!(
            out == shipped,
            "{name} differs from `netem trace-gen --seed {seed}`"
        );
    }
    let (code, _, err) = netem(&["trace-gen", "--min-kbit", "6000"]);
    assert_eq!(code, 1);
    assert!(
        err.contains("--min-kbit") && err.contains("allowed"),
        "{err}"
    );
    let (code, _, err) = netem(&["trace-gen", "--out", "/nonexistent/x.up"]);
    assert_eq!(code, 1);
    assert!(err.contains("/nonexistent/x.up"), "{err}");
}
