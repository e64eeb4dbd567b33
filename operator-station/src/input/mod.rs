//! What a person drives with: a wheel with pedals or a gamepad through
//! gilrs, with a mapping file ([`mapping`]), or the keyboard, with smoothed
//! steering and throttle ([`keyboard`]). [`Controls`] turns both into the
//! station's driving input and buttons, sans-IO: it is given the events and
//! the time, so a recorded event sequence drives it exactly as a device
//! would ([`replay`]).
//!
//! The device in use is the one that last moved a control out of neutral.
//! A device that disconnects while in use brakes fully, never keeping the
//! last throttle, until it comes back or the keyboard takes over.

pub mod devices;
pub mod keyboard;
pub mod mapping;
pub mod replay;

use gilrs::{Axis, Button};
use serde::{Deserialize, Serialize};
use station_core::operator::DriverInput;
use station_core::station::Buttons;

use keyboard::{Keyboard, Keys};
use mapping::{Mapped, Mapping};

/// One event of an input device, as gilrs reports it (the form recorded by
/// `--record-input` and replayed by `--input-replay`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum InputEvent {
    /// A device was connected (or was there when the station started).
    Connected {
        /// Its name, as far as it fits ([`DEVICE_NAME_BYTES`]).
        #[serde(with = "name")]
        device: DeviceName,
    },
    /// The device went away.
    Disconnected,
    /// An axis moved.
    Axis {
        /// gilrs's name for it (`Unknown` where it has none).
        axis: Axis,
        /// The platform's event code.
        code: u32,
        /// Its raw value.
        value: f32,
    },
    /// A button's value changed (0 ..= 1; analog triggers in between).
    Button {
        /// gilrs's name for it.
        button: Button,
        /// The platform's event code.
        code: u32,
        /// Its value.
        value: f32,
    },
}

/// Bytes of a device's name kept.
pub const DEVICE_NAME_BYTES: usize = 48;

/// A device's name, kept in place so events stay `Copy`.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct DeviceName {
    bytes: [u8; DEVICE_NAME_BYTES],
    len: usize,
}

impl DeviceName {
    /// The name, cut at a character boundary to [`DEVICE_NAME_BYTES`].
    pub fn new(name: &str) -> Self {
        let mut len = name.len().min(DEVICE_NAME_BYTES);
        while !name.is_char_boundary(len) {
            len -= 1;
        }
        let mut bytes = [0; DEVICE_NAME_BYTES];
        bytes[..len].copy_from_slice(&name.as_bytes()[..len]);
        Self { bytes, len }
    }

    /// The name.
    pub fn as_str(&self) -> &str {
        std::str::from_utf8(&self.bytes[..self.len]).unwrap_or("?")
    }
}

impl std::fmt::Debug for DeviceName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.as_str().fmt(f)
    }
}

mod name {
    use serde::{Deserialize, Deserializer, Serializer};

    use super::DeviceName;

    pub(super) fn serialize<S: Serializer>(name: &DeviceName, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(name.as_str())
    }

    pub(super) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<DeviceName, D::Error> {
        Ok(DeviceName::new(&String::deserialize(d)?))
    }
}

/// Which input drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InUse {
    /// The keyboard.
    Keyboard,
    /// The connected device.
    Device,
}

/// The input as the window shows it.
#[derive(Debug, Clone, PartialEq)]
pub struct InputShown {
    /// The device connected, if any.
    pub device: Option<String>,
    /// Which input drives.
    pub in_use: InUse,
    /// What goes out.
    pub input: DriverInput,
    /// The deadman button (true where the mapping has none).
    pub deadman: bool,
    /// Why the car is being braked, when the input itself cannot drive.
    pub notice: Option<String>,
}

/// The person's controls: the keyboard, one device and its mapping.
#[derive(Debug, Clone)]
pub struct Controls {
    mapping: Mapping,
    keyboard: Keyboard,
    device: Option<DeviceName>,
    /// The device's controls as last reported.
    pad: DriverInput,
    deadman: bool,
    pad_e_stop: bool,
    /// The gear keys or button as last seen (each press toggles `reverse`).
    gear_pressed: (bool, bool),
    /// Reverse gear selected.
    reverse: bool,
    in_use: InUse,
    /// The device in use went away: brake until it is back or the keyboard
    /// takes over.
    lost: Option<DeviceName>,
    last_step: Option<f64>,
}

impl Controls {
    /// Controls with `mapping` for the device.
    pub fn new(mapping: Mapping) -> Self {
        Self {
            deadman: !mapping.has_deadman(),
            mapping,
            keyboard: Keyboard::default(),
            device: None,
            pad: DriverInput::default(),
            pad_e_stop: false,
            gear_pressed: (false, false),
            reverse: false,
            in_use: InUse::Keyboard,
            lost: None,
            last_step: None,
        }
    }

    /// Takes a device event.
    pub fn on_event(&mut self, event: &InputEvent) {
        match *event {
            InputEvent::Connected { device } => {
                if !self.mapping.is_for(device.as_str()) {
                    tracing::warn!(
                        "input device {:?} connected; the mapping is for another device, so it is not used",
                        device.as_str()
                    );
                    return;
                }
                tracing::info!("input device {:?} connected", device.as_str());
                self.device = Some(device);
                self.pad = DriverInput::default();
                self.deadman = !self.mapping.has_deadman();
                if self.lost.take().is_some() {
                    self.in_use = InUse::Device;
                }
            }
            InputEvent::Disconnected => {
                let Some(device) = self.device.take() else {
                    return;
                };
                if self.in_use == InUse::Device {
                    tracing::warn!(
                        "input device {:?} disconnected while driving: braking",
                        device.as_str()
                    );
                    self.lost = Some(device);
                }
                self.pad = DriverInput::default();
                self.pad_e_stop = false;
            }
            InputEvent::Axis { .. } | InputEvent::Button { .. } => {
                if self.device.is_none() {
                    return;
                }
                let Some(mapped) = self.mapping.map(event) else {
                    return;
                };
                match mapped {
                    Mapped::Steering(s) => self.pad.steering = s,
                    Mapped::Throttle(t) => self.pad.throttle = t,
                    Mapped::Brake(b) => self.pad.brake = b,
                    Mapped::Deadman(held) => self.deadman = held,
                    Mapped::EStop(pressed) => self.pad_e_stop = pressed,
                    Mapped::Reverse(pressed) => {
                        self.reverse ^= pressed && !self.gear_pressed.1;
                        self.gear_pressed.1 = pressed;
                    }
                }
                if self.pad != DriverInput::default() {
                    self.in_use = InUse::Device;
                }
            }
        }
    }

    /// The input at `now` (seconds) with the keyboard's keys as they are.
    pub fn step(&mut self, now: f64, keys: Keys) -> (DriverInput, Buttons) {
        let dt = self
            .last_step
            .map_or(0.0, |last| (now - last).clamp(0.0, 0.5));
        self.last_step = Some(now);
        let typed = self.keyboard.step(dt, keys);
        if keys.driving() {
            self.in_use = InUse::Keyboard;
            if let Some(device) = self.lost.take() {
                tracing::info!("the keyboard drives now ({:?} is gone)", device.as_str());
            }
        }
        // The pad's button is let go when the pad goes away.
        let e_stop = keys.e_stop || self.pad_e_stop;
        self.reverse ^= keys.reverse && !self.gear_pressed.0;
        self.gear_pressed.0 = keys.reverse;
        let (input, deadman) = match (self.lost.is_some(), self.in_use) {
            (true, _) => (full_brake(), true),
            (false, InUse::Keyboard) => (typed, true),
            (false, InUse::Device) if !self.deadman => (full_brake(), false),
            (false, InUse::Device) => (self.pad, true),
        };
        let input = DriverInput {
            reverse: self.reverse,
            ..input
        };
        (input, Buttons { e_stop, deadman })
    }

    /// What the window shows of the input, after `step` gave `input`.
    pub fn shown(&self, input: DriverInput) -> InputShown {
        let notice = if let Some(device) = &self.lost {
            Some(format!(
                "{} disconnected: braking (drive with the keyboard or reconnect it)",
                device.as_str()
            ))
        } else if self.in_use == InUse::Device && !self.deadman {
            Some("deadman button released: braking".into())
        } else {
            None
        };
        InputShown {
            device: self.device.map(|d| d.as_str().to_owned()),
            in_use: self.in_use,
            input,
            deadman: self.deadman || self.in_use == InUse::Keyboard,
            notice,
        }
    }
}

fn full_brake() -> DriverInput {
    DriverInput {
        steering: 0.0,
        throttle: 0.0,
        brake: 1.0,
        reverse: false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn connected() -> InputEvent {
        InputEvent::Connected {
            device: DeviceName::new("Test Pad"),
        }
    }

    fn trigger(value: f32) -> InputEvent {
        InputEvent::Button {
            button: Button::RightTrigger2,
            code: 9,
            value,
        }
    }

    #[test]
    fn a_device_that_disconnects_mid_drive_brakes_until_the_keyboard_takes_over() {
        let mut controls = Controls::new(Mapping::default());
        controls.on_event(&connected());
        controls.on_event(&trigger(1.0));
        let (input, _) = controls.step(0.0, Keys::default());
        assert_eq!(input.throttle, 1.0);
        assert_eq!(controls.shown(input).in_use, InUse::Device);

        controls.on_event(&InputEvent::Disconnected);
        let (input, buttons) = controls.step(0.05, Keys::default());
        assert_eq!(
            (input.throttle, input.brake),
            (0.0, 1.0),
            "never the last throttle"
        );
        assert!(!buttons.e_stop);
        let shown = controls.shown(input);
        assert!(
            shown
                .notice
                .unwrap()
                .contains("Test Pad disconnected: braking")
        );
        // Still braking a while later: nothing has taken over.
        let (input, _) = controls.step(2.0, Keys::default());
        assert_eq!(input.brake, 1.0);

        let (input, _) = controls.step(
            2.05,
            Keys {
                up: true,
                ..Keys::default()
            },
        );
        assert!(input.brake == 0.0 && input.throttle > 0.0, "{input:?}");
        assert_eq!(controls.shown(input).in_use, InUse::Keyboard);
    }

    #[test]
    fn each_press_of_the_gear_key_or_button_toggles_reverse() {
        let mut controls = Controls::new(Mapping::default());
        let r = Keys {
            reverse: true,
            ..Keys::default()
        };
        assert!(!controls.step(0.0, Keys::default()).0.reverse);
        assert!(controls.step(0.05, r).0.reverse);
        assert!(controls.step(0.10, r).0.reverse, "held: no second toggle");
        assert!(controls.step(0.15, Keys::default()).0.reverse);
        assert!(!controls.step(0.20, r).0.reverse);
        controls.on_event(&connected());
        let west = |value| InputEvent::Button {
            button: Button::West,
            code: 3,
            value,
        };
        controls.on_event(&west(1.0));
        controls.on_event(&west(1.0));
        assert!(controls.step(0.25, Keys::default()).0.reverse);
        controls.on_event(&west(0.0));
        controls.on_event(&west(1.0));
        assert!(!controls.step(0.30, Keys::default()).0.reverse);
    }

    #[test]
    fn a_device_that_comes_back_drives_again() {
        let mut controls = Controls::new(Mapping::default());
        controls.on_event(&connected());
        controls.on_event(&trigger(0.6));
        controls.on_event(&InputEvent::Disconnected);
        controls.on_event(&connected());
        let (input, _) = controls.step(0.0, Keys::default());
        assert_eq!(
            input,
            DriverInput::default(),
            "a fresh device starts neutral"
        );
        controls.on_event(&trigger(0.5));
        let (input, _) = controls.step(0.05, Keys::default());
        assert!(input.throttle > 0.4 && input.brake == 0.0, "{input:?}");
    }

    #[test]
    fn without_the_deadman_held_the_car_brakes() {
        let wheel = r#"
[steering]
axis = "LeftStickX"
[throttle]
button = "RightTrigger2"
[brake]
button = "LeftTrigger2"
[buttons]
deadman = "South"
"#;
        let mut controls = Controls::new(Mapping::parse(wheel, "test").unwrap());
        controls.on_event(&connected());
        controls.on_event(&trigger(1.0));
        let (input, buttons) = controls.step(0.0, Keys::default());
        assert_eq!(
            (input.throttle, input.brake, buttons.deadman),
            (0.0, 1.0, false)
        );
        let south = |value| InputEvent::Button {
            button: Button::South,
            code: 1,
            value,
        };
        controls.on_event(&south(1.0));
        let (input, buttons) = controls.step(0.05, Keys::default());
        assert_eq!((input.throttle, buttons.deadman), (1.0, true));
        controls.on_event(&south(0.0));
        let (input, _) = controls.step(0.1, Keys::default());
        assert_eq!(input.brake, 1.0);
        assert!(controls.shown(input).notice.unwrap().contains("deadman"));
    }

    #[test]
    fn events_of_a_device_the_mapping_is_not_for_are_ignored() {
        let wheel = "device = \"G27\"\n[steering]\naxis = \"LeftStickX\"\n[throttle]\naxis = \"RightZ\"\n[brake]\naxis = \"LeftZ\"\n";
        let mut controls = Controls::new(Mapping::parse(wheel, "test").unwrap());
        controls.on_event(&connected());
        controls.on_event(&InputEvent::Axis {
            axis: Axis::RightZ,
            code: 2,
            value: 1.0,
        });
        let (input, _) = controls.step(0.0, Keys::default());
        assert_eq!(input, DriverInput::default());
        assert_eq!(controls.shown(input).device, None);
    }

    #[test]
    fn events_read_back_as_they_were_written() {
        let events = [
            connected(),
            trigger(0.25),
            InputEvent::Axis {
                axis: Axis::Unknown,
                code: 196_613,
                value: -0.5,
            },
            InputEvent::Disconnected,
        ];
        for event in events {
            let text = serde_json::to_string(&event).unwrap();
            assert_eq!(
                serde_json::from_str::<InputEvent>(&text).unwrap(),
                event,
                "{text}"
            );
        }
        let long = DeviceName::new(&"é".repeat(40));
        assert!(long.as_str().len() <= DEVICE_NAME_BYTES && long.as_str().starts_with('é'));
    }
}
