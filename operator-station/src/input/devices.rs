//! The devices themselves: gilrs's events of the first wheel or gamepad
//! connected, or a recorded sequence played back instead, each written to
//! `--record-input` where asked.

use std::path::Path;
use std::time::{Duration, Instant, SystemTime};

use gilrs::{EventType, GamepadId, Gilrs};

use super::replay::{Recorder, Replay, ReplayError, TimedEvent};
use super::{DeviceName, InputEvent};

/// Where device events come from.
#[derive(Debug)]
pub struct Devices {
    gilrs: Option<Gilrs>,
    /// The device followed (the first connected).
    followed: Option<GamepadId>,
    replay: Option<Replay>,
    recorder: Option<Recorder>,
}

impl Devices {
    /// Opens gilrs, or takes `replay` instead of the real devices; records
    /// to `record` where given.
    pub fn open(replay: Option<Replay>, record: Option<&Path>) -> Result<Self, ReplayError> {
        let gilrs = if replay.is_some() {
            None
        } else {
            match Gilrs::new() {
                Ok(gilrs) => Some(gilrs),
                Err(e) => {
                    tracing::warn!("no wheel or gamepad support here ({e}); the keyboard drives");
                    None
                }
            }
        };
        Ok(Self {
            gilrs,
            followed: None,
            replay,
            recorder: record.map(Recorder::create).transpose()?,
        })
    }

    /// The events since the last call, each with when it happened (a
    /// device's own time stamp; a replayed event's time in the replay);
    /// `now` is the station's clock and `since` when the station first held
    /// control, a replay's and a recording's time 0 (None: not yet; a
    /// recording writes what comes before at 0).
    pub fn poll(&mut self, now: f64, since: Option<f64>) -> Vec<(InputEvent, Instant)> {
        let mut events = Vec::new();
        let polled = Instant::now();
        if let (Some(replay), Some(since)) = (&mut self.replay, since) {
            events.extend(replay.due(now - since).iter().map(|e| {
                let late = Duration::try_from_secs_f64(now - since - e.t).unwrap_or_default();
                (e.event, polled.checked_sub(late).unwrap_or(polled))
            }));
        }
        if let Some(gilrs) = &mut self.gilrs {
            while let Some(event) = gilrs.next_event() {
                if self.followed.is_none() && event.event == EventType::Connected {
                    self.followed = Some(event.id);
                }
                if self.followed != Some(event.id) {
                    continue;
                }
                if let Some(e) = from_gilrs(gilrs, event.id, event.event) {
                    let age = SystemTime::now()
                        .duration_since(event.time)
                        .unwrap_or_default();
                    events.push((e, polled.checked_sub(age).unwrap_or(polled)));
                }
                if event.event == EventType::Disconnected {
                    self.followed = None;
                }
            }
        }
        if let Some(recorder) = &mut self.recorder {
            let t = since.map_or(0.0, |since| (now - since).max(0.0));
            for &(event, _) in &events {
                if let Err(e) = recorder.write(TimedEvent { t, event }) {
                    tracing::error!("{e}; input recording stopped");
                    self.recorder = None;
                    break;
                }
            }
        }
        events
    }
}

/// gilrs's event in the station's terms; None for what drives nothing.
fn from_gilrs(gilrs: &Gilrs, id: GamepadId, event: EventType) -> Option<InputEvent> {
    Some(match event {
        EventType::Connected => InputEvent::Connected {
            device: DeviceName::new(gilrs.gamepad(id).name()),
        },
        EventType::Disconnected => InputEvent::Disconnected,
        EventType::AxisChanged(axis, value, code) => InputEvent::Axis {
            axis,
            code: code.into_u32(),
            value,
        },
        EventType::ButtonChanged(button, value, code) => InputEvent::Button {
            button,
            code: code.into_u32(),
            value,
        },
        _ => return None,
    })
}
