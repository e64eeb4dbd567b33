//! What the vehicle sends, at 20 Hz: the state, the guidance (the plan for
//! the station's overlay), the camera's frames (in parts, paced by the
//! congestion control); each recorded with its Foxglove view (a frame
//! whole), and the LiDAR into the recording only. While no station
//! watches, the camera still makes frames for the recording, the vehicle's
//! black box ([`super::video::BLACK_BOX`]).

use std::sync::Arc;
use std::time::{Duration, Instant};

use protocol::{Message, Pose2, VehicleStamp};
use vehicle_control::vehicle::CarState;
use vehicle_sim::VehicleSnapshot;
use vehicle_sim::lidar::LidarPoint;

use super::Node;
use super::video::BLACK_BOX;

impl Node {
    /// Publishes and records the state at `now`.
    pub(super) fn publish_state(&mut self, now: VehicleStamp, car: &CarState) {
        let state = self.core.vehicle_state(now, car);
        match state.encode() {
            Ok(bytes) => {
                self.recording
                    .state(&self.links.keys().state(), &bytes, &state);
                self.video
                    .other_sent(self.clock.since_start(Instant::now()), bytes.len());
                if self.links.put_state(bytes) {
                    self.summary.states += 1;
                }
            }
            Err(e) => tracing::error!("state does not encode: {e}"),
        }
    }

    /// Publishes and records a plan not yet published.
    pub(super) fn publish_guidance(&mut self) {
        let Some(guidance) = self.core.guidance() else {
            return;
        };
        match guidance.encode() {
            Ok(bytes) => {
                let world_from_anchor = self.core.state_at(guidance.anchor).map(|a| Pose2 {
                    x: a.x,
                    y: a.y,
                    yaw: a.yaw,
                });
                self.recording.guidance(
                    &self.links.keys().guidance(),
                    &bytes,
                    &guidance,
                    world_from_anchor.as_ref(),
                );
                self.video
                    .other_sent(self.clock.since_start(Instant::now()), bytes.len());
                // Guidance is for the overlay: a lost one is replaced by the next.
                let _ = self.links.put_guidance(bytes);
            }
            Err(e) => tracing::error!("guidance does not encode: {e}"),
        }
    }

    /// Asks the camera for a frame of the car as it is at `now`: where a
    /// station watches, when the congestion control wants one (`elapsed`
    /// since the start); nobody watching, for the recording alone at the
    /// black box's quality (nothing is sent, so the estimate does not decay
    /// for want of reports).
    pub(super) fn capture(
        &mut self,
        now: VehicleStamp,
        elapsed: Duration,
        snapshot: &VehicleSnapshot,
    ) {
        let Some(camera) = &self.camera else {
            return;
        };
        let watched = self.links.video_watched();
        let quality = if watched {
            if !self.video.frame_due(elapsed) {
                return;
            }
            self.video.quality()
        } else if self.recording.is_on() && self.video.black_box_due(elapsed) {
            BLACK_BOX
        } else {
            return;
        };
        if camera.capture(now, snapshot.world_from_vehicle, quality) {
            if watched {
                self.video.requested(elapsed);
            }
        } else {
            self.summary.frames_dropped += 1;
        }
    }

    /// Rasterises a scan into the learned predictor's BEV, where it reads one.
    pub(super) fn sense(&mut self, points: &[LidarPoint]) {
        if let Some(s) = self.sensing.as_mut() {
            // In place, unless the planner still reads the last one.
            s.rasterizer.rasterize(points, Arc::make_mut(&mut s.bev));
        }
    }

    /// The collision check on a scan of the car in `car` at `now`; says
    /// when it pressed the emergency brake.
    pub(super) fn check_collision(
        &mut self,
        now: VehicleStamp,
        car: &CarState,
        points: &[LidarPoint],
    ) {
        let before = self.core.emergency_brake().events();
        self.core
            .on_scan(now, car, points.iter().map(|p| p.point_in_vehicle));
        let aeb = self.core.emergency_brake();
        if aeb.events() > before
            && let Some(braking) = aeb.braking()
        {
            tracing::warn!("{}", braking.reason());
        }
    }

    /// Says when the learned predictor handed plans to CTRA (at most once a
    /// second), and counts them in the summary.
    pub(super) fn report_fallbacks(&mut self) {
        let Some(log) = self.fallbacks.as_mut() else {
            return;
        };
        let count = log.notices.count();
        self.summary.fallbacks = count;
        if count > log.logged
            && log
                .last
                .is_none_or(|t| t.elapsed() >= Duration::from_secs(1))
        {
            tracing::warn!(
                "the learned predictor could not predict {} more times, CTRA planned instead ({} in all): {}",
                count - log.logged,
                count,
                log.notices.last_reason().unwrap_or_default()
            );
            log.logged = count;
            log.last = Some(Instant::now());
        }
    }

    /// Records a LiDAR frame, when recording.
    pub(super) fn record_lidar(&mut self, points: &[LidarPoint]) {
        if self.recording.is_on() {
            let points: Vec<[f32; 4]> = points
                .iter()
                .map(|p| {
                    let v = p.point_in_vehicle;
                    [v.x, v.y, v.z, p.intensity]
                })
                .collect();
            self.recording.lidar(&points);
        }
    }

    /// Records the frames the camera has finished, whole, with the rate
    /// they were made at, and, where a station watches, queues them to go
    /// out in parts.
    pub(super) fn take_frames(&mut self) {
        while let Some(frame) = self.camera.as_ref().and_then(|c| c.try_frame()) {
            let mut frame = match frame {
                Ok(frame) => frame,
                Err(e) => {
                    self.refuse("camera", &e);
                    continue;
                }
            };
            let watched = self.links.video_watched();
            // The rate the station's frames went out at; none for the black box's.
            frame.rate = watched.then(|| self.video.rate());
            match frame.encode() {
                Ok(bytes) => {
                    self.recording.video(
                        &self.links.video_key,
                        recording::wall_nanos(),
                        &bytes,
                        &frame,
                    );
                    if watched {
                        self.summary.frames += 1;
                        self.video.queue(frame);
                    }
                }
                Err(e) => tracing::error!("video frame does not encode: {e}"),
            }
        }
    }

    /// Publishes the parts the pacer lets out now.
    pub(super) fn publish_parts(&mut self, elapsed: Duration) {
        for part in self.video.due_parts(elapsed) {
            match part.encode() {
                // Dropped under congestion like any video sample: the
                // station asks for a key frame.
                Ok(bytes) => {
                    let _ = self.links.put_video(bytes);
                }
                Err(e) => tracing::error!("video part does not encode: {e}"),
            }
        }
    }
}
