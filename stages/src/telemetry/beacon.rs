//! What posewatch says on a live link, as a ground station does: a HEARTBEAT a second (a
//! MAVLink router, or a vehicle on `udpout:`, sends only to a ground station it has heard),
//! and, where asked, the stream requests a ground station sends, so that an ArduPilot whose
//! stream rates are 0 sends its attitude and position. Requests go out every few seconds
//! until the vehicle's pose messages arrive, to the vehicle whose HEARTBEAT was heard.

// REQUEST_DATA_STREAM is deprecated in the MAVLink spec, but it is what sets an ArduPilot's
// SRn_ stream rates, and what MAVProxy and Mission Planner send; SET_MESSAGE_INTERVAL goes
// beside it for PX4 and newer firmware.
#![allow(deprecated)]

use std::time::{Duration, Instant};

use mavlink::ardupilotmega::{
    MavAutopilot, MavCmd, MavMessage, MavModeFlag, MavState, MavType, COMMAND_LONG_DATA, HEARTBEAT_DATA,
    REQUEST_DATA_STREAM_DATA,
};
use mavlink::MavHeader;

/// posewatch's ids on a link: 255 is the ground station's system by custom, and 190 the
/// component id MAVLink gives a ground station (MAV_COMP_ID_MISSIONPLANNER).
pub const SYSTEM_ID: u8 = 255;
pub const COMPONENT_ID: u8 = 190;

const HEARTBEAT_EVERY: Duration = Duration::from_secs(1);
const REQUEST_EVERY: Duration = Duration::from_secs(3);

/// ArduPilot's stream groups that carry the pose: EXTRA1 (ATTITUDE) and POSITION
/// (LOCAL_POSITION_NED, GLOBAL_POSITION_INT), MAV_DATA_STREAM ids 10 and 6.
const POSE_STREAMS: [u8; 2] = [10, 6];
/// The same messages by id, for SET_MESSAGE_INTERVAL: ATTITUDE, ATTITUDE_QUATERNION,
/// LOCAL_POSITION_NED.
const POSE_MESSAGES: [u32; 3] = [30, 31, 32];

pub struct Beacon {
    /// Stream requests at this rate (Hz), or none.
    request_hz: Option<u16>,
    next_heartbeat: Instant,
    next_request: Instant,
    /// The vehicle whose HEARTBEAT was heard: where requests go.
    vehicle: Option<(u8, u8)>,
    /// Its pose messages arrive: no more requests.
    served: bool,
    sequence: u8,
    pub heartbeats: u64,
    pub requests: u64,
}

impl Beacon {
    pub fn new(request_hz: Option<u16>) -> Beacon {
        let now = Instant::now();
        Beacon {
            request_hz,
            next_heartbeat: now,
            next_request: now,
            vehicle: None,
            served: false,
            sequence: 0,
            heartbeats: 0,
            requests: 0,
        }
    }

    /// Takes note of a message heard on the link: a vehicle's HEARTBEAT (not another ground
    /// station's), or its pose.
    pub fn heard(&mut self, sysid: u8, compid: u8, msg: &MavMessage, carries_pose: bool) {
        if let MavMessage::HEARTBEAT(h) = msg {
            if h.mavtype != MavType::MAV_TYPE_GCS
                && h.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID
                && self.vehicle.is_none()
            {
                self.vehicle = Some((sysid, compid));
            }
        }
        self.served |= carries_pose && self.vehicle.is_some_and(|(s, _)| s == sysid);
    }

    /// When the next packet is due.
    pub fn next_due(&self) -> Instant {
        if self.wants_streams() {
            self.next_heartbeat.min(self.next_request)
        } else {
            self.next_heartbeat
        }
    }

    /// The packets due at `now`, appended to `out` (cleared first); empty if none.
    pub fn due(&mut self, now: Instant, out: &mut Vec<u8>) {
        out.clear();
        if now >= self.next_heartbeat {
            self.next_heartbeat = now + HEARTBEAT_EVERY;
            let beat = HEARTBEAT_DATA {
                custom_mode: 0,
                mavtype: MavType::MAV_TYPE_GCS,
                autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
                base_mode: MavModeFlag::empty(),
                system_status: MavState::MAV_STATE_ACTIVE,
                mavlink_version: 3,
            };
            self.write(out, MavMessage::HEARTBEAT(beat));
            self.heartbeats += 1;
        }
        if let (true, Some((system, component)), Some(hz)) =
            (self.wants_streams() && now >= self.next_request, self.vehicle, self.request_hz)
        {
            self.next_request = now + REQUEST_EVERY;
            for stream in POSE_STREAMS {
                let request = REQUEST_DATA_STREAM_DATA {
                    req_message_rate: hz,
                    target_system: system,
                    target_component: component,
                    req_stream_id: stream,
                    start_stop: 1,
                };
                self.write(out, MavMessage::REQUEST_DATA_STREAM(request));
            }
            for id in POSE_MESSAGES {
                let interval_us = 1e6 / hz as f32;
                let command = COMMAND_LONG_DATA {
                    target_system: system,
                    target_component: component,
                    command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                    confirmation: 0,
                    param1: id as f32,
                    param2: interval_us,
                    ..Default::default()
                };
                self.write(out, MavMessage::COMMAND_LONG(command));
            }
            self.requests += 1;
        }
    }

    fn wants_streams(&self) -> bool {
        self.request_hz.is_some() && self.vehicle.is_some() && !self.served
    }

    fn write(&mut self, out: &mut Vec<u8>, msg: MavMessage) {
        let header = MavHeader { system_id: SYSTEM_ID, component_id: COMPONENT_ID, sequence: self.sequence };
        self.sequence = self.sequence.wrapping_add(1);
        // Writing into a Vec cannot fail.
        let _ = mavlink::write_v2_msg(out, header, &msg);
    }
}
