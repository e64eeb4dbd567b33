//! An operations centre over a router: vehicles and stations are Zenoh
//! clients of one router, the stations behind the radio relay. Tried as a
//! user would, with the binaries: `operator-station fleet` lists three
//! vehicles, drops the one killed, and shows a call for help made on
//! demand, and a station takes the first free vehicle from it; a car whose station crashed stops, asks for help, every station
//! hears it within the link's delay + 100 ms and the first claim takes it;
//! control passes between two stations under
//! the radio profile with no gap, the receiving station already driving
//! another vehicle; an offer nobody takes up leaves the holder driving; a
//! station killed and started again waits for its old lease to lapse.
//!
//! The scenarios run one at a time: each runs several processes, and the
//! timing they check should not be shared with another's.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::too_many_lines,
    reason = "test code: a panic is the failure report; each test reads as one scenario"
)]

use std::net::SocketAddr;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use operator_station::fleet::FleetWatch;
use protocol::{
    ControlAction, ControlReply, ControlRequest, Id, Message, ReplyStatus, SafetyState,
};
use ptgc_tests::fleet::{Proc, Recorded, client_of, router, unix_ns, vehicle};
use ptgc_tests::{LINK, free_port, relay, small_loop};
use zenoh::Wait as _;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// The radio profile's largest one-way delay, ms (180–550 ms round trip).
const RADIO_MAX_ONE_WAY_MS: f64 = 275.0;

/// The tables `operator-station fleet` printed in `text`: each a line per
/// vehicle.
fn tables(text: &str) -> Vec<Vec<String>> {
    text.split("# fleet at ")
        .skip(1)
        .map(|t| {
            t.lines()
                .skip(1)
                .filter(|l| !l.contains(" WARN ") && !l.contains(" INFO "))
                .map(str::to_owned)
                .collect()
        })
        .collect()
}

/// `action` asked of `vehicle`'s control queryable on `session`, in the
/// name of station3 without a lease: the vehicle's reply.
fn ask(session: &zenoh::Session, vehicle: &str, action: ControlAction) -> ControlReply {
    let request = ControlRequest {
        station_id: Id::new("station3").unwrap(),
        request_id: 1,
        action,
        lease: None,
    };
    let replies = session
        .get(format!("teleop/{vehicle}/control"))
        .payload(request.encode().unwrap())
        .wait()
        .unwrap();
    let reply = replies.recv().unwrap();
    ControlReply::decode(&reply.result().unwrap().payload().to_bytes()).unwrap()
}

/// A router, and the radio relay in front of it for the stations: the
/// router's port and the relay's.
fn centre(preset: &str) -> (zenoh::Session, u16, netem::Relay, u16) {
    let port = free_port();
    let router = router(port);
    let relay_port = free_port();
    let relay = relay(
        SocketAddr::from(([127, 0, 0, 1], relay_port)),
        SocketAddr::from(([127, 0, 0, 1], port)),
        preset,
    );
    assert!(relay.handle().listen_addr(LINK).is_some());
    (router, port, relay, relay_port)
}

#[test]
fn the_fleet_lists_three_vehicles_and_drops_the_one_killed() {
    let _one = process::lock(&ONE_AT_A_TIME);
    let port = free_port();
    let router = router(port);
    let car1 = vehicle("car1", port, None);
    let car2 = vehicle("car2", port, None);
    let connect = format!("tcp/127.0.0.1:{port}");
    let road = small_loop();
    let car3 = Proc::spawn(
        "vehicle-agent",
        &[
            "run",
            "--vehicle-id",
            "car3",
            "--model",
            "depot-van",
            "--no-camera",
            "--predictor",
            "ctra",
            "--client",
            "--connect",
            &connect,
            "--road",
            road.to_str().unwrap(),
            "--seconds",
            "60",
        ],
    );
    let fleet = Proc::spawn(
        "operator-station",
        &[
            "fleet",
            "--client",
            "--connect",
            &connect,
            "--seconds",
            "25",
        ],
    );
    // All three announced before one is killed.
    let start = Instant::now();
    while !tables(&fleet.text())
        .iter()
        .any(|t| t.len() == 3 && t.iter().all(|l| !l.contains("no announcement yet")))
    {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "{}",
            fleet.text()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let killed = Instant::now();
    car3.kill();
    let gone = fleet.wait_for_since("2 vehicle(s)", Some(killed), Duration::from_secs(10));
    let vanished = gone.saturating_duration_since(killed);
    // Help asked for on demand: a control request to car2, which nobody
    // holds, shows in the list with its reason.
    let asker = zenoh::open(client_of(port).config().unwrap())
        .wait()
        .unwrap();
    let reply = ask(
        &asker,
        "car2",
        ControlAction::RequestAssistance {
            reason: "blocked lane at the depot gate".into(),
        },
    );
    assert_eq!(reply.status, ReplyStatus::Accepted, "{}", reply.reason);
    fleet.wait_for("blocked lane at the depot gate", Duration::from_secs(5));
    asker.close().wait().unwrap();
    // A station picks from the list the first vehicle nobody holds and
    // that asks for nothing: car1.
    let picker = Proc::station(
        port,
        &[
            "--first-free",
            "--station-id",
            "station4",
            "--time-limit",
            "30",
            "--quiet",
        ],
    );
    picker.wait_for("car1 is free", Duration::from_secs(10));
    fleet.wait_for("held by station4", Duration::from_secs(10));
    let (_, picked) = picker.terminate();
    assert!(!picked.contains("car2"), "{picked}");
    let (code, text) = fleet.finish();
    car1.stop();
    car2.stop();
    router.close().wait().unwrap();
    eprintln!("{text}");
    eprintln!("car3 SIGKILLed: gone from the list after {vanished:?}");
    assert_eq!(code, Some(0));
    // Every table: a line per vehicle beginning with its id.
    let tables = tables(&text);
    let with_three = tables
        .iter()
        .find(|t| t.len() == 3 && t.iter().all(|l| !l.contains("no announcement yet")))
        .unwrap();
    for (line, id) in with_three.iter().zip(["car1", "car2", "car3"]) {
        assert!(line.starts_with(&format!("{id} ")), "{line}");
    }
    assert!(with_three[0].contains("free"), "{with_three:?}");
    let last = tables.last().unwrap();
    assert_eq!(last.len(), 2, "{last:?}");
    assert!(last[0].starts_with("car1 ") && last[1].starts_with("car2 "));
    assert!(
        last[1].contains("ASKS FOR HELP") && last[1].contains("blocked lane at the depot gate"),
        "{last:?}"
    );
    // Its session gone, its token goes with it: well inside the 3 s a
    // silent vehicle is given.
    assert!(vanished < Duration::from_secs(3), "{vanished:?}");
}

#[test]
fn a_car_whose_station_crashed_asks_for_help_and_the_first_claim_takes_it() {
    let _one = process::lock(&ONE_AT_A_TIME);
    let (router, port, relay, relay_port) = centre("radio");
    let dir = tempfile::tempdir().unwrap();
    let record = dir.path().join("car1.mcap");
    let car1 = vehicle("car1", port, Some(record.clone()));
    // Two stations of the centre wait for a call for help, a third
    // listens as the test's own witness, all behind the radio.
    let answer = |id: &str, operator: &str| {
        Proc::station(
            relay_port,
            &[
                "--answer-help",
                "--station-id",
                id,
                "--operator",
                operator,
                "--time-limit",
                "60",
                "--quiet",
            ],
        )
    };
    let station2 = answer("station2", "P2");
    let station3 = answer("station3", "P3");
    let witness_session = zenoh::open(client_of(relay_port).config().unwrap())
        .wait()
        .unwrap();
    let witness = FleetWatch::open(&witness_session).unwrap();
    let station1 = Proc::station(
        relay_port,
        &[
            "--vehicle-id",
            "car1",
            "--station-id",
            "station1",
            "--time-limit",
            "60",
        ],
    );
    station1.wait_for("Nominal", Duration::from_secs(30));
    std::thread::sleep(Duration::from_secs(4));
    station1.kill();
    // The car stops on its own and asks; the witness hears it.
    let start = Instant::now();
    let seen_at = loop {
        if witness.longest_waiting().is_some() {
            break unix_ns();
        }
        assert!(
            start.elapsed() < Duration::from_secs(15),
            "no call for help"
        );
        std::thread::sleep(Duration::from_millis(5));
    };
    // One of the two answers it, the other hears it was taken.
    let winner_claimed = |p: &Proc| p.text().contains("control claimed after");
    let deadline = Instant::now() + Duration::from_secs(30);
    while !(winner_claimed(&station2) || winner_claimed(&station3)) {
        assert!(
            Instant::now() < deadline,
            "{}\n---\n{}",
            station2.text(),
            station3.text()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_secs(4));
    let (_, text2) = station2.terminate();
    let (_, text3) = station3.terminate();
    drop(witness);
    witness_session.close().wait().unwrap();
    car1.stop();
    drop(relay);
    router.close().wait().unwrap();

    let (winner, loser, winner_text, loser_text) = if text2.contains("control claimed after") {
        ("station2", "station3", &text2, &text3)
    } else {
        ("station3", "station2", &text3, &text2)
    };
    eprintln!("--- winner {winner}:\n{winner_text}\n--- {loser}:\n{loser_text}");
    assert!(winner_text.contains("car1 asks for help"), "{winner_text}");
    assert!(
        winner_text.contains("waiting") && winner_text.contains("for that lease to lapse"),
        "the winner said how long it waits: {winner_text}"
    );
    assert!(
        loser_text.contains("car1 asks for help")
            && loser_text.contains(&format!("{winner} holds control"))
            && loser_text.contains("another station took it"),
        "{loser_text}"
    );
    let recorded = Recorded::read(&record, "car1");
    let (raised_log, first) = recorded
        .announcements
        .iter()
        .find(|(_, a)| a.assistance.is_some())
        .unwrap();
    let help = first.assistance.as_ref().unwrap();
    assert_eq!(help.reason, "minimal-risk stop: no commands from station1");
    let arrival_ms = (seen_at.saturating_sub(*raised_log)) as f64 / 1e6;
    let from_raise_ms = arrival_ms + help.waited.as_secs_f64() * 1e3;
    eprintln!(
        "call for help: announced {:.0} ms after it was raised, heard through the radio {arrival_ms:.0} ms after it was announced ({from_raise_ms:.0} ms after the raise)",
        help.waited.as_secs_f64() * 1e3
    );
    assert!(
        from_raise_ms <= RADIO_MAX_ONE_WAY_MS + 100.0,
        "the call for help took {from_raise_ms:.0} ms"
    );
    // Held by station1, then nobody (lapsed), then by the winner alone
    // until it released at the end.
    assert_eq!(
        recorded.holders(),
        [
            None,
            Some("station1".into()),
            None,
            Some(winner.into()),
            None
        ]
    );
    let after_claim = recorded.announcements.iter().skip_while(|(_, a)| {
        a.controller_id
            .as_ref()
            .is_none_or(|h| h.as_str() != winner)
    });
    assert!(after_claim.clone().count() > 0);
    assert!(
        after_claim.clone().all(|(_, a)| a.assistance.is_none()),
        "answered"
    );
}

#[test]
fn control_passes_between_stations_under_the_radio_with_no_gap() {
    let _one = process::lock(&ONE_AT_A_TIME);
    let (router, port, relay, relay_port) = centre("radio");
    let dir = tempfile::tempdir().unwrap();
    let record = dir.path().join("car1.mcap");
    let car1 = vehicle("car1", port, Some(record.clone()));
    let car2 = vehicle("car2", port, None);
    // station2 drives car2, and takes car1 when offered.
    let station2_car2 = Proc::station(
        relay_port,
        &[
            "--vehicle-id",
            "car2",
            "--station-id",
            "station2",
            "--operator",
            "P2",
            "--time-limit",
            "60",
            "--quiet",
        ],
    );
    let station2_car1 = Proc::station(
        relay_port,
        &[
            "--vehicle-id",
            "car1",
            "--station-id",
            "station2",
            "--operator",
            "P2",
            "--await-offer",
            "--time-limit",
            "60",
            "--quiet",
        ],
    );
    let station1 = Proc::station(
        relay_port,
        &[
            "--vehicle-id",
            "car1",
            "--station-id",
            "station1",
            "--offer-to",
            "station2",
            "--offer-after",
            "12",
            "--offer-timeout",
            "5",
            "--time-limit",
            "60",
        ],
    );
    let (code1, text1) = station1.finish();
    std::thread::sleep(Duration::from_secs(4));
    let (_, text2) = station2_car1.terminate();
    let (_, text2b) = station2_car2.terminate();
    let summary1 = car1.stop();
    car2.stop();
    drop(relay);
    router.close().wait().unwrap();
    eprintln!("--- station1:\n{text1}\n--- station2 on car1:\n{text2}");
    assert_eq!(code1, Some(0), "{text1}");
    assert!(text1.contains("control handed over"), "{text1}");
    assert!(text2.contains("accepted control of car1"), "{text2}");
    assert!(
        text2b.contains("Nominal"),
        "station2 drove car2 throughout: {text2b}"
    );

    let recorded = Recorded::read(&record, "car1");
    let offer = recorded
        .states
        .iter()
        .position(|(_, s)| s.offered_to.is_some())
        .unwrap();
    let switch = recorded.first_held_by("station2").unwrap();
    let speed_at_offer = recorded.states[offer].1.speed;
    // Through the hand-over and a second after it.
    let window = &recorded.states[offer..(switch + 20).min(recorded.states.len())];
    let slowest = window
        .iter()
        .map(|(_, s)| s.speed)
        .fold(f64::INFINITY, f64::min);
    let safeties: Vec<SafetyState> = window.iter().map(|(_, s)| s.safety).collect();
    let passed_ms = (recorded.states[switch].0 - recorded.states[offer].0) as f64 / 1e6;
    eprintln!(
        "offer at {speed_at_offer:.2} m/s; control passed {passed_ms:.0} ms later; slowest {slowest:.2} m/s until 1 s after; vehicle refused {:?}",
        summary1.refused
    );
    // Every state from the first claim until station2 released at the end
    // has exactly one holder.
    assert_eq!(
        recorded.holders(),
        [None, Some("station1".into()), Some("station2".into()), None],
        "never without a holder between the two"
    );
    assert!(
        safeties.iter().all(|s| *s == SafetyState::Nominal),
        "the watchdog never stepped in: {safeties:?}"
    );
    assert!(
        slowest >= speed_at_offer - 1.0,
        "slowed from {speed_at_offer:.2} to {slowest:.2} m/s"
    );
}

#[test]
fn an_offer_nobody_takes_up_leaves_the_holder_driving() {
    let _one = process::lock(&ONE_AT_A_TIME);
    let (router, port, relay, relay_port) = centre("rtt-200");
    let dir = tempfile::tempdir().unwrap();
    let record = dir.path().join("car1.mcap");
    let car1 = vehicle("car1", port, Some(record.clone()));
    let station1 = Proc::station(
        relay_port,
        &[
            "--vehicle-id",
            "car1",
            "--station-id",
            "station1",
            "--offer-to",
            "station9",
            "--offer-after",
            "4",
            "--offer-timeout",
            "2",
            "--time-limit",
            "14",
        ],
    );
    station1.wait_for("offering control to station9", Duration::from_secs(40));
    // The offer is on its way through the relay (100 ms each way).
    std::thread::sleep(Duration::from_millis(400));
    // A station the offer does not name cannot take it up.
    let session = zenoh::open(client_of(port).config().unwrap())
        .wait()
        .unwrap();
    let reply = ask(&session, "car1", ControlAction::AcceptControl);
    assert_eq!(
        (reply.status, reply.reason.as_str(), reply.lease),
        (
            ReplyStatus::Rejected,
            "control is offered to station9",
            None
        )
    );
    let (_, text) = station1.finish();
    session.close().wait().unwrap();
    car1.stop();
    drop(relay);
    router.close().wait().unwrap();
    eprintln!("{text}");
    assert!(
        text.contains("station9 did not take control within 2.0 s; keeping control"),
        "{text}"
    );
    assert!(text.contains("the offer lapsed untaken"), "{text}");
    let recorded = Recorded::read(&record, "car1");
    assert_eq!(recorded.holders(), [None, Some("station1".into()), None]);
    let offered: Vec<_> = recorded
        .states
        .iter()
        .filter(|(_, s)| s.offered_to.is_some())
        .collect();
    assert!(!offered.is_empty());
    // Until it released at the end, station1 drove: no stop, no slowing
    // for want of commands.
    assert!(
        recorded
            .states
            .iter()
            .filter(|(_, s)| s.controller_id.is_some())
            .skip(20)
            .all(|(_, s)| s.safety == SafetyState::Nominal)
    );
}

#[test]
fn a_station_killed_and_started_again_waits_for_its_old_lease_to_lapse() {
    let _one = process::lock(&ONE_AT_A_TIME);
    let port = free_port();
    let router = router(port);
    let car1 = vehicle("car1", port, None);
    let args = [
        "--vehicle-id",
        "car1",
        "--station-id",
        "station1",
        "--time-limit",
        "40",
    ];
    let first = Proc::station(port, &args);
    first.wait_for("Nominal", Duration::from_secs(30));
    std::thread::sleep(Duration::from_secs(2));
    first.kill();
    let again = Proc::station(port, &args);
    let waiting = again.wait_for("for that lease to lapse", Duration::from_secs(15));
    let claimed = again.wait_for("control claimed after", Duration::from_secs(15));
    again.wait_for("Nominal", Duration::from_secs(10));
    let (_, text) = again.terminate();
    car1.stop();
    router.close().wait().unwrap();
    eprintln!("{text}");
    assert!(
        text.contains(
            "claim refused: station1 holds control; claiming it again needs that lease's token; waiting"
        ),
        "{text}"
    );
    let waited = claimed.duration_since(waiting);
    eprintln!("waited {waited:?} for the lease to lapse");
    assert!(waited < Duration::from_secs(7), "{waited:?}");
}
