//! The PX4 onboard-link protocol, sans-IO: decoded messages in, messages to
//! send out, per-link message streams scheduled on simulation time.
//! [`crate::server`] wraps it with sockets and a clock.

// SET_MODE, GET_MESSAGE_INTERVAL and REQUEST_AUTOPILOT_CAPABILITIES are
// deprecated in the XML but PX4 still answers them and companions still send them.
#![allow(deprecated)]

use crate::params::{self, ParamValue};
use crate::scenario::Scenario;
use crate::sim::{AttitudeTarget, Measurement, Sim};
use crate::vehicle::{CmdResult, LocalTarget, Mode, OffboardTarget, Vehicle};
use mavlink::dialects::common::*;
use mavlink::{MavHeader, Message};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// Our component id (autopilot).
pub const COMPONENT_ID: u8 = 1;

/// Message ids the vehicle can stream, with the default rate (Hz, 0 = off)
/// that PX4 SITL's onboard link was measured to send (PX4 main, mid-2025).
pub const STREAMS: [(u32, f64); 24] = [
    (0, 1.0),    // HEARTBEAT
    (1, 5.0),    // SYS_STATUS
    (2, 1.0),    // SYSTEM_TIME
    (24, 8.0),   // GPS_RAW_INT (flat-earth from `home`; SIH's GPS runs at about 8 Hz)
    (29, 1.0),   // SCALED_PRESSURE
    (30, 100.0), // ATTITUDE
    (31, 50.0),  // ATTITUDE_QUATERNION
    (32, 30.0),  // LOCAL_POSITION_NED
    (33, 50.0),  // GLOBAL_POSITION_INT (flat-earth from `home`)
    (42, 1.0),   // MISSION_CURRENT (no mission)
    (74, 10.0),  // VFR_HUD
    (83, 10.0),  // ATTITUDE_TARGET
    (85, 10.0),  // POSITION_TARGET_LOCAL_NED
    (105, 50.0), // HIGHRES_IMU
    (111, 10.0), // TIMESYNC (our requests)
    (141, 10.0), // ALTITUDE
    (147, 0.5),  // BATTERY_STATUS
    (230, 1.0),  // ESTIMATOR_STATUS
    (241, 0.5),  // VIBRATION
    (242, 0.5),  // HOME_POSITION
    (245, 5.0),  // EXTENDED_SYS_STATE
    (331, 30.0), // ODOMETRY
    (87, 0.0),   // POSITION_TARGET_GLOBAL_INT (off, as on PX4's onboard link)
    (36, 0.0),   // SERVO_OUTPUT_RAW (off: no mixer)
];

/// SYS_STATUS sensor bits as PX4 SITL (SIH) reports them on the ground, ready
/// to arm: gyro, accel, mag, baro, GPS, position control, logging, battery
/// present and enabled (RC receiver enabled, not present); healthy also
/// differential pressure, attitude stabilisation, motor outputs, AHRS and
/// PREARM_CHECK. MAVSDK's `health_all_ok()` reads these.
pub const SENSORS_PRESENT: u32 = 0x0300_402F;
pub const SENSORS_ENABLED: u32 = 0x0301_402F;
pub const SENSORS_HEALTH: u32 = 0x1320_C83F;
/// MAV_SYS_STATUS_PREARM_CHECK.
const SENSOR_PREARM: u32 = 0x1000_0000;

/// The lockstep state message.
pub const ODOMETRY_ID: u32 = 331;
/// Index of ODOMETRY in [`STREAMS`], found when the crate compiles (a
/// table without ODOMETRY does not compile).
const ODOMETRY_SLOT: usize = stream_slot(ODOMETRY_ID);

const fn stream_slot(id: u32) -> usize {
    let mut i = 0;
    while i < STREAMS.len() {
        if STREAMS[i].0 == id {
            return i;
        }
        i += 1;
    }
    panic!("message id not in STREAMS")
}

/// The lockstep boundary is the ODOMETRY stream's own schedule: due exactly
/// on the physics steps where an ODOMETRY then goes out, at the default
/// 30 Hz and at the 100 Hz a SET_MESSAGE_INTERVAL asks for.
#[cfg(test)]
#[test]
fn odometry_is_due_exactly_when_one_is_published() {
    use mavlink::dialects::common::{MavCmd, COMMAND_LONG_DATA};
    let mut ep = Endpoint::new(&Scenario::default(), 1, 1);
    let count = |ep: &mut Endpoint, seconds: f64| {
        let (mut due_steps, mut published) = (0, 0);
        let steps = (seconds * 1e6 / ep.sim().dt_us() as f64).round() as usize;
        for _ in 0..steps {
            let due = ep.odometry_due(0);
            ep.publish_due();
            let odo = ep
                .take_out()
                .filter(|(_, m)| matches!(m, MavMessage::ODOMETRY(_)))
                .count();
            assert_eq!(odo, usize::from(due), "due {due}, published {odo}");
            due_steps += usize::from(due);
            published += odo;
            ep.advance();
        }
        (due_steps, published)
    };
    let (due, n) = count(&mut ep, 1.0);
    assert_eq!(due, n);
    assert!(
        (29..=31).contains(&n),
        "{n} ODOMETRY in 1 s at the default 30 Hz"
    );
    let h = MavHeader {
        system_id: 1,
        component_id: 191,
        sequence: 0,
    };
    ep.handle(
        0,
        &h,
        &MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            param1: ODOMETRY_ID as f32,
            param2: 10_000.0,
            target_system: ep.system_id(),
            target_component: 1,
            ..Default::default()
        }),
    );
    let _ = ep.take_out().count();
    let (_, n) = count(&mut ep, 1.0);
    assert!((99..=101).contains(&n), "{n} ODOMETRY in 1 s at 100 Hz");
}

#[derive(Debug, Clone)]
struct Stream {
    id: u32,
    default_us: Option<u64>,
    interval_us: Option<u64>,
    next_due_us: u64,
}

#[derive(Debug, Clone)]
struct LinkProto {
    streams: Vec<Stream>,
    /// Time of the last ODOMETRY published here, us.
    last_odometry_us: Option<u64>,
}

/// Protocol counters.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ProtoStats {
    /// Messages addressed to another system or component, ignored.
    pub wrong_target: u64,
    /// SET_ATTITUDE_TARGETs accepted.
    pub setpoints: u64,
    /// SET_ATTITUDE_TARGETs refused (NaN, non-unit quaternion, thrust out of range).
    pub rejected_setpoints: u64,
    /// Commands received (COMMAND_LONG, COMMAND_INT, SET_MODE).
    pub commands: u64,
    /// Messages understood but not acted on.
    pub ignored: u64,
}

/// The vehicle's MAVLink personality.
pub struct Endpoint {
    sim: Sim,
    vehicle: Vehicle,
    links: Vec<LinkProto>,
    out: Vec<(usize, MavMessage)>,
    /// The published sample at the current step, shared by all streams.
    sample: Option<Measurement>,
    stats: ProtoStats,
    system_id: u8,
    next_due_any_us: u64,
    home: crate::scenario::HomeConfig,
}

fn interval_of(hz: f64) -> Option<u64> {
    (hz > 0.0).then(|| (1e6 / hz).round() as u64)
}

impl Endpoint {
    pub fn new(scenario: &Scenario, seed: u64, n_links: usize) -> Endpoint {
        let sim = Sim::new(scenario, seed);
        let vehicle = Vehicle::new(scenario, &sim);
        let streams: Vec<Stream> = STREAMS
            .iter()
            .map(|&(id, hz)| Stream {
                id,
                default_us: interval_of(hz),
                interval_us: interval_of(hz),
                next_due_us: 0,
            })
            .collect();
        Endpoint {
            sim,
            vehicle,
            links: vec![
                LinkProto {
                    streams,
                    last_odometry_us: None,
                };
                n_links
            ],
            out: Vec::new(),
            sample: None,
            stats: ProtoStats::default(),
            system_id: scenario.px4.system_id,
            next_due_any_us: 0,
            home: scenario.home.clone(),
        }
    }

    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    pub fn vehicle(&self) -> &Vehicle {
        &self.vehicle
    }

    pub fn stats(&self) -> &ProtoStats {
        &self.stats
    }

    pub fn system_id(&self) -> u8 {
        self.system_id
    }

    /// Messages to send, each with its link index.
    pub fn take_out(&mut self) -> std::vec::Drain<'_, (usize, MavMessage)> {
        self.out.drain(..)
    }

    /// Swap the queue of messages to send with `v` (an empty vector whose
    /// capacity is kept: no allocation per step).
    pub fn swap_out(&mut self, v: &mut Vec<(usize, MavMessage)>) {
        std::mem::swap(&mut self.out, v);
    }

    /// Time of the last ODOMETRY sent on `link`.
    pub fn last_odometry_us(&self, link: usize) -> Option<u64> {
        self.links[link].last_odometry_us
    }

    /// The ODOMETRY stream of `link` is on and due at the current time.
    pub fn odometry_due(&self, link: usize) -> bool {
        let s = &self.links[link].streams[ODOMETRY_SLOT];
        s.interval_us.is_some() && s.next_due_us <= self.sim.time_us()
    }

    /// The ODOMETRY stream of `link` is on.
    pub fn odometry_enabled(&self, link: usize) -> bool {
        self.links[link].streams[ODOMETRY_SLOT]
            .interval_us
            .is_some()
    }

    /// Advance the vehicle one physics step (PX4 logic, then the plant).
    pub fn advance(&mut self) {
        let now = self.sim.time_us();
        self.vehicle.tick(now, &mut self.sim);
        self.sim.step();
        self.sample = None;
        for t in self.vehicle.take_texts() {
            self.statustext(t.severity, &t.text);
        }
    }

    /// Link-fault switches from scenario events that fell due.
    pub fn take_link_fault_changes(&mut self) -> Vec<crate::sim::LinkFaultChange> {
        self.sim.take_link_fault_changes()
    }

    /// Queue every stream message due at the current simulation time.
    pub fn publish_due(&mut self) {
        let now = self.sim.time_us();
        if now < self.next_due_any_us {
            return;
        }
        let mut next_any = u64::MAX;
        for li in 0..self.links.len() {
            for si in 0..self.links[li].streams.len() {
                let s = &self.links[li].streams[si];
                let Some(iv) = s.interval_us else { continue };
                if s.next_due_us <= now {
                    let id = s.id;
                    let mut next = s.next_due_us + iv;
                    if next <= now {
                        next = now + iv;
                    }
                    self.links[li].streams[si].next_due_us = next;
                    if let Some(m) = self.build(id) {
                        if id == ODOMETRY_ID {
                            self.links[li].last_odometry_us = Some(now);
                        }
                        self.out.push((li, m));
                    }
                }
                next_any = next_any.min(self.links[li].streams[si].next_due_us);
            }
        }
        self.next_due_any_us = next_any;
    }

    fn sample(&mut self) -> Measurement {
        if let Some(s) = self.sample {
            return s;
        }
        let s = self.sim.measure();
        self.sample = Some(s);
        s
    }

    fn statustext(&mut self, severity: u8, text: &str) {
        let sev = match severity {
            0 => MavSeverity::MAV_SEVERITY_EMERGENCY,
            1 => MavSeverity::MAV_SEVERITY_ALERT,
            2 => MavSeverity::MAV_SEVERITY_CRITICAL,
            3 => MavSeverity::MAV_SEVERITY_ERROR,
            4 => MavSeverity::MAV_SEVERITY_WARNING,
            5 => MavSeverity::MAV_SEVERITY_NOTICE,
            6 => MavSeverity::MAV_SEVERITY_INFO,
            _ => MavSeverity::MAV_SEVERITY_DEBUG,
        };
        let msg = MavMessage::STATUSTEXT(STATUSTEXT_DATA {
            severity: sev,
            text: text.into(),
            id: 0,
            chunk_seq: 0,
        });
        for li in 0..self.links.len() {
            self.out.push((li, msg.clone()));
        }
    }

    fn heartbeat(&self) -> MavMessage {
        let mut base = MavModeFlag::from_bits_retain(self.vehicle.mode().base_mode());
        if self.sim.armed() {
            base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        let now = self.sim.time_us();
        let status = if self.vehicle.failsafe() {
            MavState::MAV_STATE_CRITICAL
        } else if self.sim.armed() {
            MavState::MAV_STATE_ACTIVE
        } else if !self.vehicle.prearm_ok(now) {
            // PX4 reports UNINIT while its arming checks fail (e.g. OFFBOARD, no signal)
            MavState::MAV_STATE_UNINIT
        } else {
            MavState::MAV_STATE_STANDBY
        };
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: self.vehicle.mode().custom_mode(),
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: base,
            system_status: status,
            mavlink_version: 3,
        })
    }

    /// Build message `id` from the current state, if this vehicle sends it.
    pub fn build(&mut self, id: u32) -> Option<MavMessage> {
        let now = self.sim.time_us();
        let ms = (now / 1000) as u32;
        Some(match id {
            0 => self.heartbeat(),
            1 => MavMessage::SYS_STATUS(SYS_STATUS_DATA {
                onboard_control_sensors_present: MavSysStatusSensor::from_bits_retain(
                    SENSORS_PRESENT,
                ),
                onboard_control_sensors_enabled: MavSysStatusSensor::from_bits_retain(
                    SENSORS_ENABLED,
                ),
                onboard_control_sensors_health: MavSysStatusSensor::from_bits_retain(
                    if self.vehicle.prearm_ok(now) {
                        SENSORS_HEALTH
                    } else {
                        SENSORS_HEALTH & !SENSOR_PREARM
                    },
                ),
                load: 100,
                voltage_battery: 16_200,
                current_battery: -100,
                drop_rate_comm: 0,
                errors_comm: 0,
                errors_count1: 0,
                errors_count2: 0,
                errors_count3: 0,
                errors_count4: 0,
                battery_remaining: 100,
                onboard_control_sensors_present_extended: MavSysStatusSensorExtended::empty(),
                onboard_control_sensors_enabled_extended: MavSysStatusSensorExtended::empty(),
                onboard_control_sensors_health_extended: MavSysStatusSensorExtended::empty(),
            }),
            2 => MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
                time_unix_usec: std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map(|d| d.as_micros() as u64)
                    .unwrap_or(0),
                time_boot_ms: ms,
            }),
            24 => {
                let m = self.sample();
                let (lat, lon) = self.lat_lon_deg(m.pos_ned_m);
                let v = Vector3::from(m.vel_ned_mps);
                let gs = v.xy().norm();
                let cog = v.y.atan2(v.x).to_degrees().rem_euclid(360.0);
                let alt_mm = ((self.home.alt_m - m.pos_ned_m[2]) * 1000.0).round() as i32;
                MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
                    time_usec: now,
                    lat: (lat * 1e7).round() as i32,
                    lon: (lon * 1e7).round() as i32,
                    alt: alt_mm,
                    eph: 70,
                    epv: 110,
                    vel: (gs * 100.0).round() as u16,
                    cog: (cog * 100.0).round() as u16 % 36000,
                    fix_type: GpsFixType::GPS_FIX_TYPE_3D_FIX,
                    satellites_visible: 10,
                    alt_ellipsoid: alt_mm,
                    h_acc: 900,
                    v_acc: 1780,
                    vel_acc: 400,
                    hdg_acc: 0,
                    yaw: 0,
                })
            }
            29 => {
                let alt = -self.sample().pos_ned_m[2];
                MavMessage::SCALED_PRESSURE(SCALED_PRESSURE_DATA {
                    time_boot_ms: ms,
                    press_abs: (1013.25 - 0.12 * alt) as f32,
                    press_diff: 0.0,
                    temperature: 2000,
                    temperature_press_diff: 0,
                })
            }
            42 => MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
                seq: 0,
                total: 0,
                mission_state: MissionState::MISSION_STATE_NO_MISSION,
                mission_mode: 0,
                mission_id: 0,
                fence_id: 0,
                rally_points_id: 0,
            }),
            74 => {
                let m = self.sample();
                let v = Vector3::from(m.vel_ned_mps);
                let yaw = unit(m.q_ned_frd).euler_angles().2.to_degrees();
                MavMessage::VFR_HUD(VFR_HUD_DATA {
                    airspeed: v.norm() as f32,
                    groundspeed: v.xy().norm() as f32,
                    alt: (self.home.alt_m - m.pos_ned_m[2]) as f32,
                    climb: -v.z as f32,
                    heading: (yaw.rem_euclid(360.0).round() as i16) % 360,
                    throttle: if self.sim.armed() {
                        (self.sim.attitude_target().thrust_norm * 100.0).round() as u16
                    } else {
                        0
                    },
                })
            }
            85 => {
                let sp = self.vehicle.position_setpoint();
                MavMessage::POSITION_TARGET_LOCAL_NED(POSITION_TARGET_LOCAL_NED_DATA {
                    time_boot_ms: ms,
                    x: sp.pos_ned_m.x as f32,
                    y: sp.pos_ned_m.y as f32,
                    z: sp.pos_ned_m.z as f32,
                    vx: sp.vel_ff_ned_mps[0] as f32,
                    vy: sp.vel_ff_ned_mps[1] as f32,
                    vz: sp.vel_ff_ned_mps[2] as f32,
                    afx: 0.0,
                    afy: 0.0,
                    afz: 0.0,
                    yaw: sp.yaw_rad as f32,
                    yaw_rate: sp.yaw_rate_radps as f32,
                    // accelerations not set
                    type_mask: PositionTargetTypemask::from_bits_retain(0b1_1100_0000),
                    coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
                })
            }
            141 => {
                let m = self.sample();
                let up = -m.pos_ned_m[2];
                let amsl = self.home.alt_m + up;
                MavMessage::ALTITUDE(ALTITUDE_DATA {
                    time_usec: now,
                    altitude_monotonic: amsl as f32,
                    altitude_amsl: amsl as f32,
                    altitude_local: up as f32,
                    altitude_relative: up as f32,
                    altitude_terrain: f32::NAN,
                    bottom_clearance: up as f32,
                })
            }
            147 => MavMessage::BATTERY_STATUS(BATTERY_STATUS_DATA {
                current_consumed: -1,
                energy_consumed: -1,
                temperature: i16::MAX,
                voltages: [
                    4050,
                    4050,
                    4050,
                    4050,
                    u16::MAX,
                    u16::MAX,
                    u16::MAX,
                    u16::MAX,
                    u16::MAX,
                    u16::MAX,
                ],
                current_battery: -100,
                id: 0,
                battery_function: MavBatteryFunction::MAV_BATTERY_FUNCTION_ALL,
                mavtype: MavBatteryType::MAV_BATTERY_TYPE_LIPO,
                battery_remaining: 100,
                time_remaining: 0,
                charge_state: MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK,
                voltages_ext: [0; 4],
                mode: MavBatteryMode::MAV_BATTERY_MODE_UNKNOWN,
                fault_bitmask: MavBatteryFault::empty(),
            }),
            230 => MavMessage::ESTIMATOR_STATUS(ESTIMATOR_STATUS_DATA {
                time_usec: now,
                vel_ratio: 0.0,
                pos_horiz_ratio: 0.0,
                pos_vert_ratio: 0.0,
                mag_ratio: 0.0,
                hagl_ratio: 0.0,
                tas_ratio: 0.0,
                pos_horiz_accuracy: 0.01,
                pos_vert_accuracy: 0.01,
                // attitude, velocity h/v, position rel h/abs h/abs v, pred pos rel/abs
                flags: EstimatorStatusFlags::from_bits_retain(0x0337),
            }),
            241 => MavMessage::VIBRATION(VIBRATION_DATA {
                time_usec: now,
                vibration_x: 0.0,
                vibration_y: 0.0,
                vibration_z: 0.0,
                clipping_0: 0,
                clipping_1: 0,
                clipping_2: 0,
            }),
            30 => {
                let m = self.sample();
                let (r, p, y) = unit(m.q_ned_frd).euler_angles();
                MavMessage::ATTITUDE(ATTITUDE_DATA {
                    time_boot_ms: ms,
                    roll: r as f32,
                    pitch: p as f32,
                    yaw: y as f32,
                    rollspeed: m.omega_frd_radps[0] as f32,
                    pitchspeed: m.omega_frd_radps[1] as f32,
                    yawspeed: m.omega_frd_radps[2] as f32,
                })
            }
            31 => {
                let m = self.sample();
                MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
                    time_boot_ms: ms,
                    q1: m.q_ned_frd[0] as f32,
                    q2: m.q_ned_frd[1] as f32,
                    q3: m.q_ned_frd[2] as f32,
                    q4: m.q_ned_frd[3] as f32,
                    rollspeed: m.omega_frd_radps[0] as f32,
                    pitchspeed: m.omega_frd_radps[1] as f32,
                    yawspeed: m.omega_frd_radps[2] as f32,
                    repr_offset_q: [0.0; 4],
                })
            }
            32 => {
                let m = self.sample();
                MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                    time_boot_ms: ms,
                    x: m.pos_ned_m[0] as f32,
                    y: m.pos_ned_m[1] as f32,
                    z: m.pos_ned_m[2] as f32,
                    vx: m.vel_ned_mps[0] as f32,
                    vy: m.vel_ned_mps[1] as f32,
                    vz: m.vel_ned_mps[2] as f32,
                })
            }
            33 => {
                let m = self.sample();
                let (lat, lon) = self.lat_lon_deg(m.pos_ned_m);
                let yaw = unit(m.q_ned_frd)
                    .euler_angles()
                    .2
                    .to_degrees()
                    .rem_euclid(360.0);
                MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                    time_boot_ms: ms,
                    lat: (lat * 1e7).round() as i32,
                    lon: (lon * 1e7).round() as i32,
                    alt: ((self.home.alt_m - m.pos_ned_m[2]) * 1000.0).round() as i32,
                    relative_alt: (-m.pos_ned_m[2] * 1000.0).round() as i32,
                    vx: (m.vel_ned_mps[0] * 100.0).round() as i16,
                    vy: (m.vel_ned_mps[1] * 100.0).round() as i16,
                    vz: (m.vel_ned_mps[2] * 100.0).round() as i16,
                    hdg: (yaw * 100.0).round() as u16 % 36000,
                })
            }
            // The local origin is `home` (PX4 sets it at the first fix);
            // sent on request only, as PX4 does on its onboard link.
            49 => MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
                latitude: (self.home.lat_deg * 1e7).round() as i32,
                longitude: (self.home.lon_deg * 1e7).round() as i32,
                altitude: (self.home.alt_m * 1000.0).round() as i32,
                time_usec: now,
            }),
            242 => MavMessage::HOME_POSITION(HOME_POSITION_DATA {
                latitude: (self.home.lat_deg * 1e7).round() as i32,
                longitude: (self.home.lon_deg * 1e7).round() as i32,
                altitude: (self.home.alt_m * 1000.0).round() as i32,
                x: 0.0,
                y: 0.0,
                z: 0.0,
                q: [1.0, 0.0, 0.0, 0.0],
                approach_x: 0.0,
                approach_y: 0.0,
                approach_z: 0.0,
                time_usec: now,
            }),
            83 => {
                let t = self.sim.attitude_target();
                let rates = t.body_rates_frd_radps.unwrap_or([0.0; 3]);
                let mask = if t.body_rates_frd_radps.is_some() {
                    AttitudeTargetTypemask::empty()
                } else {
                    AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                        | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                        | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
                };
                MavMessage::ATTITUDE_TARGET(ATTITUDE_TARGET_DATA {
                    time_boot_ms: ms,
                    q: t.q_ned_frd.map(|x| x as f32),
                    body_roll_rate: rates[0] as f32,
                    body_pitch_rate: rates[1] as f32,
                    body_yaw_rate: rates[2] as f32,
                    thrust: t.thrust_norm as f32,
                    type_mask: mask,
                })
            }
            105 => {
                let m = self.sample();
                let alt = -m.pos_ned_m[2];
                MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
                    time_usec: now,
                    xacc: m.specific_force_frd_mps2[0] as f32,
                    yacc: m.specific_force_frd_mps2[1] as f32,
                    zacc: m.specific_force_frd_mps2[2] as f32,
                    xgyro: m.omega_frd_radps[0] as f32,
                    ygyro: m.omega_frd_radps[1] as f32,
                    zgyro: m.omega_frd_radps[2] as f32,
                    xmag: 0.21,
                    ymag: 0.0,
                    zmag: 0.43,
                    // standard atmosphere near sea level: -12 Pa per metre
                    abs_pressure: (1013.25 - 0.12 * alt) as f32,
                    diff_pressure: 0.0,
                    pressure_alt: alt as f32,
                    temperature: 20.0,
                    fields_updated: HighresImuUpdatedFlags::from_bits_retain(0x1FFF & !0x400),
                    id: 0,
                })
            }
            111 => MavMessage::TIMESYNC(TIMESYNC_DATA {
                tc1: 0,
                ts1: (now * 1000) as i64,
                target_system: 0,
                target_component: 0,
            }),
            148 => MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
                capabilities: MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_INT,
                uid: 0x1215_1121,
                // PX4 v1.15.0 release (major 1, minor 15, patch 0, type 255 = official)
                flight_sw_version: 0x010F_00FF,
                middleware_sw_version: 0,
                os_sw_version: 0,
                board_version: 0,
                vendor_id: 0,
                product_id: 0,
                flight_custom_version: *b"irlsitl\0",
                middleware_custom_version: [0; 8],
                os_custom_version: [0; 8],
                uid2: [0; 18],
            }),
            245 => MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                vtol_state: MavVtolState::MAV_VTOL_STATE_MC,
                landed_state: match self.vehicle.landed_state(&self.sim) {
                    1 => MavLandedState::MAV_LANDED_STATE_ON_GROUND,
                    3 => MavLandedState::MAV_LANDED_STATE_TAKEOFF,
                    4 => MavLandedState::MAV_LANDED_STATE_LANDING,
                    _ => MavLandedState::MAV_LANDED_STATE_IN_AIR,
                },
            }),
            331 => {
                let m = self.sample();
                let q = unit(m.q_ned_frd);
                // PX4 sends ODOMETRY velocity in the body frame (child BODY_FRD).
                let v_frd = q.inverse() * Vector3::from(m.vel_ned_mps);
                let mut pose_cov = [0.0f32; 21];
                let mut vel_cov = [0.0f32; 21];
                pose_cov[0] = f32::NAN;
                vel_cov[0] = f32::NAN;
                MavMessage::ODOMETRY(ODOMETRY_DATA {
                    time_usec: now,
                    x: m.pos_ned_m[0] as f32,
                    y: m.pos_ned_m[1] as f32,
                    z: m.pos_ned_m[2] as f32,
                    q: m.q_ned_frd.map(|x| x as f32),
                    vx: v_frd.x as f32,
                    vy: v_frd.y as f32,
                    vz: v_frd.z as f32,
                    rollspeed: m.omega_frd_radps[0] as f32,
                    pitchspeed: m.omega_frd_radps[1] as f32,
                    yawspeed: m.omega_frd_radps[2] as f32,
                    pose_covariance: pose_cov,
                    velocity_covariance: vel_cov,
                    frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
                    child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
                    reset_counter: 0,
                    estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_AUTOPILOT,
                    quality: 100,
                })
            }
            _ => return None,
        })
    }

    /// Flat-earth (equirectangular) latitude and longitude of a local NED position.
    fn lat_lon_deg(&self, pos_ned_m: [f64; 3]) -> (f64, f64) {
        const EARTH_RADIUS_M: f64 = 6_371_000.0;
        let lat0 = self.home.lat_deg.to_radians();
        let lat = self.home.lat_deg + (pos_ned_m[0] / EARTH_RADIUS_M).to_degrees();
        let lon = self.home.lon_deg + (pos_ned_m[1] / (EARTH_RADIUS_M * lat0.cos())).to_degrees();
        (lat, lon)
    }

    fn ack(&mut self, link: usize, h: &MavHeader, command: MavCmd, r: CmdResult) {
        let result = match r {
            CmdResult::Accepted => MavResult::MAV_RESULT_ACCEPTED,
            CmdResult::TemporarilyRejected => MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
            CmdResult::Denied => MavResult::MAV_RESULT_DENIED,
            CmdResult::Unsupported => MavResult::MAV_RESULT_UNSUPPORTED,
            CmdResult::Failed => MavResult::MAV_RESULT_FAILED,
        };
        self.out.push((
            link,
            MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                command,
                result,
                progress: 0,
                result_param2: 0,
                target_system: h.system_id as u8,
                target_component: h.component_id,
            }),
        ));
    }

    fn param_value(&mut self, link: usize, i: usize) {
        let Some(v) = params::get(i, &self.vehicle, &self.sim) else {
            return;
        };
        let param_type = match v {
            ParamValue::Int32(_) => MavParamType::MAV_PARAM_TYPE_INT32,
            ParamValue::Real32(_) => MavParamType::MAV_PARAM_TYPE_REAL32,
        };
        self.out.push((
            link,
            MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
                param_value: v.wire(),
                param_count: params::NAMES.len() as u16,
                param_index: i as u16,
                param_id: params::NAMES[i].into(),
                param_type,
            }),
        ));
    }

    /// Decode a SET_ATTITUDE_TARGET into a validated target.
    pub fn decode_setpoint(
        &self,
        d: &SET_ATTITUDE_TARGET_DATA,
    ) -> Result<AttitudeTarget, &'static str> {
        let mask = d.type_mask;
        let prev = self.sim.attitude_target();
        let q = if mask.contains(AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE) {
            self.sim.truth().q_ned_frd
        } else {
            d.q.map(|x| x as f64)
        };
        let ignore = [
            AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE,
            AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE,
            AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
        ];
        let given = [d.body_roll_rate, d.body_pitch_rate, d.body_yaw_rate];
        let rates = if ignore.iter().all(|b| mask.contains(*b)) {
            None
        } else {
            let mut r = [0.0; 3];
            for i in 0..3 {
                if !mask.contains(ignore[i]) {
                    r[i] = given[i] as f64;
                }
            }
            Some(r)
        };
        let thrust_norm = if mask
            .contains(AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE)
        {
            prev.thrust_norm
        } else if mask.contains(AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET) {
            // multicopter: collective thrust is -z of the body thrust vector
            -d.thrust_body[2] as f64
        } else {
            d.thrust as f64
        };
        let t = AttitudeTarget {
            q_ned_frd: q,
            body_rates_frd_radps: rates,
            thrust_norm,
        };
        t.validate().map(|_| t)
    }

    /// Decode a SET_POSITION_TARGET_LOCAL_NED as PX4 does: frames LOCAL_NED,
    /// LOCAL_OFFSET_NED (position relative to the vehicle), BODY_NED and
    /// BODY_OFFSET_NED (relative to the vehicle, rotated by its heading);
    /// non-finite values count as not given. Acceleration and force
    /// setpoints are not simulated; a target with neither position nor
    /// velocity on any axis is refused.
    pub fn decode_local_setpoint(
        &self,
        d: &SET_POSITION_TARGET_LOCAL_NED_DATA,
    ) -> Result<LocalTarget, &'static str> {
        let mask = d.type_mask.bits();
        let given = |bit: u16, x: f32| (mask & bit == 0 && x.is_finite()).then_some(x as f64);
        let pos = [given(1, d.x), given(2, d.y), given(4, d.z)];
        let vel = [given(8, d.vx), given(16, d.vy), given(32, d.vz)];
        let yaw = given(1024, d.yaw);
        let yaw_rate = given(2048, d.yaw_rate);
        let m = self.sim.truth();
        let heading = unit(m.q_ned_frd).euler_angles().2;
        let (relative, body) = match d.coordinate_frame {
            MavFrame::MAV_FRAME_LOCAL_NED => (false, false),
            MavFrame::MAV_FRAME_LOCAL_OFFSET_NED => (true, false),
            MavFrame::MAV_FRAME_BODY_NED | MavFrame::MAV_FRAME_BODY_OFFSET_NED => (true, true),
            _ => return Err("unsupported coordinate frame"),
        };
        let rotate = |v: [Option<f64>; 3]| -> [Option<f64>; 3] {
            if !body {
                return v;
            }
            match (v[0], v[1]) {
                (Some(x), Some(y)) => {
                    let (s, c) = heading.sin_cos();
                    [Some(c * x - s * y), Some(s * x + c * y), v[2]]
                }
                (None, None) => v,
                _ => [None, None, v[2]],
            }
        };
        let mut pos = rotate(pos);
        let vel = rotate(vel);
        if relative {
            for (p, here) in pos.iter_mut().zip(m.pos_ned_m) {
                if let Some(p) = p.as_mut() {
                    *p += here;
                }
            }
        }
        if pos.iter().chain(vel.iter()).all(|x| x.is_none()) {
            return Err("neither position nor velocity given");
        }
        Ok(LocalTarget {
            pos_ned_m: pos,
            vel_ned_mps: vel,
            yaw_rad: yaw,
            yaw_rate_radps: yaw_rate,
        })
    }

    /// Act on one decoded message from `link` at the current simulation time.
    pub fn handle(&mut self, link: usize, h: &MavHeader, msg: &MavMessage) {
        if !self.addressed_to_us(msg) {
            self.stats.wrong_target += 1;
            return;
        }
        let now = self.sim.time_us();
        match msg {
            MavMessage::SET_ATTITUDE_TARGET(d) => {
                let t = self.decode_setpoint(d).map(OffboardTarget::Attitude);
                self.on_offboard_target(t);
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(d) => {
                let t = self.decode_local_setpoint(d).map(OffboardTarget::Local);
                self.on_offboard_target(t);
            }
            MavMessage::COMMAND_LONG(c) => {
                self.stats.commands += 1;
                let p = [
                    c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
                ];
                self.command(link, h, c.command, p);
            }
            MavMessage::COMMAND_INT(c) => {
                self.stats.commands += 1;
                let p = [
                    c.param1, c.param2, c.param3, c.param4, c.x as f32, c.y as f32, c.z,
                ];
                self.command(link, h, c.command, p);
            }
            MavMessage::SET_MODE(m) => {
                self.stats.commands += 1;
                self.set_mode(link, h, m);
            }
            MavMessage::PARAM_REQUEST_LIST(_) => {
                for i in 0..params::NAMES.len() {
                    self.param_value(link, i);
                }
            }
            MavMessage::PARAM_REQUEST_READ(r) => self.param_read(link, r),
            MavMessage::PARAM_SET(s) => self.param_set(link, s),
            MavMessage::TIMESYNC(t) => {
                if t.tc1 == 0 {
                    self.out.push((
                        link,
                        MavMessage::TIMESYNC(TIMESYNC_DATA {
                            tc1: (now * 1000) as i64,
                            ts1: t.ts1,
                            target_system: h.system_id as u8,
                            target_component: h.component_id,
                        }),
                    ));
                }
            }
            MavMessage::MISSION_REQUEST_LIST(r) => {
                self.out.push((
                    link,
                    MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                        count: 0,
                        target_system: h.system_id as u8,
                        target_component: h.component_id,
                        mission_type: r.mission_type,
                        opaque_id: 0,
                    }),
                ));
            }
            MavMessage::HEARTBEAT(_) => {}
            _ => self.stats.ignored += 1,
        }
    }

    /// Not addressed to another system or component (0 = everyone).
    fn addressed_to_us(&self, msg: &MavMessage) -> bool {
        let sys_ok = msg
            .target_system_id()
            .is_none_or(|ts| ts == 0 || ts == self.system_id);
        let comp_ok = msg
            .target_component_id()
            .is_none_or(|tc| tc == 0 || tc == COMPONENT_ID);
        sys_ok && comp_ok
    }

    /// A decoded offboard setpoint (attitude or local position) to the
    /// vehicle, or its refusal counted.
    fn on_offboard_target(&mut self, t: Result<OffboardTarget, &'static str>) {
        match t {
            Ok(t) => {
                self.stats.setpoints += 1;
                let now = self.sim.time_us();
                self.vehicle.on_offboard_target(now, t, &mut self.sim);
            }
            Err(why) => {
                self.stats.rejected_setpoints += 1;
                tracing::debug!(why, "setpoint refused");
            }
        }
    }

    /// SET_MODE (deprecated, still answered): a custom mode, acknowledged
    /// as DO_SET_MODE.
    fn set_mode(&mut self, link: usize, h: &MavHeader, m: &SET_MODE_DATA) {
        let now = self.sim.time_us();
        let r = if m
            .base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        {
            let main = ((m.custom_mode >> 16) & 0xFF) as u8;
            let sub = ((m.custom_mode >> 24) & 0xFF) as u8;
            self.vehicle.command_mode(now, main, sub, &mut self.sim)
        } else {
            CmdResult::Unsupported
        };
        self.ack(link, h, MavCmd::MAV_CMD_DO_SET_MODE, r);
    }

    /// PARAM_REQUEST_READ by index, else by name.
    fn param_read(&mut self, link: usize, r: &PARAM_REQUEST_READ_DATA) {
        let i = if r.param_index >= 0 {
            Some(r.param_index as usize)
        } else {
            params::index_of(r.param_id.to_str().unwrap_or(""))
        };
        if let Some(i) = i {
            self.param_value(link, i);
        }
    }

    /// PARAM_SET: the new value echoed, or a refusal (STATUSTEXT) and the
    /// old value.
    fn param_set(&mut self, link: usize, s: &PARAM_SET_DATA) {
        let name = s.param_id.to_str().unwrap_or("").to_string();
        match params::set(&name, s.param_value, &mut self.vehicle, &mut self.sim) {
            Ok(i) => self.param_value(link, i),
            Err(e) => {
                self.statustext(4, &format!("param set: {e}"));
                if let Some(i) = params::index_of(&name) {
                    self.param_value(link, i);
                }
            }
        }
    }

    fn command(&mut self, link: usize, h: &MavHeader, cmd: MavCmd, p: [f32; 7]) {
        let now = self.sim.time_us();
        let accepted_then = |m: Option<MavMessage>| (CmdResult::Accepted, m);
        // The result to acknowledge, and a message sent after the ACK.
        let (r, then) = match cmd {
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                let force = (p[1] - 21196.0).abs() < 0.5;
                let r = if p[0] == 1.0 {
                    self.vehicle.command_arm(now, true, force, &mut self.sim)
                } else if p[0] == 0.0 {
                    self.vehicle.command_arm(now, false, force, &mut self.sim)
                } else {
                    CmdResult::Denied
                };
                (r, None)
            }
            MavCmd::MAV_CMD_DO_SET_MODE => {
                let r = if (p[0] as u32) & 1 == 1 {
                    self.vehicle
                        .command_mode(now, p[1] as u8, p[2] as u8, &mut self.sim)
                } else {
                    CmdResult::Unsupported
                };
                (r, None)
            }
            MavCmd::MAV_CMD_NAV_TAKEOFF => (
                self.vehicle
                    .command_takeoff(now, p[6] as f64, &mut self.sim),
                None,
            ),
            MavCmd::MAV_CMD_NAV_LAND => (self.vehicle.command_land(now, &mut self.sim), None),
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => (self.set_interval(link, p[0], p[1]), None),
            MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL => (self.get_interval(link, p[0] as u32), None),
            MavCmd::MAV_CMD_REQUEST_MESSAGE => self.request_message(link, p[0] as u32, p[1]),
            MavCmd::MAV_CMD_GET_HOME_POSITION => {
                accepted_then(Some(self.build(242).expect("HOME_POSITION")))
            }
            MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => {
                accepted_then(Some(self.build(148).expect("AUTOPILOT_VERSION")))
            }
            _ => (CmdResult::Unsupported, None),
        };
        self.ack(link, h, cmd, r);
        if let Some(m) = then {
            self.out.push((link, m));
        }
    }

    /// GET_MESSAGE_INTERVAL: the stream's interval (MESSAGE_INTERVAL, -1 =
    /// off) before the ACK.
    fn get_interval(&mut self, link: usize, id: u32) -> CmdResult {
        match self.links[link].streams.iter().find(|s| s.id == id) {
            Some(s) => {
                let iv = s.interval_us.map(|x| x as i32).unwrap_or(-1);
                self.out.push((
                    link,
                    MavMessage::MESSAGE_INTERVAL(MESSAGE_INTERVAL_DATA {
                        interval_us: iv,
                        message_id: id as u16,
                    }),
                ));
                CmdResult::Accepted
            }
            None => CmdResult::Denied,
        }
    }

    /// REQUEST_MESSAGE `id`: PARAM_VALUE (param2 = index) goes before the
    /// ACK, any other message this vehicle builds after it.
    fn request_message(
        &mut self,
        link: usize,
        id: u32,
        param2: f32,
    ) -> (CmdResult, Option<MavMessage>) {
        if id == 22 {
            let i = param2 as usize;
            if i < params::NAMES.len() {
                self.param_value(link, i);
                return (CmdResult::Accepted, None);
            }
            return (CmdResult::Denied, None);
        }
        match self.build(id) {
            Some(m) => (CmdResult::Accepted, Some(m)),
            None => (CmdResult::Denied, None),
        }
    }

    fn set_interval(&mut self, link: usize, id: f32, interval: f32) -> CmdResult {
        let id = id as u32;
        let dt = self.sim.dt_us();
        let now = self.sim.time_us();
        if id == 0 {
            // PX4 keeps its heartbeat at 1 Hz: measured FAILED
            return CmdResult::Failed;
        }
        let Some(s) = self.links[link].streams.iter_mut().find(|s| s.id == id) else {
            return CmdResult::Denied;
        };
        s.interval_us = if interval < -0.5 {
            None
        } else if interval < 0.5 {
            s.default_us
        } else {
            // at most one message per physics step
            Some((interval.round() as u64).max(dt))
        };
        s.next_due_us = now;
        self.next_due_any_us = now;
        CmdResult::Accepted
    }

    /// Vehicle mode for status reports.
    pub fn mode(&self) -> Mode {
        self.vehicle.mode()
    }
}

fn unit(q: [f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::new_normalize(Quaternion::new(q[0], q[1], q[2], q[3]))
}
