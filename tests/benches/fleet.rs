//! The fleet at scale: N vehicles (N = 1, 10, 50) and one operations
//! centre's station over Zenoh, through one router and through two meshed
//! routers (the centre's and the depot's), with netem's constant round trip
//! of 200 ms injected between the station and the vehicles (in front of the
//! one router; between the two routers). With the camera off, and with a
//! stand-in for the smallest rung's video (a 1.5 kB frame at 10 fps: 200 ×
//! 150 at 10 fps is what the ladder sends below 120 kbit/s).
//!
//! The vehicles are light stand-ins: each runs the vehicle's own control
//! core (`AgentCore`: the gate with its lease, the aligner that measures
//! t_d, DC) on a kinematic car at 100 Hz, without physics, camera or
//! predictor, with its own Zenoh session, liveliness token, state at 20 Hz,
//! announcements and control queryable; the station claims every vehicle
//! and answers each state at once with `StationCore`'s command. So the
//! figures measure the network side on these two cores, not the physics.
//!
//! Reported: each vehicle's loop overhead (the t_d its aligner measured
//! less the injected 200 ms): p50 over all commands, p95 over all, and the
//! worst vehicle's p95, and of it the way up (state → station, less the
//! injected 100 ms; every clock here is one process's); the routers' CPU (a process each, from /proc) and
//! memory beyond their idle size, in all and per vehicle; how long one
//! more vehicle takes to appear in the station's fleet list after it opens
//! its session; the CPU of this process (the stand-ins, the station, the
//! relay), for the load on the host's cores; and how late a thread that
//! sleeps 1 ms wakes meanwhile, the host's own stalls, which every figure
//! carries.
//! `cargo bench -p ptgc-tests --profile dev --bench fleet [-- --n 1,10,50
//! --seconds 10 --repeat 3]`.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "a bench binary: a panic is the failure report"
)]

use std::collections::HashMap;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use operator_station::fleet::FleetWatch;
use protocol::keys::{Channel, VehicleKeys};
use protocol::session::publisher;
use protocol::{
    CameraIntrinsics, ControlAction, ControlMode, ControlReply, Id, Message, Pose3, StationStamp,
    VehicleStamp, VehicleState, VideoCodec, VideoFrame,
};
use ptgc_tests::fleet::client_of;
use ptgc_tests::{LINK, binary, free_port, relay, rss_kib, sigterm};
use station_core::metrics::percentile;
use station_core::operator::DriverInput;
use station_core::station::{Buttons, StationCore};
use vehicle_control::PlanarState;
use vehicle_control::agent::{AgentConfig, AgentCore, Boot};
use vehicle_control::vehicle::{CarState, VehicleParams};
use zenoh::Wait as _;

const INJECTED_MS: f64 = 200.0;

/// Every vehicle's clock, and the station's, in this one process: so the
/// station can tell the way up (vehicle → station) from the loop.
static CLOCK: std::sync::LazyLock<Instant> =
    std::sync::LazyLock::new(|| Instant::now() - Duration::from_secs(1));

/// `at` on the vehicles' clock.
fn stamp(at: Instant) -> VehicleStamp {
    VehicleStamp::from_duration(at.duration_since(*CLOCK))
}
/// The stand-in's frame of the smallest rung: 120 kbit/s at 10 fps.
const FRAME_BYTES: usize = 1_500;

/// What reaches a stand-in vehicle, in arrival order.
enum Inbound {
    Command(Instant, Vec<u8>),
    Request(zenoh::query::Query),
}

/// A light vehicle: the control core without physics, on its own session.
struct StandIn {
    stop: Arc<AtomicBool>,
    thread: std::thread::JoinHandle<Vec<(Instant, f64)>>,
}

impl StandIn {
    fn start(id: &str, port: u16, video: bool) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let id = Id::new(id).unwrap();
        let thread = std::thread::spawn(move || run_vehicle(&id, port, video, &flag));
        Self { stop, thread }
    }

    /// Stops it: the loop delays its aligner measured, ms, each with when
    /// its command arrived.
    fn stop(self) -> Vec<(Instant, f64)> {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.join().unwrap()
    }
}

fn run_vehicle(id: &Id, port: u16, video: bool, stop: &AtomicBool) -> Vec<(Instant, f64)> {
    let session = zenoh::open(client_of(port).config().unwrap())
        .wait()
        .unwrap();
    let keys = VehicleKeys::new(id);
    let (tx, inbox) = mpsc::channel();
    let requests = tx.clone();
    let _commands = session
        .declare_subscriber(keys.command())
        .callback(move |s| {
            let _ = tx.send(Inbound::Command(
                Instant::now(),
                s.payload().to_bytes().to_vec(),
            ));
        })
        .wait()
        .unwrap();
    let _control = session
        .declare_queryable(keys.control())
        .callback(move |q| {
            let _ = requests.send(Inbound::Request(q));
        })
        .wait()
        .unwrap();
    let _alive = session
        .liveliness()
        .declare_token(keys.alive())
        .wait()
        .unwrap();
    let state = publisher(&session, keys.state(), Channel::State).unwrap();
    let announce = publisher(&session, keys.announce(), Channel::Announce).unwrap();
    let camera = Id::new("front").unwrap();
    let frames = publisher(&session, keys.video(&camera), Channel::Video).unwrap();
    let params = VehicleParams::default();
    let config = AgentConfig {
        mode: ControlMode::Dc,
        ..AgentConfig::for_vehicle(id.clone(), &params)
    };
    let boot = Boot {
        id: rand::random::<u64>() | 1,
        lease_seed: rand::random(),
    };
    let mut core = AgentCore::new(config, boot).unwrap();
    let delays = drive(&mut core, &inbox, stop, |step, now, car, core| {
        if step % 5 == 0 {
            let s = core.vehicle_state(now, car);
            let _ = state.put(s.encode().unwrap()).wait();
        }
        if step % 100 == 0 {
            let a = core.announcement(now, car.world.speed, "stand-in");
            let _ = announce.put(a.encode().unwrap()).wait();
        }
        if video && step % 10 == 0 {
            let _ = frames
                .put(frame(&camera, step, now).encode().unwrap())
                .wait();
        }
    });
    session.close().wait().unwrap();
    delays
}

/// Steps `core` at 100 Hz on a kinematic car at 10 m/s until `stop`,
/// taking what arrived and letting `publish` send; the loop delays of the
/// accepted commands, ms, with when each arrived.
fn drive(
    core: &mut AgentCore,
    inbox: &Receiver<Inbound>,
    stop: &AtomicBool,
    publish: impl Fn(u64, VehicleStamp, &CarState, &mut AgentCore),
) -> Vec<(Instant, f64)> {
    let start = Instant::now();
    let mut delays = Vec::new();
    let mut step = 0u64;
    while !stop.load(Ordering::Relaxed) {
        let due = start + Duration::from_millis(10 * step);
        std::thread::sleep(due.saturating_duration_since(Instant::now()));
        let now = stamp(Instant::now());
        let t = now.as_nanos() as f64 * 1e-9;
        let car = CarState {
            world: PlanarState {
                x: 10.0 * t,
                y: 0.0,
                yaw: 0.0,
                speed: 10.0,
            },
            yaw_rate: 0.0,
            accel: 0.0,
            steer: 0.0,
        };
        for item in inbox.try_iter() {
            match item {
                Inbound::Command(at, bytes) => {
                    let Ok(command) = protocol::Command::decode(&bytes) else {
                        continue;
                    };
                    if let Ok(accepted) = core.on_command(&command, stamp(at)) {
                        delays.push((at, accepted.command.delay.as_secs_f64() * 1e3));
                    }
                }
                Inbound::Request(query) => {
                    let Some(payload) = query.payload() else {
                        continue;
                    };
                    let Ok(request) = protocol::ControlRequest::decode(&payload.to_bytes()) else {
                        continue;
                    };
                    let reply = core.on_request(&request, now);
                    let _ = query
                        .reply(query.key_expr().clone(), reply.encode().unwrap())
                        .wait();
                }
            }
        }
        core.record_state(now, &car).unwrap();
        core.control(now, &car, 0.01);
        publish(step, now, &car, core);
        step += 1;
    }
    delays
}

/// The stand-in's frame of the smallest rung.
fn frame(camera: &Id, step: u64, now: VehicleStamp) -> VideoFrame {
    VideoFrame {
        camera_id: camera.clone(),
        seq: step / 10,
        capture_stamp: now,
        codec: VideoCodec::H264,
        key_frame: false,
        width: 200,
        height: 150,
        intrinsics: CameraIntrinsics {
            fx: 100.0,
            fy: 100.0,
            cx: 100.0,
            cy: 75.0,
        },
        vehicle_from_camera: Pose3 {
            x: 0.5,
            y: 0.0,
            z: 1.25,
            roll: 0.0,
            pitch: 0.0,
            yaw: 0.0,
        },
        payload: vec![0x5a; FRAME_BYTES],
        part: 0,
        parts: 1,
        rate: None,
    }
}

/// The operations centre's station: claims every vehicle whose state it
/// sees and answers each state at once; and the fleet's list.
struct Centre {
    session: zenoh::Session,
    fleet: FleetWatch,
    stop: Arc<AtomicBool>,
    thread: std::thread::JoinHandle<()>,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    video_bytes: Arc<Mutex<u64>>,
    /// When each state arrived, and how long it had taken from the
    /// vehicle, ms.
    up_ms: Arc<Mutex<Vec<(Instant, f64)>>>,
}

impl Centre {
    fn start(port: u16) -> Self {
        let session = zenoh::open(client_of(port).config().unwrap())
            .wait()
            .unwrap();
        let (tx, inbox) = mpsc::channel();
        let states = session
            .declare_subscriber("teleop/*/state")
            .callback(move |s| {
                let _ = tx.send((Instant::now(), s.payload().to_bytes().to_vec()));
            })
            .wait()
            .unwrap();
        let video_bytes = Arc::new(Mutex::new(0));
        let counted = video_bytes.clone();
        let video = session
            .declare_subscriber("teleop/*/video/*")
            .callback(move |s| *process::lock(&counted) += s.payload().len() as u64)
            .wait()
            .unwrap();
        let fleet = FleetWatch::open(&session).unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let (flag, link) = (stop.clone(), session.clone());
        let up_ms = Arc::new(Mutex::new(Vec::new()));
        let ups = up_ms.clone();
        let thread = std::thread::spawn(move || answer(&link, &inbox, &flag, &ups));
        Self {
            session,
            fleet,
            stop,
            thread,
            _subscribers: vec![states, video],
            video_bytes,
            up_ms,
        }
    }

    fn stop(self) -> u64 {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.join().unwrap();
        let bytes = *process::lock(&self.video_bytes);
        drop(self.fleet);
        self.session.close().wait().unwrap();
        bytes
    }
}

/// The station's loop: a claim for each vehicle first seen, a command for
/// each state.
fn answer(
    session: &zenoh::Session,
    inbox: &Receiver<(Instant, Vec<u8>)>,
    stop: &AtomicBool,
    up_ms: &Mutex<Vec<(Instant, f64)>>,
) {
    let epoch = Instant::now();
    let me = Id::new("centre").unwrap();
    let mut vehicles: HashMap<Id, (StationCore, zenoh::pubsub::Publisher<'static>)> =
        HashMap::new();
    let (reply_tx, replies) = mpsc::channel::<(Id, Vec<u8>)>();
    while !stop.load(Ordering::Relaxed) {
        let Ok((arrived, bytes)) = inbox.recv_timeout(Duration::from_millis(50)) else {
            continue;
        };
        let now = StationStamp::from_duration(epoch.elapsed());
        for (vehicle, bytes) in replies.try_iter() {
            if let (Ok(reply), Some((core, _))) =
                (ControlReply::decode(&bytes), vehicles.get_mut(&vehicle))
            {
                core.on_reply(&reply);
            }
        }
        let Ok(state) = VehicleState::decode(&bytes) else {
            continue;
        };
        let up = stamp(arrived)
            .checked_since(state.stamp)
            .unwrap_or_default();
        process::lock(up_ms).push((arrived, up.as_secs_f64() * 1e3));
        let id = state.vehicle_id.clone();
        let (core, commands) = vehicles.entry(id.clone()).or_insert_with(|| {
            let keys = VehicleKeys::new(&id);
            let mut core = StationCore::new(me.clone(), id.clone());
            let claim = core.request(ControlAction::Claim).encode().unwrap();
            let tx = reply_tx.clone();
            let vehicle = id.clone();
            session
                .get(keys.control())
                .payload(claim)
                .callback(move |r| {
                    if let Ok(s) = r.result() {
                        let _ = tx.send((vehicle.clone(), s.payload().to_bytes().to_vec()));
                    }
                })
                .wait()
                .unwrap();
            (
                core,
                publisher(session, keys.command(), Channel::Command).unwrap(),
            )
        });
        core.on_state(state, now);
        if core.has_lease() {
            let command = core.command(&DriverInput::default(), now, Buttons::DRIVING);
            let _ = commands.put(command.encode().unwrap()).wait();
        }
    }
}

/// A router in a process of its own (`ptgc-router`, built by `cargo build
/// --workspace`), so its CPU and memory can be read.
struct Router {
    child: Child,
}

impl Router {
    fn start(listen: u16, connect: Option<u16>) -> Self {
        let mut command = Command::new(binary("ptgc-router"));
        command.args(["--listen", &format!("tcp/127.0.0.1:{listen}")]);
        if let Some(port) = connect {
            command.args(["--connect", &format!("tcp/127.0.0.1:{port}")]);
        }
        let child = command.stderr(Stdio::null()).spawn().unwrap();
        ptgc_tests::wait_for_listener(listen);
        Self { child }
    }

    /// CPU seconds used so far, and resident memory, kB.
    fn usage(&self) -> (f64, f64) {
        usage(&self.child.id().to_string())
    }
}

/// Process `pid`'s CPU seconds used so far, and resident memory, kB.
fn usage(pid: &str) -> (f64, f64) {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
    let fields: Vec<&str> = stat
        .rsplit_once(')')
        .unwrap()
        .1
        .split_whitespace()
        .collect();
    // utime and stime, in clock ticks of 10 ms.
    let ticks: f64 = fields[11].parse::<f64>().unwrap() + fields[12].parse::<f64>().unwrap();
    let rss = rss_kib(pid);
    assert!(rss > 0, "no resident memory read for process {pid}");
    (ticks / 100.0, rss as f64)
}

impl Drop for Router {
    fn drop(&mut self) {
        sigterm(&self.child);
        let _ = self.child.wait();
    }
}

/// How late a thread that sleeps 1 ms at a time wakes, ms, while `stop`
/// is not set: the host's own stalls (its CPUs taken away, or busy), which
/// every figure above carries.
fn probe(stop: &AtomicBool) -> Vec<f64> {
    let mut late = Vec::new();
    while !stop.load(Ordering::Relaxed) {
        let asleep = Instant::now();
        std::thread::sleep(Duration::from_millis(1));
        late.push((asleep.elapsed().as_secs_f64() - 1e-3) * 1e3);
    }
    late
}

/// One router, or the centre's and the depot's.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Topology {
    OneRouter,
    TwoRouters,
}

/// The routers and the relay of a topology: the station's port and the
/// vehicles'.
fn build(topology: Topology) -> (Vec<Router>, netem::Relay, u16, u16) {
    let relay_port = free_port();
    match topology {
        Topology::OneRouter => {
            let port = free_port();
            let router = Router::start(port, None);
            let relay = relay(
                format!("127.0.0.1:{relay_port}").parse().unwrap(),
                format!("127.0.0.1:{port}").parse().unwrap(),
                "rtt-200",
            );
            (vec![router], relay, relay_port, port)
        }
        Topology::TwoRouters => {
            let (centre_port, depot_port) = (free_port(), free_port());
            let centre = Router::start(centre_port, None);
            let relay = relay(
                format!("127.0.0.1:{relay_port}").parse().unwrap(),
                format!("127.0.0.1:{centre_port}").parse().unwrap(),
                "rtt-200",
            );
            assert!(relay.handle().listen_addr(LINK).is_some());
            let depot = Router::start(depot_port, Some(relay_port));
            (vec![centre, depot], relay, centre_port, depot_port)
        }
    }
}

/// One row of the table.
struct Row {
    topology: Topology,
    video: bool,
    n: usize,
    overhead: [f64; 3],
    /// Of it, the way up (vehicle → station) beyond the injected 100 ms:
    /// p50, p95.
    up: [f64; 2],
    /// How late a 1 ms sleep woke: p99 and the longest, ms.
    stalls: [f64; 2],
    cpu_percent: f64,
    /// This process's: the vehicles, the station and the relay.
    rest_cpu_percent: f64,
    rss_kb: f64,
    appears_ms: f64,
    video_kbps: f64,
}

/// What one measured window gave.
struct Window {
    from: Instant,
    to: Instant,
    /// The routers' CPU seconds over it, and their memory at its end, kB.
    cpu_s: f64,
    rss_kb: f64,
    /// This process's CPU seconds over it.
    rest_cpu_s: f64,
    video_bytes: u64,
    /// How late 1 ms sleeps woke meanwhile, ms.
    late: Vec<f64>,
}

impl Window {
    /// Measures `seconds` of the running fleet.
    fn measure(routers: &[Router], centre: &Centre, seconds: u64) -> Self {
        let from = Instant::now();
        let cpu0: f64 = routers.iter().map(|r| r.usage().0).sum();
        let rest0 = usage("self").0;
        let bytes0 = *process::lock(&centre.video_bytes);
        let probing = Arc::new(AtomicBool::new(false));
        let prober = {
            let flag = probing.clone();
            std::thread::spawn(move || probe(&flag))
        };
        std::thread::sleep(Duration::from_secs(seconds));
        let (cpu1, rss_kb): (f64, f64) = routers
            .iter()
            .map(Router::usage)
            .fold((0.0, 0.0), |(c, r), (c1, r1)| (c + c1, r + r1));
        let rest1 = usage("self").0;
        probing.store(true, Ordering::Relaxed);
        Self {
            from,
            to: Instant::now(),
            cpu_s: cpu1 - cpu0,
            rss_kb,
            rest_cpu_s: rest1 - rest0,
            video_bytes: *process::lock(&centre.video_bytes) - bytes0,
            late: prober.join().unwrap(),
        }
    }

    fn covers(&self, at: Instant) -> bool {
        (self.from..self.to).contains(&at)
    }

    fn seconds(&self) -> f64 {
        self.to.duration_since(self.from).as_secs_f64()
    }
}

/// How long one more vehicle, a client of `port`, takes to show in the
/// centre's list after it starts opening its session, ms.
fn newcomer_listed(centre: &Centre, port: u16) -> f64 {
    let opened = Instant::now();
    let newcomer = StandIn::start("newcomer", port, false);
    while !centre
        .fleet
        .rows()
        .iter()
        .any(|r| r.vehicle_id.as_str() == "newcomer")
    {
        assert!(
            opened.elapsed() < Duration::from_secs(20),
            "the newcomer never showed"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    let listed = opened.elapsed().as_secs_f64() * 1e3;
    newcomer.stop();
    listed
}

fn run(topology: Topology, video: bool, n: usize, seconds: u64) -> Row {
    let (routers, relay, station_port, vehicle_port) = build(topology);
    let centre = Centre::start(station_port);
    std::thread::sleep(Duration::from_secs(1));
    let idle_rss: f64 = routers.iter().map(|r| r.usage().1).sum();
    let vehicles: Vec<StandIn> = (0..n)
        .map(|i| StandIn::start(&format!("car{i}"), vehicle_port, video))
        .collect();
    // Claims made, the loops settled.
    std::thread::sleep(Duration::from_secs(3));
    let window = Window::measure(&routers, &centre, seconds);
    let appears_ms = newcomer_listed(&centre, vehicle_port);
    let per_vehicle: Vec<Vec<f64>> = vehicles
        .into_iter()
        .map(|v| {
            let delays = v.stop();
            delays
                .into_iter()
                .filter(|(at, _)| window.covers(*at))
                .map(|(_, ms)| ms - INJECTED_MS)
                .collect()
        })
        .collect();
    let up: Vec<f64> = process::lock(&centre.up_ms)
        .iter()
        .filter(|(at, _)| window.covers(*at))
        .map(|(_, ms)| ms - INJECTED_MS / 2.0)
        .collect();
    centre.stop();
    drop(relay);
    drop(routers);
    let all: Vec<f64> = per_vehicle.iter().flatten().copied().collect();
    let worst = per_vehicle
        .iter()
        .filter_map(|d| percentile(d, 0.95))
        .fold(f64::NEG_INFINITY, f64::max);
    let p = |values: &[f64], q| percentile(values, q).unwrap_or(f64::NAN);
    Row {
        topology,
        video,
        n,
        overhead: [p(&all, 0.5), p(&all, 0.95), worst],
        up: [p(&up, 0.5), p(&up, 0.95)],
        stalls: [
            p(&window.late, 0.99),
            window.late.iter().copied().fold(0.0, f64::max),
        ],
        cpu_percent: 100.0 * window.cpu_s / window.seconds(),
        rest_cpu_percent: 100.0 * window.rest_cpu_s / window.seconds(),
        rss_kb: window.rss_kb - idle_rss,
        appears_ms,
        video_kbps: window.video_bytes as f64 * 8.0 / window.seconds() / 1e3,
    }
}

/// The median of `values`.
fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

/// The rows of `repeats` runs of one configuration, as one line: each
/// figure the median of the runs, the p95s with their range.
fn print(rows: &[Row]) {
    let m = |f: &dyn Fn(&Row) -> f64| median(rows.iter().map(f).collect());
    let range = |f: &dyn Fn(&Row) -> f64| {
        let v: Vec<f64> = rows.iter().map(f).collect();
        let (lo, hi) = v
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
                (lo.min(*x), hi.max(*x))
            });
        format!("{:.1} ({lo:.1}–{hi:.1})", m(f))
    };
    let row = &rows[0];
    let n = row.n as f64;
    println!(
        "| {} | {} | {} | {:.1} | {} | {} | {:.1} / {} | {:.1} ({:.2}) | {:.0} ({:.0}) | {:.0} | {:.0} | {:.0} | {} / {:.0} |",
        match row.topology {
            Topology::OneRouter => "1 router",
            Topology::TwoRouters => "2 routers",
        },
        if row.video { "smallest rung" } else { "off" },
        row.n,
        m(&|r| r.overhead[0]),
        range(&|r| r.overhead[1]),
        range(&|r| r.overhead[2]),
        m(&|r| r.up[0]),
        range(&|r| r.up[1]),
        m(&|r| r.cpu_percent),
        m(&|r| r.cpu_percent) / n,
        m(&|r| r.rss_kb),
        m(&|r| r.rss_kb) / n,
        m(&|r| r.appears_ms),
        m(&|r| r.video_kbps),
        m(&|r| r.rest_cpu_percent),
        range(&|r| r.stalls[0]),
        m(&|r| r.stalls[1]),
    );
}

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| a != "--bench")
        .collect();
    let flag = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let ns: Vec<usize> = flag("--n")
        .unwrap_or_else(|| "1,10,50".into())
        .split(',')
        .map(|n| n.parse().unwrap())
        .collect();
    let seconds: u64 = flag("--seconds").map_or(10, |s| s.parse().unwrap());
    let repeats: usize = flag("--repeat").map_or(3, |s| s.parse().unwrap());
    println!(
        "fleet at scale: stand-in vehicles, one station, netem rtt-200 injected; {seconds} s measured per run, the median of {repeats} runs (p95s: their range)"
    );
    println!();
    println!(
        "| routers | video | N | overhead p50 ms | p95 ms | worst vehicle's p95 ms | of it, vehicle → station p50 / p95 ms | routers' CPU % (per vehicle) | routers' memory kB beyond idle (per vehicle) | new vehicle listed after ms | video received kbit/s | vehicles + station + relay CPU % | host stalls: a 1 ms sleep late p99 / max ms |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for topology in [Topology::OneRouter, Topology::TwoRouters] {
        for video in [false, true] {
            for &n in &ns {
                let rows: Vec<Row> = (0..repeats)
                    .map(|_| run(topology, video, n, seconds))
                    .collect();
                print(&rows);
            }
        }
    }
}
