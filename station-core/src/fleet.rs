//! The operations centre's list of vehicles, sans-IO: built from what the
//! vehicles announce (`teleop/<vehicle>/announce`, [`Announce`]) and from
//! their liveliness tokens (`teleop/<vehicle>/alive`), on the station's
//! clock.
//!
//! A vehicle joins the list with its token or its first announcement. It
//! leaves it at once when its token goes (Zenoh withdraws the token of a
//! session that closed or whose link its router lost), or when nothing was
//! announced for [`ANNOUNCE_TIMEOUT`] (a vehicle cut off where no router has
//! noticed yet); an announcement of the boot that vanished, still in
//! flight, does not bring it back — only its token or a new boot does.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::time::Duration;

use protocol::{Announce, Id, SafetyState, StationStamp};

/// Without an announcement for this long (three missed; they come once a
/// second) a vehicle leaves the list.
pub const ANNOUNCE_TIMEOUT: Duration = Duration::from_secs(3);

/// What the list knows of one vehicle.
#[derive(Debug, Clone)]
struct Entry {
    alive: bool,
    announce: Option<(Announce, StationStamp)>,
    since: StationStamp,
}

/// One line of the list.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// The vehicle.
    pub vehicle_id: Id,
    /// Its newest announcement, if one came yet.
    pub announce: Option<Announce>,
    /// How long its request for help has waited now, if it asks.
    pub help_waited: Option<Duration>,
}

/// The list.
#[derive(Debug, Clone, Default)]
pub struct Fleet {
    vehicles: BTreeMap<Id, Entry>,
    /// The boots that vanished with their token, not to be brought back by
    /// an announcement still in flight.
    vanished: BTreeMap<Id, u64>,
}

impl Fleet {
    /// An empty list.
    pub fn new() -> Self {
        Self::default()
    }

    /// `vehicle`'s liveliness token appeared at `now`.
    pub fn on_alive(&mut self, vehicle: Id, now: StationStamp) {
        self.vanished.remove(&vehicle);
        self.vehicles
            .entry(vehicle)
            .or_insert(Entry {
                alive: true,
                announce: None,
                since: now,
            })
            .alive = true;
    }

    /// `vehicle`'s liveliness token went: it leaves the list.
    pub fn on_gone(&mut self, vehicle: &Id) {
        if let Some(entry) = self.vehicles.remove(vehicle) {
            let boot = entry.announce.map_or(0, |(a, _)| a.boot_id);
            self.vanished.insert(vehicle.clone(), boot);
        }
    }

    /// An announcement arrived at `now`; an older one than the list holds
    /// (of the same boot) changes nothing.
    pub fn on_announce(&mut self, announce: Announce, now: StationStamp) {
        let id = announce.vehicle_id.clone();
        if self.vanished.get(&id) == Some(&announce.boot_id) {
            return;
        }
        self.vanished.remove(&id);
        let entry = self.vehicles.entry(id).or_insert(Entry {
            alive: false,
            announce: None,
            since: now,
        });
        let newer = entry
            .announce
            .as_ref()
            .is_none_or(|(held, _)| held.boot_id != announce.boot_id || held.seq < announce.seq);
        if newer {
            entry.announce = Some((announce, now));
        }
    }

    /// Drops the vehicles nothing was heard from for [`ANNOUNCE_TIMEOUT`]
    /// at `now`; whether any left.
    pub fn expire(&mut self, now: StationStamp) -> bool {
        let before = self.vehicles.len();
        self.vehicles.retain(|_, entry| {
            let heard = entry.announce.as_ref().map_or(entry.since, |(_, at)| *at);
            now.checked_since(heard)
                .is_none_or(|quiet| quiet <= ANNOUNCE_TIMEOUT)
        });
        self.vehicles.len() != before
    }

    /// The list at `now`, by vehicle id.
    pub fn rows(&self, now: StationStamp) -> Vec<Row> {
        self.vehicles
            .iter()
            .map(|(id, entry)| {
                let announce = entry.announce.as_ref().map(|(a, _)| a.clone());
                let help_waited = entry.announce.as_ref().and_then(|(a, at)| {
                    let since = now.checked_since(*at).unwrap_or_default();
                    a.assistance.as_ref().map(|help| help.waited + since)
                });
                Row {
                    vehicle_id: id.clone(),
                    announce,
                    help_waited,
                }
            })
            .collect()
    }

    /// The vehicle that has waited longest for help, at `now`.
    pub fn longest_waiting(&self, now: StationStamp) -> Option<Row> {
        self.rows(now)
            .into_iter()
            .filter(|row| row.help_waited.is_some())
            .max_by_key(|row| row.help_waited)
    }

    /// The list as text, a line per vehicle beginning with its id.
    pub fn table(&self, now: StationStamp) -> String {
        table(&self.rows(now))
    }
}

/// `rows` as text, a line per vehicle beginning with its id.
pub fn table(rows: &[Row]) -> String {
    let mut text = String::new();
    for row in rows {
        let _ = writeln!(text, "{}", line(row));
    }
    text
}

/// A row as the table's line.
fn line(row: &Row) -> String {
    let Some(a) = &row.announce else {
        return format!("{:<12} (alive; no announcement yet)", row.vehicle_id);
    };
    let holder = a
        .controller_id
        .as_ref()
        .map_or("free".to_owned(), |h| format!("held by {h}"));
    let mut text = format!(
        "{:<12} {:<12} {:<20} {:<9} {:<15} {:>5.1} m/s",
        a.vehicle_id,
        a.model,
        holder,
        format!("{:?}", a.mode).to_uppercase(),
        safety(a.safety),
        // No "-0.0" for a car at rest.
        if a.speed.abs() < 0.05 { 0.0 } else { a.speed }
    );
    if let Some(to) = &a.offered_to {
        let _ = write!(text, "  offered to {to}");
    }
    if let (Some(help), Some(waited)) = (&a.assistance, row.help_waited) {
        let _ = write!(
            text,
            "  ASKS FOR HELP ({:.1} s): {}",
            waited.as_secs_f64(),
            help.reason
        );
    }
    text
}

fn safety(state: SafetyState) -> &'static str {
    match state {
        SafetyState::Idle => "idle",
        SafetyState::Nominal => "nominal",
        SafetyState::Degraded => "degraded",
        SafetyState::MinimalRiskStop => "minimal-risk stop",
        SafetyState::EStop => "e-stop",
    }
}

#[cfg(test)]
mod tests {
    use protocol::{Assistance, ControlMode, VehicleStamp};

    use super::*;

    fn id(name: &str) -> Id {
        Id::new(name).unwrap()
    }

    fn at(ms: u64) -> StationStamp {
        StationStamp::from_nanos(ms * 1_000_000)
    }

    fn announce(vehicle: &str, seq: u64) -> Announce {
        Announce {
            vehicle_id: id(vehicle),
            model: "sim-sedan".into(),
            boot_id: 1,
            seq,
            stamp: VehicleStamp::from_nanos(seq),
            controller_id: None,
            offered_to: None,
            mode: ControlMode::Ptgc,
            safety: SafetyState::Idle,
            speed: 0.0,
            assistance: None,
        }
    }

    #[test]
    fn vehicles_join_by_token_or_announcement_and_leave_by_token_or_silence() {
        let mut fleet = Fleet::new();
        fleet.on_alive(id("car2"), at(0));
        fleet.on_announce(announce("car1", 1), at(10));
        fleet.on_announce(announce("car3", 1), at(20));
        let table = fleet.table(at(30));
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(lines.len(), 3);
        assert!(lines[0].starts_with("car1 ") && lines[1].starts_with("car2 "));
        assert!(lines[1].contains("no announcement yet"), "{table}");
        // car3's token goes: it leaves at once, and a late announcement of
        // the same boot does not bring it back; a new boot does.
        fleet.on_gone(&id("car3"));
        fleet.on_announce(announce("car3", 2), at(40));
        assert_eq!(fleet.rows(at(40)).len(), 2);
        let reborn = Announce {
            boot_id: 2,
            ..announce("car3", 1)
        };
        fleet.on_announce(reborn, at(50));
        assert_eq!(fleet.rows(at(50)).len(), 3);
        // Silence: car2 never announced and car1 stopped.
        fleet.on_announce(announce("car3", 2), at(2_900));
        assert!(!fleet.expire(at(3_000)));
        assert!(fleet.expire(at(3_011)));
        let left: Vec<String> = fleet
            .rows(at(3_011))
            .into_iter()
            .map(|r| r.vehicle_id.to_string())
            .collect();
        assert_eq!(left, ["car3"]);
    }

    #[test]
    fn a_request_for_help_shows_how_long_it_has_waited() {
        let mut fleet = Fleet::new();
        fleet.on_announce(announce("car1", 1), at(0));
        let asking = Announce {
            controller_id: Some(id("station1")),
            safety: SafetyState::MinimalRiskStop,
            assistance: Some(Assistance {
                reason: "minimal-risk stop: no commands from station1".into(),
                waited: Duration::from_millis(200),
            }),
            ..announce("car2", 4)
        };
        fleet.on_announce(asking, at(100));
        // An older announcement changes nothing.
        fleet.on_announce(announce("car2", 3), at(150));
        let waiting = fleet.longest_waiting(at(1_100)).unwrap();
        assert_eq!(waiting.vehicle_id, id("car2"));
        assert_eq!(waiting.help_waited, Some(Duration::from_millis(1_200)));
        let table = fleet.table(at(1_100));
        let line = table.lines().nth(1).unwrap();
        assert!(line.starts_with("car2 "), "{table}");
        assert!(
            line.contains("held by station1")
                && line.contains("minimal-risk stop")
                && line.contains(
                    "ASKS FOR HELP (1.2 s): minimal-risk stop: no commands from station1"
                ),
            "{line}"
        );
    }
}
