//! The daemon's ArduPilot paths on a fake clock, with `config/ardupilot.yaml`:
//! a `Pilot` beside `irl_testkit::ardupilot::FakeArdupilot`, the sans-IO
//! ArduCopter stand-in written from what docs/autopilots.md measured on
//! ArduCopter 4.7 SITL, flown by the testkit's `Drive`. Time advances 1 ms
//! per step, so every bound is exact. The PX4 paths are in
//! `pilot_protocol.rs`.

use std::time::Duration;

use irl_pilot::config::{Config, HandBack};
use irl_pilot::failsafe::TriggerName;
use irl_pilot::link::profile::ardupilot as ap;
use irl_pilot::pilot::{Input, Outcome, PilotReport};
use irl_pilot::record::FlightRecord;
use irl_testkit::ardupilot::{FakeArdupilot, HOVER_FLOWN};
use irl_testkit::{ardupilot_flight, Drive};
use mavlink::dialects::common::*;

use nalgebra::{UnitQuaternion, Vector3};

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

/// A pilot and the stand-in on one fake clock, ticked every step.
type Flight = Drive<FakeArdupilot>;

/// What these tests do and read beside the ArduCopter stand-in.
trait ArduFlight: Sized {
    fn in_nogps(&mut self);
    /// Runs until the pilot ends (or `input` first), then finishes.
    fn end_after(self, input: Option<Input<'_>>, limit: Duration) -> (PilotReport, Self);
    /// DO_SET_MODE commands: (time, mode asked, result).
    fn modes(&self) -> Vec<(Duration, u32, MavResult)>;
    fn commands(&self, cmd: MavCmd) -> Vec<(Duration, u32, f32, f32, MavResult)>;
    fn said(&self, text: &str) -> bool;
}

impl ArduFlight for Flight {
    fn in_nogps(&mut self) {
        self.run_until("GUIDED_NOGPS", Duration::from_secs(30), |f| {
            f.vehicle.mode == ap::GUIDED_NOGPS
        });
    }

    fn end_after(mut self, input: Option<Input<'_>>, limit: Duration) -> (PilotReport, Self) {
        if let Some(i) = input {
            self.input(i);
        }
        self.end(limit)
    }

    fn modes(&self) -> Vec<(Duration, u32, MavResult)> {
        self.vehicle
            .log
            .commands
            .iter()
            .filter(|c| c.2 == MavCmd::MAV_CMD_DO_SET_MODE)
            .map(|c| (c.0, c.4 as u32, c.6))
            .collect()
    }

    fn commands(&self, cmd: MavCmd) -> Vec<(Duration, u32, f32, f32, MavResult)> {
        self.vehicle
            .log
            .commands
            .iter()
            .filter(|c| c.2 == cmd)
            .map(|c| (c.0, c.1, c.3, c.5, c.6))
            .collect()
    }

    fn said(&self, text: &str) -> bool {
        self.vehicle.log.texts.iter().any(|t| t == text)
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
    let mut f = ardupilot_flight(config(), fake);
    f.in_nogps();
    let t_nogps = f.modes().last().unwrap().0;
    f.run_for(Duration::from_secs(1));

    let asked: Vec<u32> = f
        .commands(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL)
        .iter()
        .map(|c| c.2 as u32)
        .collect();
    assert_eq!(asked, vec![32, 31, 105, 245, 83], "no ODOMETRY (331) asked");
    assert_eq!(f.vehicle.intervals[&32], 10, "100 Hz");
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
    assert!(
        f.said("IRL: MOT_THST_HOVER 0.390"),
        "{:?}",
        f.vehicle.log.texts
    );
    assert!(
        f.said("IRL: hover thrust flown 0.366"),
        "{:?}",
        f.vehicle.log.texts
    );
    assert!(f.said("IRL: GUIDED_NOGPS accepted, learning"));

    let sp = &f.vehicle.log.setpoints;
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
    let (report, f) = f.end_after(Some(Input::Shutdown), Duration::from_secs(5));
    assert_eq!(report.outcome, Outcome::Shutdown);
    assert_eq!(f.vehicle.mode, ap::GUIDED, "hand-back to hold is GUIDED");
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
    let mut f = ardupilot_flight(config(), fake);
    f.in_nogps();
    f.run_for(Duration::from_millis(200));
    let (n_sp, n_pos) = (
        f.vehicle.log.setpoints.len(),
        f.vehicle.log.positions_in_nogps,
    );
    f.run_for(Duration::from_secs(1));
    assert_eq!(f.vehicle.log.positions_in_nogps - n_pos, 100);
    assert_eq!(
        f.vehicle.log.setpoints.len() - n_sp,
        100,
        "one setpoint per position"
    );
    assert!(f.vehicle.log.setpoints[n_sp..]
        .windows(2)
        .all(|w| w[1].2.time_boot_ms == w[0].2.time_boot_ms + 10));

    f.vehicle.vel_ned_mps = [0.5, 0.0, 0.0];
    let n = f.vehicle.log.setpoints.len();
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
    let t_ms = FakeArdupilot::time_ms(f.now());
    assert!(last_state.0 <= t_ms as f64 * 1e-3 && last_state.0 > t_ms as f64 * 1e-3 - 0.1);
    // The thrust direction in NED, R(q) (0, 0, -1): moving north, brake south.
    let sp = &f.vehicle.log.setpoints.last().unwrap().2;
    let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        sp.q[0] as f64,
        sp.q[1] as f64,
        sp.q[2] as f64,
        sp.q[3] as f64,
    ));
    let thrust_dir = q * Vector3::new(0.0, 0.0, -1.0);
    assert!(f.vehicle.log.setpoints.len() > n);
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
    let f = ardupilot_flight(cfg, FakeArdupilot::new());
    let (report, f) = f.end_after(None, Duration::from_secs(40));
    assert_eq!(report.outcome, Outcome::Completed);
    let last = *f.modes().last().unwrap();
    assert_eq!(
        (last.1, last.2),
        (ap::GUIDED, MavResult::MAV_RESULT_ACCEPTED)
    );
    assert!(f.vehicle.log.setpoints.iter().all(|s| s.0 <= last.0));
    assert!(f.said("IRL: hand back to Hold accepted"));
    let flown = f.vehicle.log.setpoints.len() as f64;
    assert!((flown - 200.0).abs() <= 2.0, "2 s at 100 Hz: {flown}");
}

/// No position estimate (EKF origin lost): LOCAL_POSITION_NED stops, the
/// stale-state failsafe hands back; GUIDED is refused without a position,
/// so the hold becomes LAND. The same refusal on SIGTERM lands too.
#[test]
fn without_a_position_the_hand_back_lands() {
    let mut f = ardupilot_flight(config(), FakeArdupilot::new());
    f.in_nogps();
    f.run_for(Duration::from_millis(500));
    f.vehicle.position = false;
    let t_lost = f.now();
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
    assert!(f.vehicle.log.setpoints.iter().all(|s| s.0 <= m[0].0));
    assert!(f.said("IRL: hold refused, landing"));
    let (report, _) = f.end_after(Some(Input::Shutdown), Duration::from_secs(5));
    assert_eq!(report.outcome, Outcome::Shutdown);
    assert_eq!(report.status.failsafes, vec![TriggerName::StateStale]);

    // SIGTERM with GUIDED refused (the position went as the signal came).
    let mut f = ardupilot_flight(config(), FakeArdupilot::new());
    f.in_nogps();
    f.run_for(Duration::from_millis(300));
    f.vehicle.position = false;
    let t = f.now();
    let (report, f) = f.end_after(Some(Input::Shutdown), Duration::from_secs(5));
    assert_eq!(report.outcome, Outcome::Shutdown);
    let m: Vec<_> = f.modes().into_iter().filter(|m| m.0 >= t).collect();
    assert_eq!(
        m.iter().map(|m| m.1).collect::<Vec<_>>(),
        vec![ap::GUIDED, ap::LAND]
    );
    assert_eq!(f.vehicle.mode, ap::LAND);
}

/// `hand_back: land` asks for LAND (9) directly.
#[test]
fn hand_back_land_is_mode_9() {
    let mut cfg = config();
    cfg.mission.hand_back = HandBack::Land;
    let mut f = ardupilot_flight(cfg, FakeArdupilot::new());
    f.in_nogps();
    f.run_for(Duration::from_millis(300));
    let (_, f) = f.end_after(Some(Input::Shutdown), Duration::from_secs(5));
    assert_eq!(f.modes().last().unwrap().1, ap::LAND);
    assert_eq!(f.vehicle.mode, ap::LAND);
}

/// Arming refused until the take-off timeout (5 s here): retried every
/// second, then the abort with ArduPilot's answer; no take-off was sent.
#[test]
fn arming_refused_until_the_takeoff_timeout_aborts() {
    let mut cfg = config();
    cfg.mission.takeoff_timeout_s = 5.0;
    let mut fake = FakeArdupilot::new();
    fake.arm_failures = u32::MAX;
    let (report, f) = ardupilot_flight(cfg, fake).end_after(None, Duration::from_secs(10));
    assert_eq!(
        report.outcome,
        Outcome::Aborted {
            reason: "arm refused: Some(MAV_RESULT_FAILED)".into()
        }
    );
    let arms = f.commands(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM);
    assert!(arms.len() == 6, "{} tries in 5 s", arms.len());
    assert!(f.commands(MavCmd::MAV_CMD_NAV_TAKEOFF).is_empty());
    assert!(f.vehicle.log.setpoints.is_empty());
}

/// No EKF origin yet: LOCAL_POSITION_NED never comes (its interval ACCEPTED,
/// as measured): the abort names it, and nothing was commanded.
#[test]
fn no_local_position_ned_aborts_naming_it() {
    let mut fake = FakeArdupilot::new();
    fake.position = false;
    let (report, f) = ardupilot_flight(config(), fake).end_after(None, Duration::from_secs(10));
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
    let (report, f) = ardupilot_flight(config(), fake).end_after(None, Duration::from_secs(10));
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
    let mut f = ardupilot_flight(cfg, fake);
    f.in_nogps();
    let hover_ms = f.vehicle.hover_since_ms.expect("climbed") as i64;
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
        f.vehicle.log.texts
    );
    assert!(f.commands(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM).is_empty());
    assert!(f.commands(MavCmd::MAV_CMD_NAV_TAKEOFF).is_empty());
    assert!(f
        .vehicle
        .log
        .setpoints
        .iter()
        .all(|s| s.1 == ap::GUIDED_NOGPS));
}
