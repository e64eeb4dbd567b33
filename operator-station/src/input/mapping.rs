//! The mapping file: which axis or button of a wheel, pedals or gamepad
//! steers, accelerates and brakes, over what raw range, with what dead zone
//! and inversion, and which buttons are the deadman and the emergency stop.
//!
//! `operator-station/mappings/g27.toml` is one for a wheel with pedals; the
//! keys:
//!
//! ```toml
//! device = "G27"                 # optional: part of the device's name
//!
//! [steering]                     # to −1 (full right) ..= 1 (full left)
//! axis = "LeftStickX"            # a gilrs axis name, or: code = 0
//! range = [-1.0, 1.0]            # raw values at the −1 and the 1 end
//! dead_zone = 0.02               # share of the travel around the centre
//! invert = true                  # then swap the ends (the device reports
//!                                # right as positive)
//!
//! [throttle]                     # to 0 (released) ..= 1 (floored)
//! axis = "RightZ"
//! range = [1.0, -1.0]            # raw at released and at floored: this
//!                                # pedal reads 1 when released
//!
//! [brake]
//! button = "LeftTrigger2"        # an analog button (0 ..= 1)
//!
//! [buttons]
//! deadman = "RightTrigger"       # optional: must be held to drive
//! e_stop = "Mode"                # optional: latches the emergency stop
//! reverse = "West"               # optional: each press toggles reverse gear
//! ```
//!
//! Axis names are gilrs's (`LeftStickX`, `LeftStickY`, `LeftZ`,
//! `RightStickX`, `RightStickY`, `RightZ`, `DPadX`, `DPadY`), as are button
//! names (`South`, `East`, `LeftTrigger`, `LeftTrigger2`, `Select`, `Mode`,
//! …); an axis gilrs has no name for is given by its event code (`code`),
//! as `--record-input` writes it.

use std::path::Path;

use gilrs::{Axis, Button};
use serde::Deserialize;

use super::InputEvent;

/// Why a mapping file is not usable.
#[derive(Debug, thiserror::Error)]
pub enum MappingError {
    /// It could not be read.
    #[error("cannot read the input mapping {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// It is not a mapping.
    #[error("input mapping {path}: {source}")]
    Parse {
        /// The file.
        path: String,
        /// What is wrong, with its place in the file.
        source: Box<toml::de::Error>,
    },
    /// A value is out of its range.
    #[error("input mapping: {0}")]
    Invalid(String),
}

/// Where a control's value comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Source {
    Axis { axis: Axis },
    Button { button: Button },
    Code { code: u32 },
}

/// One analog control as the file gives it.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct AxisFile {
    axis: Option<Axis>,
    button: Option<Button>,
    code: Option<u32>,
    range: Option<[f32; 2]>,
    #[serde(default)]
    dead_zone: f32,
    #[serde(default)]
    invert: bool,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct ButtonsFile {
    deadman: Option<Button>,
    e_stop: Option<Button>,
    reverse: Option<Button>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct MappingFile {
    device: Option<String>,
    steering: AxisFile,
    throttle: AxisFile,
    brake: AxisFile,
    #[serde(default)]
    buttons: ButtonsFile,
}

/// One analog control: a source, the raw values at its two ends, the dead
/// zone and whether it is inverted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisMap {
    source: Source,
    /// Raw value at the low end and at the high end.
    range: [f32; 2],
    dead_zone: f32,
    invert: bool,
}

impl AxisMap {
    fn from_file(
        name: &str,
        file: AxisFile,
        default_range: [f32; 2],
    ) -> Result<Self, MappingError> {
        let source = match (file.axis, file.button, file.code) {
            (Some(axis), None, None) if axis != Axis::Unknown => Source::Axis { axis },
            (None, Some(button), None) if button != Button::Unknown => Source::Button { button },
            (None, None, Some(code)) => Source::Code { code },
            _ => {
                return Err(MappingError::Invalid(format!(
                    "{name} needs one of axis (a named axis), button (a named button) or code"
                )));
            }
        };
        let range = file.range.unwrap_or(default_range);
        if !range.iter().all(|r| r.is_finite()) || range[0] == range[1] {
            return Err(MappingError::Invalid(format!(
                "{name}.range is {range:?}; allowed: two different finite values"
            )));
        }
        if !(0.0..0.5).contains(&file.dead_zone) {
            return Err(MappingError::Invalid(format!(
                "{name}.dead_zone is {}; allowed: 0 ..< 0.5",
                file.dead_zone
            )));
        }
        Ok(Self {
            source,
            range,
            dead_zone: file.dead_zone,
            invert: file.invert,
        })
    }

    /// Whether `event` moves this control.
    fn matches(&self, event: &InputEvent) -> bool {
        match (*event, self.source) {
            (InputEvent::Axis { axis, .. }, Source::Axis { axis: a }) => axis == a,
            (InputEvent::Axis { code, .. }, Source::Code { code: c }) => code == c,
            (InputEvent::Button { button, .. }, Source::Button { button: b }) => button == b,
            (InputEvent::Button { code, .. }, Source::Code { code: c }) => code == c,
            _ => false,
        }
    }

    /// The raw value as a share of the way from the low end to the high
    /// end, 0 ..= 1, inverted where asked.
    fn share(&self, raw: f32) -> f32 {
        let [low, high] = self.range;
        let share = ((raw - low) / (high - low)).clamp(0.0, 1.0);
        if self.invert { 1.0 - share } else { share }
    }

    /// A pedal: 0 (released) ..= 1, zero within the dead zone and rescaled
    /// beyond it.
    fn pedal(&self, raw: f32) -> f64 {
        let share = self.share(raw);
        f64::from(((share - self.dead_zone) / (1.0 - self.dead_zone)).max(0.0))
    }

    /// Steering: −1 ..= 1 about the middle of the range, zero within the
    /// dead zone and rescaled beyond it.
    fn centred(&self, raw: f32) -> f64 {
        let x = 2.0 * self.share(raw) - 1.0;
        let magnitude = ((x.abs() - self.dead_zone) / (1.0 - self.dead_zone)).max(0.0);
        f64::from(magnitude.copysign(x))
    }
}

/// What one event changed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Mapped {
    /// The steering, −1 ..= 1, positive left.
    Steering(f64),
    /// The throttle, 0 ..= 1.
    Throttle(f64),
    /// The brake, 0 ..= 1.
    Brake(f64),
    /// The deadman button is held (true) or let go.
    Deadman(bool),
    /// The emergency-stop button is pressed (true) or let go.
    EStop(bool),
    /// The gear button is pressed (true) or let go.
    Reverse(bool),
}

/// A device's mapping.
#[derive(Debug, Clone, PartialEq)]
pub struct Mapping {
    device: Option<String>,
    steering: AxisMap,
    throttle: AxisMap,
    brake: AxisMap,
    deadman: Option<Button>,
    e_stop: Option<Button>,
    reverse: Option<Button>,
}

/// The mapping used without `--input-map`: a gamepad with the standard
/// layout (left stick steers, right trigger accelerates, left trigger
/// brakes; Select latches the emergency stop; West toggles reverse).
const GAMEPAD: &str = r#"
[steering]
axis = "LeftStickX"
range = [-1.0, 1.0]
dead_zone = 0.08
invert = true

[throttle]
button = "RightTrigger2"
range = [0.0, 1.0]
dead_zone = 0.05

[brake]
button = "LeftTrigger2"
range = [0.0, 1.0]
dead_zone = 0.05

[buttons]
e_stop = "Select"
reverse = "West"
"#;

impl Default for Mapping {
    fn default() -> Self {
        #[allow(clippy::expect_used)] // A constant checked by the tests.
        Self::parse(GAMEPAD, "the built-in gamepad mapping").expect("the built-in mapping is valid")
    }
}

impl Mapping {
    /// Reads a mapping file.
    pub fn load(path: &Path) -> Result<Self, MappingError> {
        let text = std::fs::read_to_string(path).map_err(|source| MappingError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Parses a mapping; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self, MappingError> {
        let file: MappingFile = toml::from_str(text).map_err(|e| MappingError::Parse {
            path: origin.to_owned(),
            source: Box::new(e),
        })?;
        let steering = AxisMap::from_file("steering", file.steering, [-1.0, 1.0])?;
        let throttle = AxisMap::from_file("throttle", file.throttle, [0.0, 1.0])?;
        let brake = AxisMap::from_file("brake", file.brake, [0.0, 1.0])?;
        let sources = [steering.source, throttle.source, brake.source];
        if sources[0] == sources[1] || sources[0] == sources[2] || sources[1] == sources[2] {
            return Err(MappingError::Invalid(
                "steering, throttle and brake need three different axes or buttons".into(),
            ));
        }
        Ok(Self {
            device: file.device,
            steering,
            throttle,
            brake,
            deadman: file.buttons.deadman,
            e_stop: file.buttons.e_stop,
            reverse: file.buttons.reverse,
        })
    }

    /// Whether this mapping is for the device called `name` (a mapping
    /// that names no device is for every device).
    pub fn is_for(&self, name: &str) -> bool {
        self.device
            .as_ref()
            .is_none_or(|d| name.to_lowercase().contains(&d.to_lowercase()))
    }

    /// Whether the deadman button must be held to drive.
    pub fn has_deadman(&self) -> bool {
        self.deadman.is_some()
    }

    /// What `event` changes, if anything.
    pub fn map(&self, event: &InputEvent) -> Option<Mapped> {
        let value = match *event {
            InputEvent::Axis { value, .. } | InputEvent::Button { value, .. } => value,
            InputEvent::Connected { .. } | InputEvent::Disconnected => return None,
        };
        if !value.is_finite() {
            return None;
        }
        if self.steering.matches(event) {
            return Some(Mapped::Steering(self.steering.centred(value)));
        }
        if self.throttle.matches(event) {
            return Some(Mapped::Throttle(self.throttle.pedal(value)));
        }
        if self.brake.matches(event) {
            return Some(Mapped::Brake(self.brake.pedal(value)));
        }
        let InputEvent::Button { button, .. } = *event else {
            return None;
        };
        if Some(button) == self.deadman {
            return Some(Mapped::Deadman(value > 0.5));
        }
        if Some(button) == self.e_stop {
            return Some(Mapped::EStop(value > 0.5));
        }
        if Some(button) == self.reverse {
            return Some(Mapped::Reverse(value > 0.5));
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn axis(axis: Axis, value: f32) -> InputEvent {
        InputEvent::Axis {
            axis,
            code: 0,
            value,
        }
    }

    fn button(button: Button, value: f32) -> InputEvent {
        InputEvent::Button {
            button,
            code: 100,
            value,
        }
    }

    const WHEEL: &str = r#"
device = "G27"
[steering]
axis = "LeftStickX"
range = [-1.0, 1.0]
dead_zone = 0.1
invert = true
[throttle]
axis = "RightZ"
range = [1.0, -1.0]
[brake]
code = 5
range = [0.0, 255.0]
dead_zone = 0.2
[buttons]
deadman = "RightTrigger"
"#;

    #[test]
    fn ranges_dead_zones_and_inversion_give_the_stations_units() {
        let map = Mapping::parse(WHEEL, "test").unwrap();
        // Right on the device is right for the car: negative steering.
        assert_eq!(
            map.map(&axis(Axis::LeftStickX, 1.0)),
            Some(Mapped::Steering(-1.0))
        );
        assert_eq!(
            map.map(&axis(Axis::LeftStickX, -1.0)),
            Some(Mapped::Steering(1.0))
        );
        // Within the dead zone: straight; beyond it, rescaled.
        assert_eq!(
            map.map(&axis(Axis::LeftStickX, 0.05)),
            Some(Mapped::Steering(0.0))
        );
        let Some(Mapped::Steering(s)) = map.map(&axis(Axis::LeftStickX, -0.55)) else {
            panic!("steering");
        };
        assert!((s - 0.5).abs() < 1e-6, "{s}");
        // A pedal that reads 1 released and −1 floored.
        assert_eq!(
            map.map(&axis(Axis::RightZ, 1.0)),
            Some(Mapped::Throttle(0.0))
        );
        assert_eq!(
            map.map(&axis(Axis::RightZ, -1.0)),
            Some(Mapped::Throttle(1.0))
        );
        assert_eq!(
            map.map(&axis(Axis::RightZ, 0.0)),
            Some(Mapped::Throttle(0.5))
        );
        // An axis gilrs has no name for, by its code, with raw 0..255.
        let raw = InputEvent::Axis {
            axis: Axis::Unknown,
            code: 5,
            value: 255.0,
        };
        assert_eq!(map.map(&raw), Some(Mapped::Brake(1.0)));
        let light = InputEvent::Axis {
            axis: Axis::Unknown,
            code: 5,
            value: 40.0,
        };
        assert_eq!(
            map.map(&light),
            Some(Mapped::Brake(0.0)),
            "within the dead zone"
        );
        // Out of range is clamped; NaN moves nothing.
        assert_eq!(
            map.map(&axis(Axis::RightZ, -7.0)),
            Some(Mapped::Throttle(1.0))
        );
        assert_eq!(map.map(&axis(Axis::RightZ, f32::NAN)), None);
        assert_eq!(
            map.map(&button(Button::RightTrigger, 1.0)),
            Some(Mapped::Deadman(true))
        );
        assert_eq!(map.map(&button(Button::South, 1.0)), None);
        assert!(map.has_deadman());
        assert!(map.is_for("Logitech G27 Racing Wheel"));
        assert!(!map.is_for("Xbox Wireless Controller"));
    }

    #[test]
    fn the_built_in_gamepad_mapping_drives_with_sticks_and_triggers() {
        let map = Mapping::default();
        assert_eq!(
            map.map(&button(Button::RightTrigger2, 1.0)),
            Some(Mapped::Throttle(1.0))
        );
        assert_eq!(
            map.map(&button(Button::LeftTrigger2, 1.0)),
            Some(Mapped::Brake(1.0))
        );
        assert_eq!(
            map.map(&button(Button::Select, 1.0)),
            Some(Mapped::EStop(true))
        );
        assert!(!map.has_deadman());
        assert!(map.is_for("any pad"));
    }

    #[test]
    fn the_shipped_wheel_mapping_reads_its_pedals() {
        let map = Mapping::parse(include_str!("../../mappings/g27.toml"), "g27.toml").unwrap();
        assert!(map.is_for("Logitech G27 Racing Wheel"));
        assert_eq!(
            map.map(&axis(Axis::LeftZ, 1.0)),
            Some(Mapped::Throttle(0.0))
        );
        assert_eq!(map.map(&axis(Axis::RightZ, -1.0)), Some(Mapped::Brake(1.0)));
        assert_eq!(
            map.map(&axis(Axis::LeftStickX, -1.0)),
            Some(Mapped::Steering(1.0))
        );
        assert_eq!(
            map.map(&button(Button::Mode, 1.0)),
            Some(Mapped::EStop(true))
        );
    }

    #[test]
    fn bad_files_are_refused_with_what_is_wrong() {
        let error = |text: &str| Mapping::parse(text, "m.toml").unwrap_err().to_string();
        let same = WHEEL.replace("code = 5", "axis = \"RightZ\"");
        assert!(error(&same).contains("three different"), "{}", error(&same));
        let flat = WHEEL.replace("range = [0.0, 255.0]", "range = [3.0, 3.0]");
        assert!(error(&flat).contains("brake.range"), "{}", error(&flat));
        let wide = WHEEL.replace("dead_zone = 0.2", "dead_zone = 0.7");
        assert!(
            error(&wide).contains("brake.dead_zone is 0.7"),
            "{}",
            error(&wide)
        );
        let typo = WHEEL.replace("invert = true", "invrt = true");
        assert!(error(&typo).contains("m.toml"), "{}", error(&typo));
        let unknown = WHEEL.replace("\"LeftStickX\"", "\"Wheel\"");
        assert!(error(&unknown).contains("m.toml"), "{}", error(&unknown));
        let both = WHEEL.replace("code = 5", "code = 5\nbutton = \"South\"");
        assert!(
            error(&both).contains("brake needs one of"),
            "{}",
            error(&both)
        );
    }
}
