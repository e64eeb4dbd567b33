//! Support of the fleet's end-to-end tests and bench: a router in this
//! process, vehicles as its clients, the binaries run as a user runs them
//! with what they print kept line by line, and what a vehicle's recording
//! says of its holders and announcements.

use std::ffi::OsStr;
use std::io::{BufRead as _, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use protocol::session::Endpoints;
use protocol::{Announce, Message, VehicleState};
use recording::read::Readout;
use zenoh::Wait as _;

use crate::{Vehicle, binary, sigterm, small_loop, wait_for_listener};

/// A Zenoh router on `tcp/127.0.0.1:<port>`, scouting off, listening
/// when it returns.
pub fn router(port: u16) -> zenoh::Session {
    let mut config = zenoh::Config::default();
    for (key, value) in [
        ("mode", "\"router\"".to_owned()),
        ("listen/endpoints", format!("[\"tcp/127.0.0.1:{port}\"]")),
        ("scouting/multicast/enabled", "false".to_owned()),
    ] {
        config.insert_json5(key, &value).unwrap();
    }
    let router = zenoh::open(config).wait().unwrap();
    wait_for_listener(port);
    router
}

/// A Zenoh client of the router (or relay) on `tcp/127.0.0.1:<port>`.
pub fn client_of(port: u16) -> Endpoints {
    Endpoints {
        connect: vec![format!("tcp/127.0.0.1:{port}")],
        client: true,
        ..Endpoints::default()
    }
}

/// Vehicle `id` on the small loop as a client of the router on `port`,
/// recording to `record` where given.
pub fn vehicle(id: &str, port: u16, record: Option<PathBuf>) -> Vehicle {
    Vehicle::with(vehicle_agent::node::NodeOptions {
        endpoints: client_of(port),
        record,
        ..Vehicle::options(id, 0)
    })
}

/// A binary of the workspace running, what it prints kept with the instant
/// each line came.
#[derive(Debug)]
pub struct Proc {
    /// The process.
    pub child: Child,
    lines: Arc<Mutex<Vec<(Instant, String)>>>,
    readers: Vec<std::thread::JoinHandle<()>>,
}

impl Proc {
    /// Runs `name` with `args`.
    pub fn spawn(name: &str, args: &[impl AsRef<OsStr>]) -> Self {
        let mut child = Command::new(binary(name))
            .args(args)
            .env("RUST_LOG", "info,zenoh=warn")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let lines = Arc::new(Mutex::new(Vec::new()));
        let out: Box<dyn Read + Send> = Box::new(child.stdout.take().unwrap());
        let err: Box<dyn Read + Send> = Box::new(child.stderr.take().unwrap());
        let readers = [out, err]
            .into_iter()
            .map(|pipe| {
                let lines = lines.clone();
                std::thread::spawn(move || {
                    for line in BufReader::new(pipe).lines().map_while(Result::ok) {
                        process::lock(&lines).push((Instant::now(), line));
                    }
                })
            })
            .collect();
        Self {
            child,
            lines,
            readers,
        }
    }

    /// A headless station on the small loop, a client through `port`, with
    /// `args` besides.
    pub fn station(port: u16, args: &[&str]) -> Self {
        let connect = format!("tcp/127.0.0.1:{port}");
        let road = small_loop();
        let mut all = vec![
            "--headless",
            "--client",
            "--connect",
            &connect,
            "--road",
            road.to_str().unwrap(),
        ];
        all.extend(args);
        Self::spawn("operator-station", &all)
    }

    /// The lines so far.
    pub fn lines(&self) -> Vec<(Instant, String)> {
        process::lock(&self.lines).clone()
    }

    /// Everything printed so far, as one text.
    pub fn text(&self) -> String {
        self.lines()
            .into_iter()
            .map(|(_, l)| l)
            .collect::<Vec<_>>()
            .join("\n")
    }

    /// Waits up to `limit` for a line containing `what`: when it came.
    pub fn wait_for(&self, what: &str, limit: Duration) -> Instant {
        self.wait_for_since(what, None, limit)
    }

    /// Waits up to `limit` for a line containing `what` that came after
    /// `since` (any, if None): when it came.
    pub fn wait_for_since(&self, what: &str, since: Option<Instant>, limit: Duration) -> Instant {
        let start = Instant::now();
        loop {
            let found = self
                .lines()
                .into_iter()
                .find(|(at, l)| since.is_none_or(|s| *at > s) && l.contains(what));
            if let Some((at, _)) = found {
                return at;
            }
            assert!(
                start.elapsed() < limit,
                "no line with {what:?} within {limit:?}:\n{}",
                self.text()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Asks it to stop (SIGTERM), and waits for it: its exit status's code.
    pub fn terminate(self) -> (Option<i32>, String) {
        sigterm(&self.child);
        self.finish()
    }

    /// Kills it (SIGKILL), as a crash would.
    pub fn kill(mut self) -> String {
        self.child.kill().unwrap();
        self.finish().1
    }

    /// Waits for it to end: its exit code and everything it printed.
    pub fn finish(mut self) -> (Option<i32>, String) {
        let status = self.child.wait().unwrap();
        for reader in self.readers.drain(..) {
            reader.join().unwrap();
        }
        (status.code(), self.text())
    }
}

/// What a vehicle's recording says: its states and announcements in
/// order, each with its log time (Unix ns).
#[derive(Debug)]
pub struct Recorded {
    /// The states.
    pub states: Vec<(u64, VehicleState)>,
    /// The announcements.
    pub announcements: Vec<(u64, Announce)>,
}

impl Recorded {
    /// Reads `path`, the recording of vehicle `vehicle`.
    pub fn read(path: &Path, vehicle: &str) -> Self {
        let readout = Readout::of(path).unwrap();
        let topic_of = |id: u16| readout.topic(id).unwrap_or("").to_owned();
        let (state_key, announce_key) = (
            format!("teleop/{vehicle}/state"),
            format!("teleop/{vehicle}/announce"),
        );
        let mut states = Vec::new();
        let mut announcements = Vec::new();
        for m in &readout.messages {
            let topic = topic_of(m.channel_id);
            if topic == state_key {
                states.push((m.log_time, VehicleState::decode(&m.data).unwrap()));
            } else if topic == announce_key {
                announcements.push((m.log_time, Announce::decode(&m.data).unwrap()));
            }
        }
        Self {
            states,
            announcements,
        }
    }

    /// The first state that `station` holds control in.
    pub fn first_held_by(&self, station: &str) -> Option<usize> {
        self.states.iter().position(|(_, s)| {
            s.controller_id
                .as_ref()
                .is_some_and(|h| h.as_str() == station)
        })
    }

    /// The holders of the states in order, each once per stretch held.
    pub fn holders(&self) -> Vec<Option<String>> {
        let mut holders: Vec<Option<String>> = Vec::new();
        for (_, s) in &self.states {
            let holder = s.controller_id.as_ref().map(ToString::to_string);
            if holders.last() != Some(&holder) {
                holders.push(holder);
            }
        }
        holders
    }
}

/// The wall clock now, Unix ns (the recordings' log times).
pub fn unix_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64
}
