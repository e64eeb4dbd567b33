//! The command aligner (paper §II): the vehicle's own state history, the
//! measured loop delay of each command, its rejection or its pairing with
//! the state it responds to, and the predictor's input.
//!
//! No clock synchronisation: a command's loop delay is
//! t_d = now − echo.vehicle_stamp, both on the vehicle's clock. The
//! station's own stamp ([`Command::station_stamp`]) is never looked at.
//!
//! Checks, in this order:
//! 1. seq, per station and lease ([`Aligner::start_lease`] forgets the
//!    station's): equal to the last new one → [`Rejection::Duplicate`];
//!    below it → [`Rejection::OutOfOrder`]; more than [`MAX_SEQ_JUMP`] above
//!    it → [`Rejection::SeqJump`], and not remembered. A new seq is
//!    remembered even when a later check rejects the command, so an older
//!    command arriving after it is still out of order.
//! 2. no echo → [`Rejection::NoEcho`]; echo after `now` →
//!    [`Rejection::FutureEcho`].
//! 3. t_d above [`AlignerConfig::max_delay`] → [`Rejection::Stale`].
//! 4. echo outside the recorded history → [`Rejection::UnknownEcho`].

use std::collections::{HashMap, VecDeque};
use std::time::Duration;

use protocol::{Command, Id, VehicleStamp};

use crate::history::{CommandInput, HistorySample, PredictorInput, StateSample};
use crate::{PlanarState, lerp_state};

/// The furthest a station's seq may move on in one command: 50 s of
/// commands at 20 Hz lost in a row, ten times the lease timeout. A command
/// further ahead is refused and does not move the station's seq, so a
/// forged seq near `u64::MAX` cannot lock the station out.
pub const MAX_SEQ_JUMP: u64 = 1_000;

/// How the aligner works.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlignerConfig {
    /// Longest loop delay accepted (default 1.5 s).
    pub max_delay: Duration,
    /// How much state history is kept behind the newest sample (default 10 s).
    pub history: Duration,
    /// Steps T_h of the predictor's history (default 20: 21 samples, eq. 1).
    pub predictor_steps: usize,
    /// Spacing of the predictor's history (default 0.1 s: 10 Hz).
    pub predictor_step: Duration,
}

impl Default for AlignerConfig {
    fn default() -> Self {
        Self {
            max_delay: Duration::from_millis(1500),
            history: Duration::from_secs(10),
            predictor_steps: 20,
            predictor_step: Duration::from_millis(100),
        }
    }
}

/// Why a state could not be recorded.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum HistoryError {
    /// Stamps must increase strictly.
    #[error("state stamp {stamp:?} is not after the newest recorded one, {newest:?}")]
    NotAfterNewest {
        /// The stamp offered.
        stamp: VehicleStamp,
        /// The newest recorded stamp.
        newest: VehicleStamp,
    },
    /// A value is NaN or infinite.
    #[error("state at {0:?} holds a value that is not finite")]
    NotFinite(VehicleStamp),
}

/// Why a command was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Rejection {
    /// Its loop delay is above the limit.
    #[error("stale: loop delay {delay:?} is above {limit:?}")]
    Stale {
        /// The measured loop delay.
        delay: Duration,
        /// The configured limit.
        limit: Duration,
    },
    /// The station's last new seq again.
    #[error("duplicate seq {seq} from station {station}")]
    Duplicate {
        /// The station.
        station: Id,
        /// The repeated seq.
        seq: u64,
    },
    /// Older than the station's last new seq.
    #[error("seq {seq} from station {station} is older than {last}")]
    OutOfOrder {
        /// The station.
        station: Id,
        /// The command's seq.
        seq: u64,
        /// The station's newest seq.
        last: u64,
    },
    /// Further ahead of the station's last new seq than [`MAX_SEQ_JUMP`].
    #[error("seq {seq} from station {station} jumps more than {MAX_SEQ_JUMP} past {last}")]
    SeqJump {
        /// The station.
        station: Id,
        /// The command's seq.
        seq: u64,
        /// The station's newest seq.
        last: u64,
    },
    /// The station had shown nothing yet.
    #[error("no echo: the station had not shown a state yet")]
    NoEcho,
    /// The echoed stamp is later than now on the vehicle's clock.
    #[error("echo {echo:?} is after now, {now:?}")]
    FutureEcho {
        /// The echoed stamp.
        echo: VehicleStamp,
        /// Now.
        now: VehicleStamp,
    },
    /// The echoed stamp lies outside the recorded state history.
    #[error("echo {0:?} lies outside the recorded state history")]
    UnknownEcho(VehicleStamp),
}

/// The kind of a [`Rejection`], for counting.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RejectionKind {
    /// [`Rejection::Stale`].
    Stale,
    /// [`Rejection::Duplicate`].
    Duplicate,
    /// [`Rejection::OutOfOrder`].
    OutOfOrder,
    /// [`Rejection::SeqJump`].
    SeqJump,
    /// [`Rejection::NoEcho`].
    NoEcho,
    /// [`Rejection::FutureEcho`].
    FutureEcho,
    /// [`Rejection::UnknownEcho`].
    UnknownEcho,
}

impl Rejection {
    /// What kind of rejection this is.
    pub fn kind(&self) -> RejectionKind {
        match self {
            Self::Stale { .. } => RejectionKind::Stale,
            Self::Duplicate { .. } => RejectionKind::Duplicate,
            Self::OutOfOrder { .. } => RejectionKind::OutOfOrder,
            Self::SeqJump { .. } => RejectionKind::SeqJump,
            Self::NoEcho => RejectionKind::NoEcho,
            Self::FutureEcho { .. } => RejectionKind::FutureEcho,
            Self::UnknownEcho(_) => RejectionKind::UnknownEcho,
        }
    }
}

/// Rejections counted by kind.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RejectionCounts {
    counts: HashMap<RejectionKind, u64>,
}

impl RejectionCounts {
    /// How many rejections of `kind` there were.
    pub fn get(&self, kind: RejectionKind) -> u64 {
        self.counts.get(&kind).copied().unwrap_or(0)
    }

    /// All rejections together.
    pub fn total(&self) -> u64 {
        self.counts.values().sum()
    }

    fn add(&mut self, kind: RejectionKind) {
        *self.counts.entry(kind).or_insert(0) += 1;
    }
}

/// An accepted command, paired with the state it responds to.
#[derive(Debug, Clone, PartialEq)]
pub struct AlignedCommand {
    /// Who sent it.
    pub station_id: Id,
    /// Its seq.
    pub seq: u64,
    /// Steering, throttle and brake as the operator gave them.
    pub input: CommandInput,
    /// The emergency stop was pressed.
    pub e_stop: bool,
    /// The dead-man switch was held.
    pub deadman: bool,
    /// The measured loop delay t_d = received − anchor.stamp.
    pub delay: Duration,
    /// When it was received, on the vehicle's clock.
    pub received: VehicleStamp,
    /// The state s(t − t_d) it responds to (interpolated from the history;
    /// its stamp is the echoed one), in the world frame.
    pub anchor: StateSample,
}

/// An accepted command's input, filed under the state it responds to.
#[derive(Debug, Clone, Copy, PartialEq)]
struct CommandRecord {
    anchor: VehicleStamp,
    input: CommandInput,
}

/// The command aligner.
#[derive(Debug, Clone)]
pub struct Aligner {
    config: AlignerConfig,
    states: VecDeque<StateSample>,
    commands: VecDeque<CommandRecord>,
    last_seq: HashMap<Id, u64>,
    rejections: RejectionCounts,
}

impl Aligner {
    /// An aligner with an empty history.
    pub fn new(config: AlignerConfig) -> Self {
        Self {
            config,
            states: VecDeque::new(),
            commands: VecDeque::new(),
            last_seq: HashMap::new(),
            rejections: RejectionCounts::default(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &AlignerConfig {
        &self.config
    }

    /// Records the vehicle's state; drops what is older than the history span.
    pub fn record_state(&mut self, sample: StateSample) -> Result<(), HistoryError> {
        if !sample.world.is_finite() {
            return Err(HistoryError::NotFinite(sample.stamp));
        }
        if let Some(newest) = self.states.back()
            && sample.stamp <= newest.stamp
        {
            return Err(HistoryError::NotAfterNewest {
                stamp: sample.stamp,
                newest: newest.stamp,
            });
        }
        self.states.push_back(sample);
        let cutoff = sample
            .stamp
            .as_nanos()
            .saturating_sub(duration_nanos(self.config.history));
        while self
            .states
            .front()
            .is_some_and(|s| s.stamp.as_nanos() < cutoff)
        {
            self.states.pop_front();
        }
        // Keep the newest command from before the cutoff: it is still in
        // force at the cutoff.
        while self
            .commands
            .get(1)
            .is_some_and(|c| c.anchor.as_nanos() <= cutoff)
        {
            self.commands.pop_front();
        }
        Ok(())
    }

    /// Forgets the recorded states and commands (the car was moved): a
    /// command is then paired only with a state recorded after this.
    pub fn clear_history(&mut self) {
        self.states.clear();
        self.commands.clear();
    }

    /// The newest recorded state.
    pub fn newest_state(&self) -> Option<&StateSample> {
        self.states.back()
    }

    /// The recorded history, oldest first.
    pub fn states(&self) -> impl Iterator<Item = &StateSample> {
        self.states.iter()
    }

    /// The world state at `stamp`, interpolated between recorded samples;
    /// `None` outside the history.
    pub fn state_at(&self, stamp: VehicleStamp) -> Option<PlanarState> {
        let first = self.states.front()?;
        let last = self.states.back()?;
        if stamp < first.stamp || stamp > last.stamp {
            return None;
        }
        Some(self.state_at_clamped(stamp))
    }

    /// As [`Self::state_at`], holding the oldest (newest) state before
    /// (after) the history; the origin at rest if there is no history.
    fn state_at_clamped(&self, stamp: VehicleStamp) -> PlanarState {
        let after = self.states.partition_point(|s| s.stamp < stamp);
        match (
            after.checked_sub(1).and_then(|i| self.states.get(i)),
            self.states.get(after),
        ) {
            (Some(a), Some(b)) => {
                let span = (b.stamp.as_nanos() - a.stamp.as_nanos()) as f64;
                let f = (stamp.as_nanos() - a.stamp.as_nanos()) as f64 / span;
                lerp_state(&a.world, &b.world, f)
            }
            (Some(only), None) | (None, Some(only)) => only.world,
            (None, None) => PlanarState {
                x: 0.0,
                y: 0.0,
                yaw: 0.0,
                speed: 0.0,
            },
        }
    }

    /// The rejections so far, by kind.
    pub fn rejections(&self) -> &RejectionCounts {
        &self.rejections
    }

    /// A new lease for `station`: its seq starts afresh.
    pub fn start_lease(&mut self, station: &Id) {
        self.last_seq.remove(station);
    }

    /// Checks a received command, measures its loop delay and pairs it with
    /// the state it responds to. `now` is when it was received.
    pub fn on_command(
        &mut self,
        command: &Command,
        now: VehicleStamp,
    ) -> Result<AlignedCommand, Rejection> {
        let result = self.align(command, now);
        if let Err(rejection) = &result {
            self.rejections.add(rejection.kind());
        }
        result
    }

    fn align(&mut self, command: &Command, now: VehicleStamp) -> Result<AlignedCommand, Rejection> {
        match self.last_seq.get(&command.station_id) {
            Some(&last) if command.seq == last => {
                return Err(Rejection::Duplicate {
                    station: command.station_id.clone(),
                    seq: command.seq,
                });
            }
            Some(&last) if command.seq < last => {
                return Err(Rejection::OutOfOrder {
                    station: command.station_id.clone(),
                    seq: command.seq,
                    last,
                });
            }
            Some(&last) if command.seq - last > MAX_SEQ_JUMP => {
                return Err(Rejection::SeqJump {
                    station: command.station_id.clone(),
                    seq: command.seq,
                    last,
                });
            }
            _ => {
                self.last_seq
                    .insert(command.station_id.clone(), command.seq);
            }
        }
        let echo = command.echo.ok_or(Rejection::NoEcho)?;
        let delay = now
            .checked_since(echo.vehicle_stamp)
            .ok_or(Rejection::FutureEcho {
                echo: echo.vehicle_stamp,
                now,
            })?;
        if delay > self.config.max_delay {
            return Err(Rejection::Stale {
                delay,
                limit: self.config.max_delay,
            });
        }
        let world = self
            .state_at(echo.vehicle_stamp)
            .ok_or(Rejection::UnknownEcho(echo.vehicle_stamp))?;
        let input = CommandInput {
            steering: command.steering,
            throttle: command.throttle,
            brake: command.brake,
            reverse: command.reverse,
        };
        let at = self
            .commands
            .partition_point(|c| c.anchor <= echo.vehicle_stamp);
        self.commands.insert(
            at,
            CommandRecord {
                anchor: echo.vehicle_stamp,
                input,
            },
        );
        Ok(AlignedCommand {
            station_id: command.station_id.clone(),
            seq: command.seq,
            input,
            e_stop: command.e_stop,
            deadman: command.deadman,
            delay,
            received: now,
            anchor: StateSample {
                stamp: echo.vehicle_stamp,
                world,
            },
        })
    }

    /// The predictor's input for `aligned` (eq. 1–2): `predictor_steps + 1`
    /// samples `predictor_step` apart, oldest first, the last at the anchor
    /// (t = 0). States are interpolated from the history and expressed in the
    /// anchor frame, so the last one is (0, 0, 0, v). Each sample carries the
    /// command that responded to it: the newest accepted command whose echo
    /// is not after the sample (`None` before the first). Before the oldest
    /// recorded state (only in the first seconds after start) the oldest is
    /// held.
    pub fn predictor_input(&self, aligned: &AlignedCommand) -> PredictorInput {
        let anchor = aligned.anchor;
        let step = duration_nanos(self.config.predictor_step);
        let steps = self.config.predictor_steps;
        let samples = (0..=steps)
            .map(|k| {
                let back = step.saturating_mul((steps - k) as u64);
                let stamp = VehicleStamp::from_nanos(anchor.stamp.as_nanos().saturating_sub(back));
                let at = self.commands.partition_point(|c| c.anchor <= stamp);
                HistorySample {
                    t: -(back as f64) * 1e-9,
                    state: self.state_at_clamped(stamp).in_frame_of(&anchor.world),
                    command: at
                        .checked_sub(1)
                        .and_then(|i| self.commands.get(i))
                        .map(|c| c.input),
                }
            })
            .collect();
        PredictorInput { anchor, samples }
    }
}

fn duration_nanos(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::{Echo, StationStamp};

    const MS: u64 = 1_000_000;

    fn stamp_ms(ms: u64) -> VehicleStamp {
        VehicleStamp::from_nanos(ms * MS)
    }

    /// Northbound at 5 m/s from the origin.
    fn north(stamp: VehicleStamp) -> StateSample {
        let t = stamp.as_nanos() as f64 * 1e-9;
        StateSample {
            stamp,
            world: PlanarState {
                x: 0.0,
                y: 5.0 * t,
                yaw: std::f64::consts::FRAC_PI_2,
                speed: 5.0,
            },
        }
    }

    fn command(station: &str, seq: u64, echo: Option<VehicleStamp>, steering: f64) -> Command {
        Command {
            station_id: Id::new(station).unwrap(),
            seq,
            station_stamp: StationStamp::from_nanos(seq * 50 * MS),
            steering,
            throttle: 0.2,
            brake: 0.0,
            echo: echo.map(|vehicle_stamp| Echo {
                vehicle_stamp,
                held: Duration::from_millis(10),
            }),
            e_stop: false,
            deadman: true,
            lease: None,
            reverse: false,
        }
    }

    fn recorded(from_ms: u64, to_ms: u64, every_ms: u64) -> Aligner {
        let mut aligner = Aligner::new(AlignerConfig::default());
        for ms in (from_ms..=to_ms).step_by(every_ms as usize) {
            aligner.record_state(north(stamp_ms(ms))).unwrap();
        }
        aligner
    }

    #[test]
    fn each_rejection_is_counted_with_its_reason() {
        let mut aligner = recorded(0, 3000, 20);
        let now = stamp_ms(3000);
        let kind = |r: Result<AlignedCommand, Rejection>| r.map(|_| ()).map_err(|e| e.kind());
        let ok = aligner
            .on_command(&command("s1", 5, Some(stamp_ms(2600)), 0.1), now)
            .unwrap();
        assert_eq!(ok.delay, Duration::from_millis(400));
        assert_eq!(ok.anchor, north(stamp_ms(2600)));
        let mut check = |cmd: Command, want: RejectionKind| {
            assert_eq!(kind(aligner.on_command(&cmd, now)), Err(want));
        };
        check(
            command("s1", 5, Some(stamp_ms(2700)), 0.1),
            RejectionKind::Duplicate,
        );
        check(
            command("s1", 4, Some(stamp_ms(2700)), 0.1),
            RejectionKind::OutOfOrder,
        );
        check(command("s1", 6, None, 0.1), RejectionKind::NoEcho);
        check(
            command("s1", 7, Some(stamp_ms(3001)), 0.1),
            RejectionKind::FutureEcho,
        );
        check(
            command("s1", 8, Some(stamp_ms(1499)), 0.1),
            RejectionKind::Stale,
        );
        // The stale command's seq still counts: 7 is now out of order.
        check(
            command("s1", 7, Some(stamp_ms(2900)), 0.1),
            RejectionKind::OutOfOrder,
        );
        // seq is per station.
        assert!(
            aligner
                .on_command(&command("s2", 1, Some(stamp_ms(2900)), 0.1), now)
                .is_ok()
        );
        // Exactly at the limit is accepted.
        assert!(
            aligner
                .on_command(&command("s1", 9, Some(stamp_ms(1500)), 0.1), now)
                .is_ok()
        );
        let counts = aligner.rejections();
        for k in [
            RejectionKind::Duplicate,
            RejectionKind::NoEcho,
            RejectionKind::FutureEcho,
            RejectionKind::Stale,
        ] {
            assert_eq!(counts.get(k), 1, "{k:?}");
        }
        assert_eq!(counts.get(RejectionKind::OutOfOrder), 2);
        assert_eq!(counts.get(RejectionKind::UnknownEcho), 0);
        assert_eq!(counts.total(), 6);
    }

    #[test]
    fn an_echo_outside_the_history_is_unknown() {
        let mut aligner = Aligner::new(AlignerConfig {
            max_delay: Duration::from_secs(5),
            ..AlignerConfig::default()
        });
        for ms in (1000..=3000).step_by(20) {
            aligner.record_state(north(stamp_ms(ms))).unwrap();
        }
        // Before the oldest state, and after the newest (not recorded yet).
        for (seq, echo) in [(1, 900), (2, 3010)] {
            let result = aligner.on_command(
                &command("s", seq, Some(stamp_ms(echo)), 0.0),
                stamp_ms(3020),
            );
            assert_eq!(
                result.map_err(|e| e.kind()).err(),
                Some(RejectionKind::UnknownEcho)
            );
        }
        assert_eq!(aligner.rejections().get(RejectionKind::UnknownEcho), 2);
    }

    #[test]
    fn history_is_bounded_and_monotonic() {
        let mut aligner = recorded(0, 15_000, 50);
        let oldest = aligner.states().next().unwrap().stamp;
        assert_eq!(oldest, stamp_ms(5000));
        assert_eq!(
            aligner.record_state(north(stamp_ms(15_000))),
            Err(HistoryError::NotAfterNewest {
                stamp: stamp_ms(15_000),
                newest: stamp_ms(15_000)
            })
        );
        let mut bad = north(stamp_ms(16_000));
        bad.world.x = f64::NAN;
        assert_eq!(
            aligner.record_state(bad),
            Err(HistoryError::NotFinite(stamp_ms(16_000)))
        );
        // Interpolated between samples, heading the short way across ±π.
        let mut wrap = Aligner::new(AlignerConfig::default());
        for (ms, yaw) in [(0, 3.1), (100, -3.1)] {
            let world = PlanarState {
                x: 0.0,
                y: 0.0,
                yaw,
                speed: 1.0,
            };
            wrap.record_state(StateSample {
                stamp: stamp_ms(ms),
                world,
            })
            .unwrap();
        }
        let mid = wrap.state_at(stamp_ms(50)).unwrap();
        assert!(
            (mid.yaw.abs() - std::f64::consts::PI).abs() < 1e-9,
            "{mid:?}"
        );
        assert_eq!(wrap.state_at(stamp_ms(101)), None);
    }

    #[test]
    fn the_predictor_input_pairs_each_state_with_its_command() {
        // States every 20 ms from 1.0 s; commands answer the states every
        // 50 ms from 3.0 s, steering = echo in seconds / 10.
        let mut aligner = recorded(1000, 4400, 20);
        let mut last = None;
        for (seq, echo_ms) in (3000..=4000).step_by(50).enumerate() {
            let steering = echo_ms as f64 / 10_000.0;
            let cmd = command("s", seq as u64, Some(stamp_ms(echo_ms)), steering);
            last = Some(aligner.on_command(&cmd, stamp_ms(echo_ms + 400)).unwrap());
        }
        let aligned = last.unwrap();
        assert_eq!(aligned.delay, Duration::from_millis(400));
        let input = aligner.predictor_input(&aligned);
        assert_eq!(input.anchor, north(stamp_ms(4000)));
        assert_eq!(input.samples.len(), 21);
        for (k, sample) in input.samples.iter().enumerate() {
            let t = -0.1 * (20 - k) as f64;
            assert!((sample.t - t).abs() < 1e-12);
            // Behind the anchor on its own x axis, in the anchor frame.
            assert!((sample.state.x - 5.0 * t).abs() < 1e-9, "{sample:?}");
            assert!(sample.state.y.abs() < 1e-9 && sample.state.yaw.abs() < 1e-12);
            let echo_s = 4.0 + t;
            match sample.command {
                Some(c) => assert!((c.steering - echo_s / 10.0).abs() < 1e-9, "{k}: {c:?}"),
                None => assert!(echo_s < 3.0 - 1e-9, "{k}: no command at {echo_s}"),
            }
        }
        assert!(input.samples[9].command.is_none() && input.samples[10].command.is_some());
        // Before the oldest state (2 s back from an anchor at 1.5 s) the
        // oldest is held.
        let early = AlignedCommand {
            anchor: north(stamp_ms(1500)),
            ..aligned
        };
        let input = aligner.predictor_input(&early);
        assert_eq!(input.samples[0].t, -2.0);
        for sample in &input.samples[..=15] {
            assert!((sample.state.x + 2.5).abs() < 1e-9, "{sample:?}");
        }
        assert!(
            (input.samples[16].state.x + 2.0).abs() < 1e-9,
            "{:?}",
            input.samples[16]
        );
    }

    /// A delay line: the vehicle records and publishes its state every 50 ms;
    /// the station, its clock `offset_ns` ahead and its ticks 13 ms out of
    /// phase, samples a command every 50 ms echoing the newest state it has
    /// received; states and commands travel with the delays `up` and `down`
    /// (ns, by send time). Returns, per accepted command, (measured t_d,
    /// injected round trip, held), all ns, and the aligner.
    fn delay_line(
        up: impl Fn(u64) -> u64,
        down: impl Fn(u64) -> u64,
        offset_ns: u64,
    ) -> (Vec<(u64, u64, u64)>, Aligner, Vec<StationStamp>) {
        let period = 50 * MS;
        let ticks = 400u64;
        // (arrival at the station, vehicle stamp).
        let states: Vec<(u64, u64)> = (0..ticks)
            .map(|i| (i * period + up(i * period), i * period))
            .collect();
        // Commands: (arrival at the vehicle, command, injected round trip).
        let mut commands = Vec::new();
        for j in 0..ticks {
            let sampled = j * period + 13 * MS;
            let station_now = sampled + offset_ns;
            let shown = states
                .iter()
                .filter(|(arrival, _)| *arrival <= sampled)
                .max_by_key(|(_, stamp)| *stamp);
            let echo = shown.map(|(arrival, stamp)| Echo {
                vehicle_stamp: VehicleStamp::from_nanos(*stamp),
                // Station clock minus station clock: the offset cancels.
                held: Duration::from_nanos(station_now - (arrival + offset_ns)),
            });
            let injected = shown.map_or(0, |(_, stamp)| up(*stamp) + down(sampled));
            let cmd = Command {
                station_id: Id::new("station").unwrap(),
                seq: j,
                station_stamp: StationStamp::from_nanos(station_now),
                steering: 0.0,
                throttle: 0.0,
                brake: 0.0,
                echo,
                e_stop: false,
                deadman: true,
                lease: None,
                reverse: false,
            };
            commands.push((sampled + down(sampled), cmd, injected));
        }
        commands.sort_by_key(|(arrival, ..)| *arrival);
        let mut aligner = Aligner::new(AlignerConfig::default());
        let mut next_state = 0u64;
        let mut out = Vec::new();
        let mut station_stamps = Vec::new();
        for (arrival, cmd, injected) in commands {
            while next_state < ticks && next_state * period <= arrival {
                aligner
                    .record_state(north(VehicleStamp::from_nanos(next_state * period)))
                    .unwrap();
                next_state += 1;
            }
            station_stamps.push(cmd.station_stamp);
            if let Ok(aligned) = aligner.on_command(&cmd, VehicleStamp::from_nanos(arrival)) {
                let held = cmd.echo.map_or(0, |e| e.held.as_nanos() as u64);
                out.push((aligned.delay.as_nanos() as u64, injected, held));
            }
        }
        (out, aligner, station_stamps)
    }

    /// Checks t_d = round trip + hold exactly, and the hold below `bound_ms`.
    fn check_measurements(name: &str, measured: &[(u64, u64, u64)], bound_ms: u64) {
        assert!(measured.len() > 350, "{name}: {} accepted", measured.len());
        let mut worst = 0;
        for &(td, injected, held) in measured {
            // Exactly the round trip plus the station's hold...
            assert_eq!(td, injected + held, "{name}");
            // ... which is less than the gap between two states' arrivals.
            assert!(td - injected < bound_ms * MS, "{name}: {td} vs {injected}");
            worst = worst.max(td - injected);
        }
        let within = measured
            .iter()
            .filter(|(td, inj, _)| td - inj < 50 * MS)
            .count();
        println!(
            "{name}: {} commands, t_d − injected round trip: max {:.1} ms, {:.1} % below 50 ms",
            measured.len(),
            worst as f64 / MS as f64,
            100.0 * within as f64 / measured.len() as f64
        );
    }

    #[test]
    fn measured_delay_is_the_injected_round_trip_under_constant_delay() {
        let (measured, aligner, _) = delay_line(|_| 180 * MS, |_| 220 * MS, 7_000_000_000);
        // States arrive every 50 ms, so the hold is below one period.
        check_measurements("constant 180 + 220 ms", &measured, 50);
        // Only the commands sent before any state arrived are rejected.
        assert_eq!(
            aligner.rejections().total(),
            aligner.rejections().get(RejectionKind::NoEcho)
        );
        assert!(aligner.rejections().get(RejectionKind::NoEcho) >= 3);
    }

    #[test]
    fn measured_delay_is_the_injected_round_trip_under_variable_delay() {
        // 180–550 ms per direction, slow swing plus ±20 ms seeded jitter.
        let delay = |phase: f64, seed: u64| {
            move |sent: u64| {
                let t = sent as f64 * 1e-9;
                let mut x = sent ^ seed;
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                let jitter = (x % 41) as f64 - 20.0;
                let ms = 365.0 + 165.0 * (std::f64::consts::TAU * t / 7.0 + phase).sin() + jitter;
                (ms * MS as f64) as u64
            }
        };
        let (offset, plain, stamps) =
            delay_line(delay(0.0, 0x9e37), delay(1.3, 0x79b9), 7_000_000_000);
        let (no_offset, _, stamps_0) = delay_line(delay(0.0, 0x9e37), delay(1.3, 0x79b9), 0);
        // Jitter bunches the states' arrivals: gaps up to 50 + 40 (jitter)
        // + 7.4 (swing) ms, so the hold stays below 100 ms.
        check_measurements("variable 180-550 ms", &offset, 100);
        // The station's clock offset changes its stamps and nothing else.
        assert_eq!(offset, no_offset);
        assert_ne!(stamps, stamps_0);
        let rejections = plain.rejections();
        println!("variable delay rejections: {rejections:?}");
        assert_eq!(
            rejections.total(),
            rejections.get(RejectionKind::NoEcho) + rejections.get(RejectionKind::OutOfOrder)
        );
    }

    #[test]
    fn a_seq_far_ahead_is_refused_and_not_adopted_and_a_lease_starts_afresh() {
        let mut aligner = Aligner::new(AlignerConfig::default());
        for k in 0..=40 {
            aligner
                .record_state(StateSample {
                    stamp: stamp_ms(1000 + 50 * k),
                    world: PlanarState {
                        x: 0.0,
                        y: 0.0,
                        yaw: 0.0,
                        speed: 0.0,
                    },
                })
                .unwrap();
        }
        let now = stamp_ms(3000);
        let echo = Some(stamp_ms(2500));
        aligner
            .on_command(&command("s", 5, echo, 0.0), now)
            .unwrap();
        let mut forged = command("s", 7, echo, 0.0);
        forged.seq = u64::MAX;
        let jump = aligner.on_command(&forged, now);
        assert_eq!(jump.unwrap_err().kind(), RejectionKind::SeqJump);
        // Not adopted: the station's next command still counts.
        aligner
            .on_command(&command("s", 6, echo, 0.0), now)
            .unwrap();
        // A new lease forgets the old seq: starting low again is fine.
        aligner.start_lease(&Id::new("s").unwrap());
        aligner
            .on_command(&command("s", 1, echo, 0.0), now)
            .unwrap();
    }
}
