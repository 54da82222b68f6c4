//! The daemon's ArduPilot paths on a fake clock, with `config/ardupilot.yaml`:
//! a [`Pilot`] beside [`FakeArdupilot`], a sans-IO ArduCopter stand-in
//! written from what docs/autopilots.md measured on ArduCopter 4.7 SITL
//! (modes GUIDED 4, LOITER 5, LAND 9, BRAKE 17, GUIDED_NOGPS 20; no
//! ODOMETRY: its interval is DENIED; LOCAL_POSITION_NED and
//! ATTITUDE_QUATERNION stamped with the same `time_boot_ms`; NAV_TAKEOFF
//! only in GUIDED and armed; arming FAILED until the EKF uses GPS;
//! ATTITUDE_TARGET.thrust is the thrust GUIDED flies). Time advances 1 ms
//! per step, so every bound is exact. The PX4 paths are in
//! `pilot_protocol.rs`.

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Duration;

use irl_pilot::config::{Config, HandBack};
use irl_pilot::failsafe::TriggerName;
use irl_pilot::learner::Learner;
use irl_pilot::link::profile::ardupilot as ap;
use irl_pilot::pilot::{Input, Outcome, Output, Pilot, PilotOptions, PilotReport};
use irl_pilot::record::FlightRecord;
use mavlink::dialects::common::*;
use mavlink::{MavHeader, MessageData};
use nalgebra::{UnitQuaternion, Vector3};

const STEP: Duration = Duration::from_millis(1);
const BRAKE: u32 = 17;
/// The thrust ArduCopter SITL's GUIDED flies in its hover (measured 0.366).
const HOVER_FLOWN: f32 = 0.366;
/// MOT_THST_HOVER at boot (0.39), for the thrust while the climb brakes.
const MOT_THST_HOVER: f32 = 0.39;

/// What the stand-in received and did.
#[derive(Debug, Default)]
struct Log {
    /// SET_ATTITUDE_TARGET: (time, mode it arrived in, message).
    setpoints: Vec<(Duration, u32, SET_ATTITUDE_TARGET_DATA)>,
    /// COMMAND_LONG: (time, mode it arrived in, command, param1, param2,
    /// param7, result).
    commands: Vec<(Duration, u32, MavCmd, f32, f32, f32, MavResult)>,
    /// STATUSTEXTs (chunks joined).
    texts: Vec<String>,
    /// LOCAL_POSITION_NED published in GUIDED_NOGPS.
    positions_in_nogps: u64,
}

/// ArduCopter on its companion port (SERIAL1); see the module docs.
struct FakeArdupilot {
    mode: u32,
    armed: bool,
    /// Arm attempts to answer FAILED before one is ACCEPTED.
    arm_failures: u32,
    /// The EKF has a position (an origin): LOCAL_POSITION_NED flows, GUIDED
    /// and BRAKE are accepted. Without it both are DENIED (hold refused).
    position: bool,
    guid_options: f32,
    pos_ned_m: [f32; 3],
    vel_ned_mps: [f32; 3],
    yaw_rad: f32,
    /// NAV_TAKEOFF target altitude (m above home) while climbing.
    climb_to: Option<f32>,
    /// Vehicle time the GUIDED hover began (after the climb), ms.
    hover_since_ms: Option<u32>,
    /// SET_MESSAGE_INTERVAL in force: message id -> interval, ms.
    intervals: HashMap<u32, u32>,
    last_ms: u32,
    seq: u8,
    chunks: String,
    log: Log,
}

fn command_ack(command: MavCmd, result: MavResult, h: &MavHeader) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command,
        result,
        progress: 0,
        result_param2: 0,
        target_system: h.system_id as u8,
        target_component: h.component_id,
    })
}

impl FakeArdupilot {
    /// On the ground in STABILIZE (0), disarmed, EKF with a position.
    fn new() -> Self {
        Self {
            mode: 0,
            armed: false,
            arm_failures: 0,
            position: true,
            guid_options: 8.0,
            pos_ned_m: [0.0; 3],
            vel_ned_mps: [0.0; 3],
            yaw_rad: 0.0,
            climb_to: None,
            hover_since_ms: None,
            intervals: HashMap::new(),
            last_ms: 0,
            seq: 0,
            chunks: String::new(),
            log: Log::default(),
        }
    }

    /// Boot time: 10 s before the test's zero.
    fn time_ms(now: Duration) -> u32 {
        now.as_millis() as u32 + 10_000
    }

    fn due(&self, id: u32, t_ms: u32) -> bool {
        self.intervals.get(&id).is_some_and(|&i| t_ms % i == 0)
    }

    fn header(&mut self) -> MavHeader {
        self.seq = self.seq.wrapping_add(1);
        MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: self.seq,
        }
    }

    fn landed(&self) -> MavLandedState {
        if self.pos_ned_m[2] < -0.1 {
            MavLandedState::MAV_LANDED_STATE_IN_AIR
        } else {
            MavLandedState::MAV_LANDED_STATE_ON_GROUND
        }
    }

    /// Everything due up to `now`: one vehicle millisecond at a time.
    fn poll(&mut self, now: Duration) -> Vec<(MavHeader, MavMessage)> {
        let mut out = Vec::new();
        let t_end = Self::time_ms(now);
        while self.last_ms < t_end {
            self.last_ms = if self.last_ms == 0 {
                t_end
            } else {
                self.last_ms + 1
            };
            self.tick(self.last_ms, &mut out);
        }
        out.into_iter().map(|m| (self.header(), m)).collect()
    }

    fn tick(&mut self, t_ms: u32, out: &mut Vec<MavMessage>) {
        // The climb: 1 m/s up to the take-off altitude, then the GUIDED hover.
        if let Some(alt) = self.climb_to {
            if -self.pos_ned_m[2] < alt {
                self.vel_ned_mps = [0.0, 0.0, -1.0];
                self.pos_ned_m[2] -= 0.001;
            } else {
                self.vel_ned_mps = [0.0; 3];
                self.climb_to = None;
                self.hover_since_ms = Some(t_ms);
            }
        }
        if t_ms % 200 == 0 {
            let mut base_mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
            if self.armed {
                base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
            }
            out.push(MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode: self.mode,
                mavtype: MavType::MAV_TYPE_QUADROTOR,
                autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
                base_mode,
                system_status: MavState::MAV_STATE_ACTIVE,
                mavlink_version: 3,
            }));
        }
        if self.due(EXTENDED_SYS_STATE_DATA::ID, t_ms) {
            out.push(MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                vtol_state: MavVtolState::MAV_VTOL_STATE_MC,
                landed_state: self.landed(),
            }));
        }
        if self.due(HIGHRES_IMU_DATA::ID, t_ms) {
            out.push(MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
                time_usec: t_ms as u64 * 1000,
                zacc: -9.81,
                ..Default::default()
            }));
        }
        if self.due(LOCAL_POSITION_NED_DATA::ID, t_ms) && self.position {
            let (p, v) = (self.pos_ned_m, self.vel_ned_mps);
            out.push(MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: t_ms,
                x: p[0],
                y: p[1],
                z: p[2],
                vx: v[0],
                vy: v[1],
                vz: v[2],
            }));
            if self.mode == ap::GUIDED_NOGPS {
                self.log.positions_in_nogps += 1;
            }
        }
        if self.due(ATTITUDE_QUATERNION_DATA::ID, t_ms) {
            let q = UnitQuaternion::from_euler_angles(0.0, 0.0, self.yaw_rad as f64);
            out.push(MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
                time_boot_ms: t_ms,
                q1: q.w as f32,
                q2: q.i as f32,
                q3: q.j as f32,
                q4: q.k as f32,
                ..Default::default()
            }));
        }
        if self.due(ATTITUDE_TARGET_DATA::ID, t_ms) && self.mode == ap::GUIDED && self.armed {
            // GUIDED's own thrust: MOT_THST_HOVER while climbing and for
            // the first second of the hover (braking), the flown hover after.
            let braking = self.hover_since_ms.is_none_or(|t0| t_ms < t0 + 1000);
            out.push(MavMessage::ATTITUDE_TARGET(ATTITUDE_TARGET_DATA {
                time_boot_ms: t_ms,
                q: [1.0, 0.0, 0.0, 0.0],
                thrust: if braking { MOT_THST_HOVER } else { HOVER_FLOWN },
                ..Default::default()
            }));
        }
    }

    fn on_message(
        &mut self,
        now: Duration,
        h: &MavHeader,
        m: &MavMessage,
    ) -> Vec<(MavHeader, MavMessage)> {
        let reply = match m {
            MavMessage::SET_ATTITUDE_TARGET(sp) => {
                self.log.setpoints.push((now, self.mode, sp.clone()));
                None
            }
            MavMessage::COMMAND_LONG(c) => {
                let r = self.command(c);
                self.log
                    .commands
                    .push((now, self.mode, c.command, c.param1, c.param2, c.param7, r));
                Some(command_ack(c.command, r, h))
            }
            MavMessage::PARAM_REQUEST_READ(p) => {
                let name = String::from_utf8_lossy(&p.param_id[..])
                    .trim_end_matches('\0')
                    .to_string();
                let value = match name.as_str() {
                    "GUID_OPTIONS" => self.guid_options,
                    "MOT_THST_HOVER" => MOT_THST_HOVER,
                    _ => 0.0,
                };
                Some(MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
                    param_value: value,
                    param_count: 1,
                    param_index: 0,
                    param_id: p.param_id,
                    param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
                }))
            }
            MavMessage::STATUSTEXT(t) => {
                let text = String::from_utf8_lossy(&t.text[..]).to_string();
                let end = text.find('\0');
                self.chunks.push_str(&text[..end.unwrap_or(text.len())]);
                if t.id == 0 || end.is_some() {
                    self.log.texts.push(std::mem::take(&mut self.chunks));
                }
                None
            }
            _ => None,
        };
        reply.into_iter().map(|m| (self.header(), m)).collect()
    }

    fn command(&mut self, c: &COMMAND_LONG_DATA) -> MavResult {
        use MavResult::*;
        match c.command {
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                let id = c.param1 as u32;
                if id == ODOMETRY_DATA::ID {
                    // "No ap_message for mavlink id (331)"
                    return MAV_RESULT_DENIED;
                }
                self.intervals
                    .insert(id, (c.param2 / 1000.0).round() as u32);
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM if c.param1 == 1.0 => {
                if self.arm_failures > 0 {
                    self.arm_failures -= 1;
                    MAV_RESULT_FAILED
                } else {
                    self.armed = true;
                    MAV_RESULT_ACCEPTED
                }
            }
            MavCmd::MAV_CMD_NAV_TAKEOFF => {
                if self.mode == ap::GUIDED && self.armed {
                    self.climb_to = Some(c.param7);
                    MAV_RESULT_ACCEPTED
                } else {
                    MAV_RESULT_FAILED
                }
            }
            MavCmd::MAV_CMD_DO_SET_MODE => {
                let mode = c.param2 as u32;
                let needs_position = mode == ap::GUIDED || mode == BRAKE || mode == ap::LOITER;
                if needs_position && !self.position {
                    return MAV_RESULT_DENIED;
                }
                if mode == ap::LAND {
                    self.vel_ned_mps = [0.0, 0.0, 0.5];
                }
                self.mode = mode;
                MAV_RESULT_ACCEPTED
            }
            _ => MAV_RESULT_UNSUPPORTED,
        }
    }
}

/// `config/ardupilot.yaml` with a short mission and a level hover reference.
fn config() -> Config {
    let mut c = Config::from_file(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/ardupilot.yaml"),
    )
    .unwrap();
    c.mission.duration_s = 1000.0;
    c.controller.probing.enabled = false;
    c
}

/// A pilot and the stand-in on one fake clock.
struct Flight {
    pilot: Option<Pilot>,
    ap: FakeArdupilot,
    now: Duration,
    records: Vec<FlightRecord>,
}

impl Flight {
    fn new(cfg: Config, ap: FakeArdupilot) -> Self {
        let learner = Learner::new(&cfg.controller).unwrap();
        let pilot = Pilot::new(Arc::new(cfg), learner, PilotOptions::default());
        let mut f = Self {
            pilot: Some(pilot),
            ap,
            now: Duration::ZERO,
            records: Vec::new(),
        };
        f.input(Input::Tick);
        f
    }

    fn done(&self) -> bool {
        self.pilot.as_ref().unwrap().outcome().is_some()
    }

    fn input(&mut self, input: Input<'_>) {
        let pilot = self.pilot.as_mut().unwrap();
        pilot.handle(self.now, input);
        let me = MavHeader {
            system_id: pilot.sysid() as u32,
            component_id: 191,
            sequence: 0,
        };
        let (mut answers, mut solved) = (Vec::new(), Vec::new());
        while let Some(o) = pilot.poll_output() {
            match o {
                Output::Setpoint(m) | Output::Vehicle(m) | Output::AllLinks(m) => {
                    answers.extend(self.ap.on_message(self.now, &me, &m))
                }
                Output::Record(r) => self.records.push(r),
                Output::Solve(req) => solved.push(req.solve()),
                Output::Gcs(_) | Output::Checkpoint(_) => {}
            }
        }
        for (h, m) in answers {
            self.input(Input::Vehicle(&h, &m));
        }
        for r in solved {
            self.input(Input::Solved(Box::new(r)));
        }
    }

    fn step(&mut self) {
        self.now += STEP;
        for (h, m) in self.ap.poll(self.now) {
            if self.done() {
                return;
            }
            self.input(Input::Vehicle(&h, &m));
        }
        if !self.done() {
            self.input(Input::Tick);
        }
    }

    fn run_until(&mut self, what: &str, limit: Duration, f: impl Fn(&Flight) -> bool) {
        let end = self.now + limit;
        while !f(self) {
            assert!(self.now < end, "no {what} within {limit:?}");
            assert!(!self.done(), "ended before {what}: {:?}", self.outcome());
            self.step();
        }
    }

    fn run_for(&mut self, d: Duration) {
        let end = self.now + d;
        while self.now < end && !self.done() {
            self.step();
        }
    }

    fn outcome(&self) -> Option<Outcome> {
        self.pilot.as_ref().unwrap().outcome().cloned()
    }

    fn in_nogps(&mut self) {
        self.run_until("GUIDED_NOGPS", Duration::from_secs(30), |f| {
            f.ap.mode == ap::GUIDED_NOGPS
        });
    }

    /// Runs until the pilot ends (or `input` first), then finishes.
    fn end(mut self, input: Option<Input<'_>>, limit: Duration) -> (PilotReport, Self) {
        if let Some(i) = input {
            self.input(i);
        }
        let end = self.now + limit;
        while !self.done() {
            assert!(self.now < end, "the run did not end within {limit:?}");
            self.step();
        }
        let (report, _) = self.pilot.take().unwrap().finish();
        (report, self)
    }

    /// DO_SET_MODE commands: (time, mode asked, result).
    fn modes(&self) -> Vec<(Duration, u32, MavResult)> {
        self.ap
            .log
            .commands
            .iter()
            .filter(|c| c.2 == MavCmd::MAV_CMD_DO_SET_MODE)
            .map(|c| (c.0, c.4 as u32, c.6))
            .collect()
    }

    fn commands(&self, cmd: MavCmd) -> Vec<(Duration, u32, f32, f32, MavResult)> {
        self.ap
            .log
            .commands
            .iter()
            .filter(|c| c.2 == cmd)
            .map(|c| (c.0, c.1, c.3, c.5, c.6))
            .collect()
    }

    fn said(&self, text: &str) -> bool {
        self.ap.log.texts.iter().any(|t| t == text)
    }
}

/// `arm_and_takeoff: true` as config/ardupilot.yaml flies it: the streams
/// (never ODOMETRY), GUID_OPTIONS, GUIDED, arm refused twice (EKF not on
/// GPS) and retried 1 s apart, NAV_TAKEOFF 2 m in GUIDED, the climb, 3 s
/// of GUIDED hover measuring the thrust GUIDED flies from its second half
/// (0.366, not the braking 0.39), then GUIDED_NOGPS; no setpoint before it.
#[test]
fn guided_takeoff_arm_retries_then_guided_nogps_with_no_setpoint_before() {
    let mut fake = FakeArdupilot::new();
    fake.arm_failures = 2;
    let mut f = Flight::new(config(), fake);
    f.in_nogps();
    let t_nogps = f.modes().last().unwrap().0;
    f.run_for(Duration::from_secs(1));

    let asked: Vec<u32> = f
        .commands(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL)
        .iter()
        .map(|c| c.2 as u32)
        .collect();
    assert_eq!(asked, vec![32, 31, 105, 245, 83], "no ODOMETRY (331) asked");
    assert_eq!(f.ap.intervals[&32], 10, "100 Hz");
    let modes = f.modes();
    assert_eq!(
        modes.iter().map(|m| m.1).collect::<Vec<_>>(),
        vec![ap::GUIDED, ap::GUIDED_NOGPS]
    );
    let arms = f.commands(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM);
    assert_eq!(
        arms.iter().map(|a| a.4).collect::<Vec<_>>(),
        vec![
            MavResult::MAV_RESULT_FAILED,
            MavResult::MAV_RESULT_FAILED,
            MavResult::MAV_RESULT_ACCEPTED
        ]
    );
    assert!(arms.iter().all(|a| a.1 == ap::GUIDED && a.0 >= modes[0].0));
    for w in arms.windows(2) {
        let gap = w[1].0 - w[0].0;
        assert!(
            gap >= Duration::from_secs(1) && gap <= Duration::from_millis(1010),
            "{gap:?}"
        );
    }
    let takeoff = f.commands(MavCmd::MAV_CMD_NAV_TAKEOFF);
    assert_eq!(takeoff.len(), 1);
    assert_eq!(
        (takeoff[0].1, takeoff[0].3, takeoff[0].4),
        (ap::GUIDED, 2.0, MavResult::MAV_RESULT_ACCEPTED)
    );
    assert!(takeoff[0].0 >= arms[2].0);
    // The climb (1 m/s to 2 m) ends about 2 s after NAV_TAKEOFF; then 3 s
    // of GUIDED hover, vehicle time.
    let hover = t_nogps - takeoff[0].0;
    assert!(
        hover >= Duration::from_millis(4900) && hover <= Duration::from_millis(5200),
        "{hover:?}"
    );
    assert!(f.said("IRL: taking off to 2.0 m"));
    assert!(f.said("IRL: MOT_THST_HOVER 0.390"), "{:?}", f.ap.log.texts);
    assert!(
        f.said("IRL: hover thrust flown 0.366"),
        "{:?}",
        f.ap.log.texts
    );
    assert!(f.said("IRL: GUIDED_NOGPS accepted, learning"));

    let sp = &f.ap.log.setpoints;
    assert!(!sp.is_empty());
    assert!(
        sp.iter().all(|s| s.1 == ap::GUIDED_NOGPS),
        "a setpoint outside GUIDED_NOGPS"
    );
    // Attitude and thrust only: all body rates masked (`body_rates: auto`).
    assert!(sp.iter().all(|s| s.2.type_mask.bits() == 7));
    // At the reference, still: the thrust is the hover thrust flown.
    assert!(
        (sp[0].2.thrust - HOVER_FLOWN).abs() < 0.005,
        "{}",
        sp[0].2.thrust
    );
    let (report, f) = f.end(Some(Input::Shutdown), Duration::from_secs(5));
    assert_eq!(report.outcome, Outcome::Shutdown);
    assert_eq!(f.ap.mode, ap::GUIDED, "hand-back to hold is GUIDED");
}

/// One state per LOCAL_POSITION_NED (joined with the ATTITUDE_QUATERNION
/// of the same `time_boot_ms`): 100 setpoints in 1 s at 100 Hz, each
/// stamped with its pair's time. The state is the pair's: LOCAL_POSITION_NED
/// is NED already (not rotated by the attitude, unlike ODOMETRY's body
/// velocity), so a vehicle nose east moving north at 0.5 m/s is recorded
/// moving north, and the controller brakes it: the thrust tilts south.
#[test]
fn one_state_per_position_sample_in_ned() {
    let mut fake = FakeArdupilot::new();
    fake.yaw_rad = std::f32::consts::FRAC_PI_2;
    let mut f = Flight::new(config(), fake);
    f.in_nogps();
    f.run_for(Duration::from_millis(200));
    let (n_sp, n_pos) = (f.ap.log.setpoints.len(), f.ap.log.positions_in_nogps);
    f.run_for(Duration::from_secs(1));
    assert_eq!(f.ap.log.positions_in_nogps - n_pos, 100);
    assert_eq!(
        f.ap.log.setpoints.len() - n_sp,
        100,
        "one setpoint per position"
    );
    assert!(f.ap.log.setpoints[n_sp..]
        .windows(2)
        .all(|w| w[1].2.time_boot_ms == w[0].2.time_boot_ms + 10));

    f.ap.vel_ned_mps = [0.5, 0.0, 0.0];
    let n = f.ap.log.setpoints.len();
    f.run_for(Duration::from_millis(100));
    let last_state = f
        .records
        .iter()
        .rev()
        .find_map(|r| match r {
            FlightRecord::State {
                t_s,
                vel_ned_mps,
                pos_ned_m,
                ..
            } => Some((*t_s, *vel_ned_mps, *pos_ned_m)),
            _ => None,
        })
        .unwrap();
    assert_eq!(last_state.1, [0.5, 0.0, 0.0], "NED velocity as sent");
    assert!((last_state.2[2] + 2.0).abs() < 0.01, "{:?}", last_state.2);
    let t_ms = FakeArdupilot::time_ms(f.now);
    assert!(last_state.0 <= t_ms as f64 * 1e-3 && last_state.0 > t_ms as f64 * 1e-3 - 0.1);
    // The thrust direction in NED, R(q) (0, 0, -1): moving north, brake south.
    let sp = &f.ap.log.setpoints.last().unwrap().2;
    let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        sp.q[0] as f64,
        sp.q[1] as f64,
        sp.q[2] as f64,
        sp.q[3] as f64,
    ));
    let thrust_dir = q * Vector3::new(0.0, 0.0, -1.0);
    assert!(f.ap.log.setpoints.len() > n);
    assert!(
        thrust_dir.x < -0.01,
        "thrust {thrust_dir} does not brake north motion"
    );
    assert!(
        thrust_dir.y.abs() < 0.3 * thrust_dir.x.abs(),
        "{thrust_dir}"
    );
    // Heading: config/ardupilot.yaml holds psi_enu 0 (nose east), NED yaw 90 deg.
    let yaw = q.euler_angles().2;
    assert!((yaw - std::f64::consts::FRAC_PI_2).abs() < 0.05, "{yaw}");
}

/// Mission end: the hand-back is GUIDED (holds without sticks; LOITER
/// would descend), and no setpoint follows the mode command (GUIDED would
/// fly it as its own angle target).
#[test]
fn mission_end_hands_back_to_guided_and_the_stream_stops_with_the_command() {
    let mut cfg = config();
    cfg.mission.duration_s = 2.0;
    let f = Flight::new(cfg, FakeArdupilot::new());
    let (report, f) = f.end(None, Duration::from_secs(40));
    assert_eq!(report.outcome, Outcome::Completed);
    let last = *f.modes().last().unwrap();
    assert_eq!(
        (last.1, last.2),
        (ap::GUIDED, MavResult::MAV_RESULT_ACCEPTED)
    );
    assert!(f.ap.log.setpoints.iter().all(|s| s.0 <= last.0));
    assert!(f.said("IRL: hand back to Hold accepted"));
    let flown = f.ap.log.setpoints.len() as f64;
    assert!((flown - 200.0).abs() <= 2.0, "2 s at 100 Hz: {flown}");
}

/// No position estimate (EKF origin lost): LOCAL_POSITION_NED stops, the
/// stale-state failsafe hands back; GUIDED is refused without a position,
/// so the hold becomes LAND. The same refusal on SIGTERM lands too.
#[test]
fn without_a_position_the_hand_back_lands() {
    let mut f = Flight::new(config(), FakeArdupilot::new());
    f.in_nogps();
    f.run_for(Duration::from_millis(500));
    f.ap.position = false;
    let t_lost = f.now;
    f.run_until("hand-back", Duration::from_secs(2), |f| {
        f.modes().last().unwrap().1 == ap::LAND
    });
    let m: Vec<_> = f.modes().into_iter().filter(|m| m.0 >= t_lost).collect();
    assert_eq!(
        m.iter().map(|m| (m.1, m.2)).collect::<Vec<_>>(),
        vec![
            (ap::GUIDED, MavResult::MAV_RESULT_DENIED),
            (ap::LAND, MavResult::MAV_RESULT_ACCEPTED)
        ]
    );
    let delay = m[0].0 - t_lost;
    assert!(
        delay >= Duration::from_millis(490) && delay <= Duration::from_millis(502),
        "{delay:?}"
    );
    assert!(f.ap.log.setpoints.iter().all(|s| s.0 <= m[0].0));
    assert!(f.said("IRL: hold refused, landing"));
    let (report, _) = f.end(Some(Input::Shutdown), Duration::from_secs(5));
    assert_eq!(report.outcome, Outcome::Shutdown);
    assert_eq!(report.status.failsafes, vec![TriggerName::StateStale]);

    // SIGTERM with GUIDED refused (the position went as the signal came).
    let mut f = Flight::new(config(), FakeArdupilot::new());
    f.in_nogps();
    f.run_for(Duration::from_millis(300));
    f.ap.position = false;
    let t = f.now;
    let (report, f) = f.end(Some(Input::Shutdown), Duration::from_secs(5));
    assert_eq!(report.outcome, Outcome::Shutdown);
    let m: Vec<_> = f.modes().into_iter().filter(|m| m.0 >= t).collect();
    assert_eq!(
        m.iter().map(|m| m.1).collect::<Vec<_>>(),
        vec![ap::GUIDED, ap::LAND]
    );
    assert_eq!(f.ap.mode, ap::LAND);
}

/// `hand_back: land` asks for LAND (9) directly.
#[test]
fn hand_back_land_is_mode_9() {
    let mut cfg = config();
    cfg.mission.hand_back = HandBack::Land;
    let mut f = Flight::new(cfg, FakeArdupilot::new());
    f.in_nogps();
    f.run_for(Duration::from_millis(300));
    let (_, f) = f.end(Some(Input::Shutdown), Duration::from_secs(5));
    assert_eq!(f.modes().last().unwrap().1, ap::LAND);
    assert_eq!(f.ap.mode, ap::LAND);
}

/// Arming refused until the take-off timeout (5 s here): retried every
/// second, then the abort with ArduPilot's answer; no take-off was sent.
#[test]
fn arming_refused_until_the_takeoff_timeout_aborts() {
    let mut cfg = config();
    cfg.mission.takeoff_timeout_s = 5.0;
    let mut fake = FakeArdupilot::new();
    fake.arm_failures = u32::MAX;
    let (report, f) = Flight::new(cfg, fake).end(None, Duration::from_secs(10));
    assert_eq!(
        report.outcome,
        Outcome::Aborted {
            reason: "arm refused: Some(MAV_RESULT_FAILED)".into()
        }
    );
    let arms = f.commands(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM);
    assert!(arms.len() == 6, "{} tries in 5 s", arms.len());
    assert!(f.commands(MavCmd::MAV_CMD_NAV_TAKEOFF).is_empty());
    assert!(f.ap.log.setpoints.is_empty());
}

/// No EKF origin yet: LOCAL_POSITION_NED never comes (its interval ACCEPTED,
/// as measured): the abort names it, and nothing was commanded.
#[test]
fn no_local_position_ned_aborts_naming_it() {
    let mut fake = FakeArdupilot::new();
    fake.position = false;
    let (report, f) = Flight::new(config(), fake).end(None, Duration::from_secs(10));
    match report.outcome {
        Outcome::Aborted { reason } => assert_eq!(
            reason,
            "no state (LOCAL_POSITION_NED + ATTITUDE_QUATERNION) in 5 s: LOCAL_POSITION_NED \
             never came; interval requests LOCAL_POSITION_NED ACCEPTED, ATTITUDE_QUATERNION \
             ACCEPTED"
        ),
        o => panic!("{o:?}"),
    }
    assert!(f.modes().is_empty());
    assert!(f.commands(MavCmd::MAV_CMD_NAV_TAKEOFF).is_empty());
    assert!(f.commands(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM).is_empty());
}

/// GUID_OPTIONS without bit 3 (thrust as thrust): refused before anything moves.
#[test]
fn guid_options_without_bit_3_aborts() {
    let mut fake = FakeArdupilot::new();
    fake.guid_options = 0.0;
    let (report, f) = Flight::new(config(), fake).end(None, Duration::from_secs(10));
    assert_eq!(
        report.outcome,
        Outcome::Aborted {
            reason: "GUID_OPTIONS = 0: bit 3 (value 8) must be set".into()
        }
    );
    assert!(f.modes().is_empty());
    assert!(f.said("IRL: set GUID_OPTIONS bit 3 (8): thrust as thrust"));
}

/// `arm_and_takeoff` off on ArduPilot: the pilot's GUIDED take-off (armed,
/// climbing at 1 m/s to 2 m). ArduPilot has no take-off mode to wait out,
/// so the motion decides: nothing is commanded during the climb; 1 s
/// after it ends "airborne and steady", then the 3 s GUIDED hover and
/// GUIDED_NOGPS. The daemon never arms nor takes off.
#[test]
fn the_pilots_guided_takeoff_is_waited_out() {
    let mut cfg = config();
    cfg.mission.arm_and_takeoff = false;
    let mut fake = FakeArdupilot::new();
    fake.armed = true;
    fake.mode = ap::GUIDED;
    fake.climb_to = Some(2.0);
    let mut f = Flight::new(cfg, fake);
    f.in_nogps();
    let hover_ms = f.ap.hover_since_ms.expect("climbed") as i64;
    let nogps = f.modes();
    assert_eq!(
        nogps.iter().map(|m| m.1).collect::<Vec<_>>(),
        vec![ap::GUIDED_NOGPS]
    );
    // Vehicle time of the GUIDED_NOGPS request vs the end of the climb.
    let at_ms = FakeArdupilot::time_ms(nogps[0].0) as i64;
    let after = at_ms - hover_ms;
    assert!((4000..=4030).contains(&after), "{after} ms after the climb");
    assert!(f.said("IRL: airborne and steady, taking over"));
    assert!(
        f.said("IRL: hover thrust flown 0.366"),
        "{:?}",
        f.ap.log.texts
    );
    assert!(f.commands(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM).is_empty());
    assert!(f.commands(MavCmd::MAV_CMD_NAV_TAKEOFF).is_empty());
    assert!(f.ap.log.setpoints.iter().all(|s| s.1 == ap::GUIDED_NOGPS));
}
