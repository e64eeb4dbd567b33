//! What a recording says of itself: metadata records that name what was
//! recorded and how, so that a reader knows what it holds and
//! `ptgc-lab replay` can drive it again months later, or say exactly why
//! it cannot. Both binaries write [`BUILD`]; the vehicle writes
//! [`VEHICLE`] and attaches its road file ([`ROAD_ATTACHMENT`]), the
//! station writes [`STATION`].

use sha2::{Digest, Sha256};

/// The build that wrote the file: `version` (the workspace's), `program`.
pub const BUILD: &str = "ptgc.build";
/// The vehicle's side: every key of [`vehicle`].
pub const VEHICLE: &str = "ptgc.vehicle";
/// The station's side: every key of [`station`].
pub const STATION: &str = "ptgc.station";
/// The road file the vehicle drove, as an attachment (TOML, the road
/// crate's format).
pub const ROAD_ATTACHMENT: &str = "road.toml";

/// The keys of [`BUILD`].
pub mod build {
    /// The workspace's version.
    pub const VERSION: &str = "version";
    /// The program that recorded.
    pub const PROGRAM: &str = "program";
}

/// The keys of [`super::VEHICLE`].
pub mod vehicle {
    /// The vehicle's identifier.
    pub const VEHICLE_ID: &str = "vehicle_id";
    /// Where the road was loaded from (`built-in paper test road` or a path).
    pub const ROAD: &str = "road";
    /// SHA-256 of the road file's text, hex.
    pub const ROAD_SHA256: &str = "road_sha256";
    /// The forward lane the car started in.
    pub const START_LANE: &str = "start_lane";
    /// Physics steps per second.
    pub const PHYSICS_HZ: &str = "physics_hz";
    /// The car's parameters (TOML of `VehicleParams`).
    pub const VEHICLE_PARAMS: &str = "vehicle_params";
    /// The framework at the start (`Dc`, `Ptgc`); a station may switch it
    /// (its requests are recorded).
    pub const MODE: &str = "mode";
    /// The predictor (`ctra`, `mc`, `m`, `c`).
    pub const PREDICTOR: &str = "predictor";
    /// The learned predictor's weights file (empty for CTRA).
    pub const WEIGHTS: &str = "weights";
    /// SHA-256 of the weights file, hex (empty for CTRA).
    pub const WEIGHTS_SHA256: &str = "weights_sha256";
    /// PTGC's tracker (the Stanley law and the stitching), as Rust's
    /// `Debug` prints them.
    pub const TRACKER: &str = "tracker";
    /// The safety envelope's limits (TOML): the command envelope's
    /// (`[envelope]`), the plan validator's (`[plan_limits]`, absent where
    /// off) and the collision check's (`[collision]`).
    pub const SAFETY_ENVELOPE: &str = "safety_envelope";
    /// The boot id (decimal).
    pub const BOOT_ID: &str = "boot_id";
    /// The seed of the lease tokens, hex: with it a replay grants the
    /// recorded claims the tokens their commands carry (the commands in
    /// the file carry those tokens anyway).
    pub const LEASE_SEED: &str = "lease_seed";
    /// The wall-clock time (ns since the UNIX epoch) at which the vehicle's
    /// clock read 1 s, its start: a message's log time less this, plus 1 s,
    /// is its time on the vehicle's clock.
    pub const CLOCK_START_UNIX_NS: &str = "clock_start_unix_ns";
    /// What a command's log time is: `arrival`, when it reached the vehicle.
    pub const COMMAND_TIME: &str = "command_log_time";
    /// What a control request's (and its reply's) log time is: `step`, the
    /// time of the physics step that answered it.
    pub const REQUEST_TIME: &str = "request_log_time";
}

/// The keys of [`super::STATION`].
pub mod station {
    /// The station's identifier.
    pub const STATION_ID: &str = "station_id";
    /// The vehicle it drives.
    pub const VEHICLE_ID: &str = "vehicle_id";
    /// Who drives: a simulated participant's name, or `person`.
    pub const DRIVER: &str = "driver";
    /// The framework it asks for.
    pub const MODE: &str = "mode";
}

/// SHA-256 of `bytes`, lower-case hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex::encode(Sha256::digest(bytes))
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_hash_is_sha256() {
        assert_eq!(
            super::sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }
}
