//! Zenoh ping-pong through the relay: the relay follows its profile, loses nothing a
//! TCP link carries, never releases early, and an outage silences the link until it
//! ends. Behaviour only: how closely the measured delays match the profile (the
//! relay's precision, which the host's scheduling shares) is the bench's,
//! `cargo bench -p netem --bench zenoh_delay`. Tests are serialised and each is
//! bounded by a timeout.
#![allow(
    clippy::too_many_lines,
    reason = "a test reads as one scenario, top to bottom"
)]
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test and bench code: failed setup should panic"
)]

mod common;

use std::sync::{Arc, Mutex};
use std::time::Duration;

use common::pingpong::{
    EVERY, PINGS, Round, Trips, bench, bench_scheme, median, ms, ping_pong, serial, trips,
};
use netem::Proto;

/// How far behind its schedule the median trip may be. The relay itself is about
/// 1 ms late (its send lateness); each wake-up on the path is a chance for the host
/// to be late (seen on a shared VM whose CPUs were away 11 % of the time: medians
/// 5 to 7 ms late). A relay that holds packets for a tick, a queue or a second
/// profile misses it.
const MEDIAN_LATE_MS: f64 = 20.0;

/// The trips follow their schedule: none arrives before the delay the profile
/// scheduled for it (less 1 ms of clock noise), and the median trip is no more than
/// [`MEDIAN_LATE_MS`] behind it.
fn follows_schedule(name: &str, t: &Trips) {
    let late: Vec<f64> = t
        .measured
        .iter()
        .zip(&t.scheduled)
        .map(|(m, e)| m - e)
        .collect();
    let early: Vec<(usize, f64)> = late
        .iter()
        .copied()
        .enumerate()
        .filter(|(_, l)| *l < -1.0)
        .collect();
    assert!(
        early.is_empty(),
        "{name}: {} packets arrived before their scheduled delay (the first: index, ms late): {:?}",
        early.len(),
        &early[..early.len().min(10)]
    );
    let m = median(&late);
    eprintln!(
        "{name}: n {}, median {:.3} ms (scheduled {:.3}), median lateness {m:.3} ms",
        late.len(),
        median(&t.measured),
        median(&t.scheduled)
    );
    assert!(
        m <= MEDIAN_LATE_MS,
        "{name}: the median trip is {m:.3} ms behind its schedule"
    );
}

#[test]
fn zenoh_tcp_one_way_delay_follows_rtt400_profile() {
    serial(async {
        let p = "preset = \"rtt-400\"";
        let b = bench(Proto::Tcp, p, p, false).await;
        let rounds = ping_pong(&b, PINGS, EVERY, |_| {}).await;
        let missing: Vec<u64> = (0..PINGS)
            .filter(|i| !rounds.iter().any(|r| r.seq == *i))
            .collect();
        assert!(missing.is_empty(), "pings lost over TCP: {missing:?}");
        let (fwd, rev) = trips(&b, &rounds, p);
        follows_schedule("tcp rtt-400 forward", &fwd);
        follows_schedule("tcp rtt-400 reverse", &rev);
        let s = b.relay.handle().stats();
        assert!(
            (s.links[0].forward.applied_delay.p50_ms - 200.0).abs() < 0.5,
            "{:?}",
            s.links[0].forward.applied_delay
        );
    });
}

#[test]
fn zenoh_udp_one_way_delay_follows_radio_profile() {
    serial(async {
        let p = "preset = \"radio\"";
        let b = bench(Proto::Udp, p, p, false).await;
        let rounds = ping_pong(&b, PINGS, EVERY, |_| {}).await;
        assert!(
            rounds.len() as u64 >= PINGS * 99 / 100,
            "only {} of {PINGS} pings answered over UDP",
            rounds.len()
        );
        let (fwd, rev) = trips(&b, &rounds, p);
        follows_schedule("udp radio forward", &fwd);
        follows_schedule("udp radio reverse", &rev);
        // The relay drew the radio's delays: their mean is the schedule's.
        let st = b.relay.handle().stats();
        let applied = &st.links[0].forward.applied_delay;
        let scheduled = fwd.scheduled.iter().sum::<f64>() / fwd.scheduled.len() as f64;
        assert!(
            (applied.mean_ms - scheduled).abs() < 0.02 * scheduled,
            "applied {applied:?}, scheduled mean {scheduled:.3} ms"
        );
        // And the profile is the paper's radio: no round trip under 180 ms (nor, as
        // scheduled, over 550).
        for ((f, v), (ef, er)) in fwd
            .measured
            .iter()
            .zip(&rev.measured)
            .zip(fwd.scheduled.iter().zip(&rev.scheduled))
        {
            assert!(f + v >= 180.0, "round trip {} ms", f + v);
            assert!(
                (180.0..=550.0).contains(&(ef + er)),
                "scheduled {} ms",
                ef + er
            );
        }
    });
}

#[test]
fn zenoh_quic_one_way_delay_follows_rtt200_profile() {
    serial(async {
        let p = "preset = \"rtt-200\"";
        let b = bench_scheme(Proto::Udp, Some(()), p, p, false).await;
        let rounds = ping_pong(&b, PINGS, EVERY, |_| {}).await;
        assert!(
            rounds.len() as u64 >= PINGS * 99 / 100,
            "only {} of {PINGS} pings answered over QUIC",
            rounds.len()
        );
        let (fwd, rev) = trips(&b, &rounds, p);
        follows_schedule("quic rtt-200 forward", &fwd);
        follows_schedule("quic rtt-200 reverse", &rev);
        // The pings crossed the relay: at least their payloads (two stamps each; QUIC
        // packs several into one datagram when the sender falls behind).
        let f = &b.relay.handle().stats().links[0].forward;
        assert!(f.bytes_out >= PINGS * 16, "{f:?}");
        assert!((f.applied_delay.p50_ms - 100.0).abs() < 0.5, "{f:?}");
    });
}

/// An outage silences both directions, and traffic recovers to the round trip it
/// had before the outage, on the same host in the same run.
async fn outage_recovers(proto: Proto) {
    let p = "delay = { kind = \"constant\", ms = 10 }";
    let b = bench(proto, p, p, true).await;
    let ctl = b.control.as_ref().unwrap().addr();
    let outage_at: Arc<Mutex<Option<(Duration, Duration)>>> = Arc::default();
    let o2 = outage_at.clone();
    let base = b.base;
    let rounds = ping_pong(&b, 200, Duration::from_millis(20), move |i| {
        if i == 50 {
            let before = base.elapsed();
            let (status, body) =
                netem::control::request(ctl, "POST", "/links/z/both/outage?duration_ms=1500", "")
                    .unwrap();
            assert_eq!(status, 200, "{body}");
            *o2.lock().unwrap() = Some((before, base.elapsed()));
        }
    })
    .await;
    // The outage began somewhere between `before` and `o` (the request's round trip);
    // (o + 20 ms, before + 1500 ms) is certainly inside it.
    let (before, o) = outage_at.lock().unwrap().unwrap();
    let end = before + Duration::from_millis(1500);
    let silent: Vec<&Round> = rounds
        .iter()
        .filter(|r| {
            (r.pong_recv > o + Duration::from_millis(20) && r.pong_recv < end)
                || (r.ping_recv > o + Duration::from_millis(20) && r.ping_recv < end)
        })
        .collect();
    assert!(
        silent.is_empty(),
        "traffic crossed during the outage: {silent:?}"
    );
    let rtt = |r: &Round| ms(r.pong_recv - r.ping_sent);
    let ahead: Vec<f64> = rounds
        .iter()
        .filter(|r| r.pong_recv < before)
        .map(rtt)
        .collect();
    let after: Vec<f64> = rounds
        .iter()
        .filter(|r| r.ping_sent > end + Duration::from_millis(300))
        .map(rtt)
        .collect();
    assert!(
        ahead.len() >= 40,
        "{} rounds before the outage",
        ahead.len()
    );
    assert!(
        after.len() >= 40,
        "traffic did not recover: {} rounds after the outage",
        after.len()
    );
    // Back to the profile's 20 ms round trip: never under it, the median within the
    // same bound as before the outage, and no more than one trip's lateness above
    // where it was (CI saw 24 ms before and 30 ms after on a host busy with other
    // work; a relay still draining a backlog is hundreds of ms late).
    let (m_ahead, m_after) = (median(&ahead), median(&after));
    eprintln!("median round trip {m_ahead:.3} ms before the outage, {m_after:.3} ms after");
    assert!(
        after.iter().all(|r| *r >= 19.0),
        "round trips under the profile's 20 ms after the outage: {after:?}"
    );
    assert!(
        m_ahead <= 20.0 + 2.0 * MEDIAN_LATE_MS,
        "median round trip before the outage {m_ahead:.3} ms: {ahead:?}"
    );
    assert!(
        m_after <= 20.0 + 2.0 * MEDIAN_LATE_MS && m_after - m_ahead < MEDIAN_LATE_MS,
        "median round trip {m_after:.3} ms after the outage, {m_ahead:.3} ms before: {after:?}"
    );
    let during = rounds
        .iter()
        .filter(|r| r.ping_sent > o && r.ping_sent < end)
        .count();
    match proto {
        // TCP holds the stream: every ping is answered, those sent during the outage late.
        Proto::Tcp => assert_eq!(rounds.len(), 200, "TCP lost pings"),
        // UDP drops datagrams sent into the outage.
        Proto::Udp => assert!(
            during <= 2,
            "{during} pings sent during the UDP outage were answered"
        ),
    }
    let s = b.relay.handle().stats();
    if proto == Proto::Udp {
        assert!(
            s.links[0].forward.drops_outage >= 50,
            "{:?}",
            s.links[0].forward
        );
    }
}

#[test]
fn zenoh_tcp_outage_silences_link_and_traffic_recovers() {
    serial(outage_recovers(Proto::Tcp));
}

#[test]
fn zenoh_udp_outage_silences_link_and_traffic_recovers() {
    serial(outage_recovers(Proto::Udp));
}
