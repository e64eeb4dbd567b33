//! Support shared by the end-to-end tests and benches: free ports, a relay
//! with a preset, the networked vehicle in a thread, a headless station's
//! options, the binaries and the Python of the independent tools.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test support: a panic is the failure report"
)]

use std::net::{SocketAddr, TcpListener};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use netem::{LinkConfig, Proto, RawProfile, Relay, RelayConfig};
use operator_station::session::{Driver, SessionOptions};
use protocol::session::Endpoints;
use protocol::{ControlMode, Id};
use station_core::cohort::Cohort;
use station_core::station::EchoSource;
use vehicle_agent::node::{self, NodeOptions, NodeSummary};

pub mod bandwidth;
pub mod fleet;

/// The short loop the end-to-end sessions drive (`tests/roads/small-loop.toml`).
pub fn small_loop() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/roads/small-loop.toml"
    ))
}

/// The networked vehicle (`vehicle_agent::node`) on the small loop, in PTGC,
/// without the camera, listening on `tcp/127.0.0.1:<port>`, in a thread.
#[derive(Debug)]
pub struct Vehicle {
    stop: Arc<AtomicBool>,
    thread: JoinHandle<NodeSummary>,
}

impl Vehicle {
    /// Starts vehicle `id`.
    pub fn start(id: &str, port: u16) -> Self {
        Self::with(Self::options(id, port))
    }

    /// The options of vehicle `id` listening on `tcp/127.0.0.1:<port>`.
    pub fn options(id: &str, port: u16) -> NodeOptions {
        NodeOptions {
            road: Some(small_loop()),
            start_lane: 0,
            vehicle_id: Id::new(id).unwrap(),
            endpoints: Endpoints {
                listen: vec![format!("tcp/127.0.0.1:{port}")],
                ..Endpoints::default()
            },
            mode: ControlMode::Ptgc,
            duration: Some(Duration::from_secs(170)),
            record: None,
            camera: false,
            priority: realtime::Priority::Auto,
            stations: vec!["station1".to_owned()],
            predictor: predictor::Choice::Ctra,
            weights: None,
            foxglove: None,
            model: "sim-sedan".to_owned(),
        }
    }

    /// Starts a vehicle with `options`.
    pub fn with(options: NodeOptions) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::spawn(move || node::run(&options, &flag).unwrap());
        Self { stop, thread }
    }

    /// Stops it and returns what it did.
    pub fn stop(self) -> NodeSummary {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.join().unwrap()
    }
}

/// The name of the relay's one link (see [`relay`]).
pub const LINK: &str = "link";

/// Waits until something listens on `tcp/127.0.0.1:<port>` (a vehicle
/// started in a thread), so a station does not start Zenoh's reconnection
/// back-off first.
pub fn wait_for_listener(port: u16) {
    let start = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "nothing listens on port {port}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Asks `child` to stop (SIGTERM): whether the signal was sent.
pub fn sigterm(child: &Child) -> bool {
    Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .is_ok_and(|s| s.success())
}

/// Process `pid`'s resident memory (`self`: this one's), KiB; 0 where
/// it cannot be read.
pub fn rss_kib(pid: &str) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
        })
        .unwrap_or(0)
}

/// A free TCP port on 127.0.0.1 (bound, then released).
pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A TCP relay from `listen` to `upstream` with netem's `preset` both ways
/// (seed 7); its address is `listen_addr(LINK)`.
pub fn relay(listen: SocketAddr, upstream: SocketAddr, preset: &str) -> Relay {
    relay_with(listen, upstream, &format!("preset = \"{preset}\""))
}

/// A TCP relay from `listen` to `upstream` with `profile` (TOML) both ways
/// (seed 7); its address is `listen_addr(LINK)`.
pub fn relay_with(listen: SocketAddr, upstream: SocketAddr, profile: &str) -> Relay {
    let profile = RawProfile::parse(profile)
        .unwrap()
        .validate("test")
        .unwrap();
    Relay::start(RelayConfig {
        links: vec![LinkConfig {
            name: LINK.into(),
            proto: Proto::Tcp,
            listen,
            upstream,
            forward: profile.clone(),
            reverse: profile,
            seed: 7,
        }],
        ..Default::default()
    })
    .unwrap()
}

/// The workspace binary `name`, next to the running test's `deps/`
/// directory (`cargo test --workspace` builds it: every package with a
/// binary has an integration test, which `layers.rs` checks).
pub fn binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().unwrap().parent().unwrap();
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} is not built: run `cargo build --workspace` (cargo test --workspace builds it)",
        path.display()
    );
    path
}

/// Station1 driving one lap of `vehicle` on the small loop in PTGC, as
/// participant P1, through `endpoints`; give up after 150 s.
pub fn station_options(vehicle: &str, endpoints: Endpoints) -> SessionOptions {
    SessionOptions {
        road: Some(small_loop()),
        lane: 0,
        vehicle_id: Id::new(vehicle).unwrap(),
        station_id: Id::new("station1").unwrap(),
        endpoints,
        driver: Driver::Simulated {
            participant: Cohort::default_cohort().participants[0].clone(),
            seed: 1,
            window: None,
        },
        mode: ControlMode::Ptgc,
        laps: Some(1),
        time_limit: Duration::from_secs(150),
        status: false,
        record: None,
        foxglove: None,
        priority: realtime::Priority::Auto,
        echo: EchoSource::State,
        run_start: None,
        handover: None,
    }
}

/// The Python of the project's virtual environment, with the independent
/// tools of `scripts/requirements-test.txt` (`PTGC_PYTHON` names another).
pub fn python() -> PathBuf {
    std::env::var_os("PTGC_PYTHON").map_or_else(
        || PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../.venv/bin/python")),
        PathBuf::from,
    )
}

/// The independent Foxglove WebSocket viewer
/// (`tests/python/foxglove_client.py`) of the live view at `addr`; the
/// caller adds its flags and where its output goes.
pub fn foxglove_client(addr: SocketAddr) -> Command {
    let mut command = Command::new(python());
    command
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/python/foxglove_client.py"
        ))
        .arg(format!("ws://{addr}"));
    command
}

/// Runs the attacker (`tests/python/attacker.py`: Zenoh's Python client
/// and the schema alone) with `args` (endpoint, vehicle, options); what it
/// reports.
pub fn attacker(args: &[&str]) -> serde_json::Value {
    let output = Command::new(python())
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/python/attacker.py"))
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/../protocol/proto"))
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("{}: {e}; run scripts/setup.sh", python().display()));
    assert!(
        output.status.success(),
        "attacker.py: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    serde_json::from_slice(&output.stdout).unwrap()
}

/// `config/secure/<name>` loaded as `--zenoh-config` loads it, its
/// certificates (`pki/…` there) taken from `pki`, and `listen` replacing its
/// listening endpoints where given.
pub fn secure_example(name: &str, pki: &Path, listen: &[String]) -> zenoh::Config {
    config_example(&format!("secure/{name}"), pki, listen, &[])
}

/// `config/<path>` loaded as `--zenoh-config` loads it, its certificates
/// (`pki/…` there) taken from `pki`, and `listen` and `connect` replacing
/// its endpoints where given.
pub fn config_example(
    path: &str,
    pki: &Path,
    listen: &[String],
    connect: &[String],
) -> zenoh::Config {
    Endpoints {
        config_file: Some(config_example_file(path, pki)),
        listen: listen.to_vec(),
        connect: connect.to_vec(),
        ..Endpoints::default()
    }
    .config()
    .unwrap()
}

/// `config/<path>` with its certificates (`pki/…` there) taken from `pki`,
/// written into `pki`: the file to give `--zenoh-config`.
pub fn config_example_file(path: &str, pki: &Path) -> PathBuf {
    let path = format!("{}/../config/{path}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap();
    let moved = text.replace("\"pki/", &format!("\"{}/", pki.display()));
    assert_ne!(moved, text, "{path} names its certificates in pki/");
    let file = pki.join(Path::new(&path).file_name().unwrap());
    std::fs::write(&file, moved).unwrap();
    file
}

/// An X server on a display of its own (1280 × 800), stopped when dropped.
#[derive(Debug)]
pub struct Xvfb {
    child: Child,
    /// Its `DISPLAY`.
    pub display: String,
}

impl Xvfb {
    /// Starts one (`scripts/setup.sh` installs Xvfb).
    pub fn start() -> Self {
        let number = (100..200)
            .map(|n| n + std::process::id() % 100)
            .find(|n| !Path::new(&format!("/tmp/.X11-unix/X{n}")).exists())
            .unwrap();
        let display = format!(":{number}");
        let child = Command::new("Xvfb")
            .args([&display, "-screen", "0", "1280x800x24", "-nolisten", "tcp"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("Xvfb (scripts/setup.sh installs it)");
        let socket = PathBuf::from(format!("/tmp/.X11-unix/X{number}"));
        let start = Instant::now();
        while !socket.exists() {
            assert!(
                start.elapsed() < Duration::from_secs(10),
                "Xvfb did not start"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        Self { child, display }
    }
}

impl Drop for Xvfb {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The vehicle with its camera on the small loop (for up to 90 s),
/// listening on `tcp/127.0.0.1:<port>` once this returns.
pub fn vehicle_with_camera(port: u16) -> Vehicle {
    let vehicle = Vehicle::with(NodeOptions {
        camera: true,
        duration: Some(Duration::from_secs(90)),
        ..Vehicle::options("car1", port)
    });
    wait_for_listener(port);
    vehicle
}

/// The station's window on `x`'s display against the vehicle on `port`,
/// claiming control at once and driven by the recorded events of `replay`
/// (Mesa's runtime files in `runtime`); the caller adds the screenshots.
pub fn window_command(x: &Xvfb, port: u16, runtime: &Path, replay: &Path) -> Command {
    let mut command = Command::new(binary("operator-station"));
    command
        .env("DISPLAY", &x.display)
        .env("XDG_RUNTIME_DIR", runtime)
        .env_remove("WAYLAND_DISPLAY")
        .args(["--connect", &format!("tcp/127.0.0.1:{port}")])
        .arg("--road")
        .arg(small_loop())
        .arg("--claim")
        .arg("--input-replay")
        .arg(replay);
    command
}
