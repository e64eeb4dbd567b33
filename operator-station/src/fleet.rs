//! The operations centre's view of the fleet over Zenoh: every vehicle's
//! liveliness token (`teleop/*/alive`, with the tokens already declared)
//! and announcements (`teleop/*/announce`) feed one
//! [`station_core::fleet::Fleet`]. `operator-station fleet` prints it as a
//! table each time it changes; a session shows it in the window's panel;
//! `--answer-help` picks from it the vehicle that has waited longest for
//! help, `--first-free` the first that nobody holds.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use protocol::keys::{all_announcements, all_vehicles_alive, vehicle_of};
use protocol::session::{Endpoints, ZenohError, close};
use protocol::{Announce, Id, Message, StationStamp};
use station_core::fleet::{Fleet, Row};
use zenoh::Wait as _;
use zenoh::pubsub::Subscriber;
use zenoh::sample::SampleKind;

use crate::lock;
use crate::session::StationError;

/// How often the list is looked at for a change (and silent vehicles
/// dropped).
const LOOK_EVERY: Duration = Duration::from_millis(50);

/// The fleet as this station hears it.
#[derive(Debug)]
pub struct FleetWatch {
    fleet: Arc<Mutex<Fleet>>,
    epoch: Instant,
    malformed: Arc<Mutex<u64>>,
    _alive: Subscriber<()>,
    _announcements: Subscriber<()>,
}

impl FleetWatch {
    /// Subscribes on `session` to every vehicle's token and announcements.
    pub fn open(session: &zenoh::Session) -> Result<Self, ZenohError> {
        let fleet = Arc::new(Mutex::new(Fleet::new()));
        let epoch = Instant::now();
        let malformed = Arc::new(Mutex::new(0));
        let now = move || StationStamp::from_duration(epoch.elapsed());
        let tokens = fleet.clone();
        let alive = session
            .liveliness()
            .declare_subscriber(all_vehicles_alive())
            .history(true)
            .callback(move |sample| {
                let Some(vehicle) = vehicle_of(sample.key_expr().as_str()) else {
                    return;
                };
                let mut fleet = lock(&tokens);
                match sample.kind() {
                    SampleKind::Put => fleet.on_alive(vehicle, now()),
                    SampleKind::Delete => fleet.on_gone(&vehicle),
                }
            })
            .wait()?;
        let heard = fleet.clone();
        let bad = malformed.clone();
        let announcements = session
            .declare_subscriber(all_announcements())
            .callback(move |sample| {
                let key_vehicle = vehicle_of(sample.key_expr().as_str());
                match Announce::decode(&sample.payload().to_bytes()) {
                    // A vehicle speaks for itself only.
                    Ok(a) if key_vehicle.as_ref() == Some(&a.vehicle_id) => {
                        lock(&heard).on_announce(a, now());
                    }
                    Ok(_) | Err(_) => *lock(&bad) += 1,
                }
            })
            .wait()?;
        Ok(Self {
            fleet,
            epoch,
            malformed,
            _alive: alive,
            _announcements: announcements,
        })
    }

    /// `look` at the list now, silent vehicles dropped first.
    fn look<T>(&self, look: impl FnOnce(&Fleet, StationStamp) -> T) -> T {
        let now = StationStamp::from_duration(self.epoch.elapsed());
        let mut fleet = lock(&self.fleet);
        fleet.expire(now);
        look(&fleet, now)
    }

    /// The list now, silent vehicles dropped.
    pub fn rows(&self) -> Vec<Row> {
        self.look(Fleet::rows)
    }

    /// The list as text, a line per vehicle.
    pub fn table(&self) -> String {
        self.look(Fleet::table)
    }

    /// The vehicle that has waited longest for help, if one asks.
    pub fn longest_waiting(&self) -> Option<Row> {
        self.look(Fleet::longest_waiting)
    }

    /// Announcements refused (malformed, or naming another vehicle than
    /// their key).
    pub fn malformed(&self) -> u64 {
        *lock(&self.malformed)
    }
}

/// What the rows show, less what changes every moment (speed, time
/// waited): the table is printed again when this changes.
fn shape(rows: &[Row]) -> Vec<String> {
    rows.iter()
        .map(|row| match &row.announce {
            None => format!("{}", row.vehicle_id),
            Some(a) => format!(
                "{} {:?} {:?} {:?} {:?} {:?}",
                a.vehicle_id,
                a.controller_id,
                a.offered_to,
                a.mode,
                a.safety,
                a.assistance.as_ref().map(|h| &h.reason)
            ),
        })
        .collect()
}

/// `operator-station fleet`: the list, printed when it changes, until
/// `seconds` pass (None: until stopped).
pub fn run(
    endpoints: &Endpoints,
    seconds: Option<Duration>,
    stop: &AtomicBool,
) -> Result<(), StationError> {
    let (session, watch) = watch(endpoints)?;
    let start = Instant::now();
    let mut shown = None;
    while !stop.load(Ordering::Relaxed) && seconds.is_none_or(|s| start.elapsed() < s) {
        let rows = watch.rows();
        let now = shape(&rows);
        if shown.as_ref() != Some(&now) {
            println!(
                "# fleet at {:.1} s: {} vehicle(s)",
                start.elapsed().as_secs_f64(),
                rows.len()
            );
            print!("{}", station_core::fleet::table(&rows));
            shown = Some(now);
        }
        std::thread::sleep(LOOK_EVERY);
    }
    if watch.malformed() > 0 {
        tracing::warn!("{} announcements refused", watch.malformed());
    }
    close(session);
    Ok(())
}

/// A session on `endpoints` and the fleet it hears.
fn watch(endpoints: &Endpoints) -> Result<(zenoh::Session, FleetWatch), StationError> {
    let session = zenoh::open(endpoints.config()?)
        .wait()
        .map_err(ZenohError::from)?;
    let watch = FleetWatch::open(&session)?;
    Ok((session, watch))
}

/// Which vehicle of the fleet a station takes to drive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pick {
    /// The one that has waited longest for help.
    Help,
    /// The first (by id) that nobody holds and that asks for nothing.
    Free,
}

/// Waits on `endpoints` for up to `limit` until the fleet has a vehicle to
/// `pick`: that vehicle (None: stopped, or none came).
pub fn wait_for_vehicle(
    endpoints: &Endpoints,
    pick: Pick,
    limit: Duration,
    stop: &AtomicBool,
) -> Result<Option<Id>, StationError> {
    let (session, watch) = watch(endpoints)?;
    let start = Instant::now();
    let mut found = None;
    while found.is_none() && !stop.load(Ordering::Relaxed) && start.elapsed() < limit {
        found = match pick {
            Pick::Help => watch.longest_waiting(),
            Pick::Free => watch.rows().into_iter().find(|row| {
                row.announce
                    .as_ref()
                    .is_some_and(|a| a.controller_id.is_none() && a.assistance.is_none())
            }),
        };
        if found.is_none() {
            std::thread::sleep(LOOK_EVERY);
        }
    }
    match (&found, pick) {
        (Some(row), Pick::Help) => tracing::info!(
            "{} asks for help ({:.1} s): {}",
            row.vehicle_id,
            row.help_waited.unwrap_or_default().as_secs_f64(),
            row.announce
                .as_ref()
                .and_then(|a| a.assistance.as_ref())
                .map_or("", |h| h.reason.as_str())
        ),
        (Some(row), Pick::Free) => tracing::info!("{} is free", row.vehicle_id),
        (None, _) => {}
    }
    close(session);
    Ok(found.map(|row| row.vehicle_id))
}
