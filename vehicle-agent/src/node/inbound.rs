//! What arrives at the vehicle: commands (decoded, recorded, given to the
//! core, refusals counted by reason; their plans asked of the planning
//! thread and taken back), control requests (answered by the
//! core; a key-frame request also reaches the camera) and video reports
//! (recorded, and taken by the congestion control from the lease holder
//! only, or from anyone while nobody holds control).

use super::Node;
use super::links::Inbound;
use protocol::refusals::decode_reason;
use protocol::{
    Command, ControlAction, ControlReply, ControlRequest, Message, ReplyStatus, VehicleStamp,
    VideoReport,
};
use vehicle_control::agent::PlanError;
use vehicle_sim::VehicleSnapshot;
use zenoh::Wait as _;
use zenoh::query::Query;

use super::refusals::command_reason;

impl Node {
    /// Takes what arrived, in arrival order: commands go to the core, each
    /// stamped with the vehicle clock at its arrival; control requests are
    /// answered by the core at `now`.
    pub(super) fn take_inbound(
        &mut self,
        arrived: Vec<Inbound>,
        snapshot: &VehicleSnapshot,
        now: VehicleStamp,
    ) {
        for item in arrived {
            match item {
                Inbound::Command(at, sample) => {
                    let bytes = sample.payload().to_bytes();
                    match Command::decode(&bytes) {
                        Ok(command) => {
                            // At its arrival, as the core takes it.
                            self.recording.message_at(
                                &self.links.keys().command(),
                                self.clock.wall(at),
                                &bytes,
                            );
                            self.on_command(&command, self.clock.stamp(at), snapshot);
                        }
                        Err(e) => self.refuse(&decode_reason("command", &e), &e),
                    }
                }
                Inbound::Request(query) => {
                    if let Some(reply) = self.on_request(&query, now) {
                        self.reply(&query, &reply, now);
                    }
                }
                Inbound::VideoReport(sample) => {
                    let bytes = sample.payload().to_bytes();
                    match VideoReport::decode(&bytes) {
                        Ok(report) => {
                            self.recording.message(&self.links.video_report_key, &bytes);
                            self.on_video_report(&report, now);
                        }
                        Err(e) => self.refuse(&decode_reason("video report", &e), &e),
                    }
                }
            }
        }
    }

    fn on_video_report(&mut self, report: &VideoReport, now: VehicleStamp) {
        if report.camera_id != self.links.camera_id {
            self.refuse("video report of another camera", &report.camera_id);
        } else if !self
            .core
            .takes_reports_from(&report.station_id, report.lease, now)
        {
            self.refuse(
                "video report not from the holder",
                &format!(
                    "{} does not hold control with that token",
                    report.station_id
                ),
            );
        } else {
            let elapsed = self.clock.since_start(std::time::Instant::now());
            self.video.on_report(elapsed, report);
        }
    }

    fn on_command(&mut self, command: &Command, at: VehicleStamp, snapshot: &VehicleSnapshot) {
        match self.core.on_command(command, at) {
            Ok(accepted) => {
                let bev = self.sensing.as_ref().map(|s| s.bev.clone());
                self.planner.ask(accepted.plan, bev);
                self.accepted(snapshot);
            }
            Err(e) => self.refuse(command_reason(&e), &e),
        }
    }

    /// Gives the core the plans the planning thread made, at `now`, and
    /// records when; a failed one is counted (the command drove the car all
    /// the same). One the plan validator refused is no failure: the core
    /// counts it among its safeguards, which the state carries.
    pub(super) fn take_plans(&mut self, now: VehicleStamp) {
        for (request, predicted) in self.planner.plans() {
            self.recording.plan_taken(request.anchor(), now);
            match self.core.take_plan(request, predicted, now) {
                Ok(()) | Err(PlanError::Refused(_)) => {}
                Err(e) => self.refuse("no plan", &e),
            }
        }
    }

    fn accepted(&mut self, snapshot: &VehicleSnapshot) {
        self.summary.commands += 1;
        self.stops.last_command = Some((snapshot.position, snapshot.speed));
    }

    /// The reply to one request; None (no answer) for a request with no
    /// payload at all.
    fn on_request(&mut self, query: &Query, now: VehicleStamp) -> Option<ControlReply> {
        let Some(payload) = query.payload().map(|p| p.to_bytes()) else {
            self.refuse("malformed request", &"no payload");
            return None;
        };
        match ControlRequest::decode(&payload) {
            Ok(request) => {
                // At the step that answers it, as the core takes it.
                self.recording.message_at(
                    &self.links.keys().control(),
                    self.clock.wall_of(now),
                    &payload,
                );
                if let (ControlAction::RequestKeyFrame { camera_id }, Some(camera)) =
                    (&request.action, &self.camera)
                    && *camera_id == self.links.camera_id
                {
                    camera.request_key_frame();
                }
                Some(self.core.on_request(&request, now))
            }
            Err(e) => {
                self.refuse(&decode_reason("request", &e), &e);
                Some(ControlReply {
                    request_id: 0,
                    status: ReplyStatus::Rejected,
                    reason: format!("malformed request: {e}"),
                    controller_id: None,
                    mode: self.core.mode(),
                    safety: self.core.safety(now),
                    lease: None,
                    lease_lapses_in: None,
                })
            }
        }
    }

    fn reply(&mut self, query: &Query, reply: &ControlReply, now: VehicleStamp) {
        let key = self.links.keys().control();
        match reply.encode() {
            Ok(bytes) => {
                self.recording
                    .message_at(&key, self.clock.wall_of(now), &bytes);
                if let Err(e) = query.reply(key, bytes).wait() {
                    tracing::warn!("could not answer a control request: {e}");
                }
            }
            Err(e) => tracing::error!("control reply does not encode: {e}"),
        }
    }
}
